"""Property-based tests (Hypothesis) of the readers of untrusted input: the
calibration loader, the map files (npz, bin and the C reader), the points
CSV and the app's JSON endpoints.  Each property: the reader either returns
a valid value or raises its one-line error, never anything else."""

import http.client
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from catamap.app import guard
from catamap.app.server import App, start_in_thread
from catamap.calibrate.floor_points import read_points
from catamap.maps import export
from catamap.maps.distance_map import DistanceMap, load_map
from catamap.model import calibration as calib_mod
from catamap.util.fileio import InputError

REPO = Path(__file__).resolve().parents[2]
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
REF = calib_mod.reference().to_dict()
KEYS = [(s, k) for s in ("camera", "lens", "mirror", "ground", "robot") for k in REF[s]]

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 12, 10 ** 12),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                      max_leaves=8)


@FAST
@given(st.sampled_from(KEYS), values)
def test_calibration_loader_accepts_or_names_the_key(key, value):
    doc = json.loads(json.dumps(REF))
    doc[key[0]][key[1]] = value
    try:
        calib = calib_mod.from_dict(doc, "p.yaml")
    except calib_mod.CalibrationError as exc:
        assert str(exc).startswith("p.yaml: ") and "\n" not in str(exc)
        return
    W, H = calib.image_size
    assert 1 <= W * H <= 1 << 23
    assert calib_mod.loads(calib.to_yaml()) == calib  # what loads, saves and loads again


@FAST
@given(st.text(max_size=300))
def test_calibration_text_never_escapes_its_error(text):
    try:
        calib_mod.loads(text, "t.yaml")
    except calib_mod.CalibrationError as exc:
        assert str(exc).startswith("t.yaml: ")


def _map(h=3, w=4):
    z = np.zeros((h, w), np.float32)
    return DistanceMap(z, z, z, z, np.zeros((h, w), np.uint8), z, calib_mod.reference().to_yaml())


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("maps")
    _map().save(d / "m.npz")
    export.write_lut(d / "m.bin", _map())
    return d


def _mutate(data: bytes, edits, cut):
    b = bytearray(data[:cut] if cut else data)
    for pos, byte in edits:
        if b:
            b[pos % len(b)] = byte
    return bytes(b)


edits = st.lists(st.tuples(st.integers(0, 10 ** 6), st.integers(0, 255)), max_size=6)


@FAST
@given(edits, st.integers(0, 4000))
def test_npz_reader_refuses_cleanly(files, tmp_path, edits, cut):
    p = tmp_path / "x.npz"
    p.write_bytes(_mutate((files / "m.npz").read_bytes(), edits, cut))
    try:
        m = load_map(p)
    except InputError as exc:
        assert str(exc).startswith(str(p))
        return
    assert m.status.dtype == np.uint8 and m.status.max() <= 4 and m.status.size > 0


@FAST
@given(edits, st.integers(0, 800))
def test_bin_reader_refuses_cleanly(files, tmp_path, edits, cut):
    p = tmp_path / "x.bin"
    p.write_bytes(_mutate((files / "m.bin").read_bytes(), [(e % 64, b) for e, b in edits], cut))
    try:
        m = export.load_lut_map(p)
    except InputError as exc:
        assert str(exc).startswith(str(p))
        return
    assert m.status.shape == m.x_mm.shape


@pytest.fixture(scope="module")
def c_reader(tmp_path_factory):
    cc = shutil.which("gcc")
    if cc is None:
        pytest.skip("gcc not installed: the C reader is not fuzzed")
    exe = tmp_path_factory.mktemp("c") / "reader"
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    for extra in (flags, []):
        r = subprocess.run([cc, "-std=c99", "-O1", "-g", *extra, "-I", str(REPO / "c"),
                            str(REPO / "c" / "test_reader.c"), "-o", str(exe)], capture_output=True)
        if r.returncode == 0:
            return exe
    pytest.skip(f"the C reader does not compile here: {r.stderr[:200]!r}")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits, st.integers(0, 800))
def test_c_reader_refuses_cleanly(files, c_reader, tmp_path, edits, cut):
    p = tmp_path / "x.bin"
    p.write_bytes(_mutate((files / "m.bin").read_bytes(), [(e % 64, b) for e, b in edits], cut))
    r = subprocess.run([str(c_reader), str(p), "1", "1", "3", "2"], capture_output=True, text=True, timeout=20)
    assert r.returncode in (0, 1), r.stderr[-400:]  # no crash, no sanitizer report


@FAST
@given(st.lists(st.lists(st.one_of(st.floats(), st.text(max_size=5)), min_size=1, max_size=5), max_size=6))
def test_points_csv_reader(tmp_path, rows):
    p = tmp_path / "p.csv"
    p.write_text("\n".join(",".join(str(v) for v in r) for r in rows))
    try:
        pts = read_points(p)
    except InputError as exc:
        assert str(exc).startswith(str(p))
        return
    assert pts.shape[1] == 4 and np.isfinite(pts).all()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    srv = start_in_thread(App(calib_mod.reference(), np.full((480, 640, 3), 90, np.uint8), "grey",
                              workdir=tmp_path_factory.mktemp("w")))
    yield srv
    srv.shutdown()
    srv.server_close()


json_values = st.recursive(st.none() | st.booleans() | st.integers(-10 ** 6, 10 ** 6) | st.floats(-1e6, 1e6)
                           | st.text(max_size=6), lambda c: st.lists(c, max_size=3)
                           | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=6)
calib_docs = st.builds(lambda k, v: {**REF, k[0]: {**REF[k[0]], k[1]: v}}, st.sampled_from(KEYS), json_values)


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(["/api/params", "/api/trace", "/api/project", "/api/update", "/api/yaml", "/api/parse"]),
       st.fixed_dictionaries({}, optional={"calib": calib_docs | json_values, "points": json_values,
                                           "options": json_values, "image": json_values, "text": json_values}))
def test_app_json_endpoints_answer_200_or_4xx(app, path, body):
    host, port = app.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=60)
    conn.request("POST", path, body=json.dumps(body), headers={"Content-Type": "application/json",
                                                             guard.TOKEN_HEADER: app.app.token})
    res = conn.getresponse()
    data = res.read()
    conn.close()
    assert res.status == 200 or 400 <= res.status < 500, data[:300]
    if res.status != 200:
        assert "error" in json.loads(data)



def test_a_short_fuzz_run_is_clean(capsys):
    sys.path.insert(0, str(REPO / "bench"))
    import fuzz_inputs  # deferred: a bench script, on the path only here

    assert fuzz_inputs.main(["--seconds", "3", "--seed", "7"]) == 0
    assert "all clean" in capsys.readouterr().out
