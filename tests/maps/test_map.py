"""The distance map: arrays, resolution, masks, files, and the C reader."""

import math
import shutil
import subprocess

import numpy as np
import pytest
from conftest import REPO, knocked

from catamap.maps import distance_map as dm
from catamap.maps import export
from catamap.model import trace
from catamap.util.fileio import InputError, write_png


@pytest.fixture(scope="module")
def ref_map(ref):
    return dm.compute_map(ref)


def test_map_arrays(ref, ref_map):
    m = ref_map
    assert m.shape == (480, 640)
    for k in ("x_mm", "y_mm", "r_mm", "phi_rad", "resolution_mm_per_px"):
        assert getattr(m, k).dtype == np.float32
    assert m.status.dtype == np.uint8
    ok = m.valid
    np.testing.assert_allclose(m.r_mm[ok], np.hypot(m.x_mm[ok], m.y_mm[ok]), rtol=1e-6)
    np.testing.assert_allclose(m.phi_rad[ok], np.arctan2(m.y_mm[ok], m.x_mm[ok]), atol=1e-6)
    assert np.all(np.isnan(m.r_mm[~ok]))
    # same values as the pointwise trace
    x, y, st = trace.ground_from_pixel(ref, 400.0, 100.0)
    assert m.status[100, 400] == st and m.x_mm[100, 400] == pytest.approx(x, rel=1e-6)


def test_resolution_matches_model_md(ref_map):
    # MODEL.md: about 12 mm/px at 1 m, 54 at 3 m, 128 at 5 m
    for r, expect in ((1000, 12), (3000, 54), (5000, 128)):
        assert ref_map.resolution_at(r)["median"] == pytest.approx(expect, rel=0.05)


def test_resolution_is_the_larger_singular_value_of_the_jacobian(ref):
    rng = np.random.default_rng(5)
    c = knocked(rng)
    m = dm.compute_map(c)
    u = rng.integers(50, 590, 300)
    v = rng.integers(30, 450, 300)
    h = 1e-3
    xa, ya, sa = trace.ground_from_pixel(c, u + h, v)
    xb, yb, sb = trace.ground_from_pixel(c, u - h, v)
    xc, yc, sc = trace.ground_from_pixel(c, u, v + h)
    xd, yd, sd = trace.ground_from_pixel(c, u, v - h)
    # within 20 m; beyond, near the rim, the map is too curved for any
    # pixel-scale difference to be a derivative
    ok = (m.status[v, u] == 0) & (sa == 0) & (sb == 0) & (sc == 0) & (sd == 0) & (m.r_mm[v, u] < 20000)
    assert ok.sum() > 100
    for i in np.nonzero(ok)[0]:
        J = np.array([[xa[i] - xb[i], xc[i] - xd[i]], [ya[i] - yb[i], yc[i] - yd[i]]]) / (2 * h)
        s = np.linalg.svd(J, compute_uv=False)[0]
        # the map's five-point stencil is fourth-order accurate
        assert m.resolution_mm_per_px[v[i], u[i]] == pytest.approx(s, rel=1e-3)


def test_mask_and_range_statuses(ref, tmp_path):
    mask = np.ones((480, 640), np.uint8)
    mask[200:280, 280:360] = 0
    p = tmp_path / "mask.png"
    write_png(p, mask * 255)
    m = dm.compute_map(ref, mask=dm.read_mask(p, (640, 480)), max_range_mm=3000)
    assert np.all(m.status[200:280, 280:360] == trace.MASKED)
    far = m.status == trace.RANGE
    assert far.sum() > 1000
    plain = dm.compute_map(ref)
    assert np.all(plain.r_mm[far] > 3000)
    with pytest.raises(InputError, match="expects 640 x 480"):
        write_png(tmp_path / "small.png", np.zeros((10, 10), np.uint8))
        dm.read_mask(tmp_path / "small.png", (640, 480))


def test_npz_round_trip_and_bad_files(ref_map, tmp_path):
    p = tmp_path / "m.npz"
    ref_map.save(p)
    m2 = dm.load_map(p)
    for k in dm.MAP_KEYS:
        np.testing.assert_array_equal(getattr(m2, k), getattr(ref_map, k))
    assert m2.calibration() == ref_map.calibration()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        dm.load_map(bad)
    np.savez(tmp_path / "partial.npz", x_mm=np.zeros((2, 2)))
    with pytest.raises(InputError, match="missing key"):
        dm.load_map(tmp_path / "partial.npz")


def test_binary_export_round_trip(ref_map, tmp_path):
    p = tmp_path / "m.bin"
    export.write_lut(p, ref_map)
    back = export.read_lut(p)
    assert back["width"] == 640 and back["height"] == 480
    for name, _ in export.FIELDS:
        np.testing.assert_array_equal(back[name], getattr(ref_map, name))
    raw = p.read_bytes()
    assert raw[:8] == b"CATAMAP\x00"
    (tmp_path / "t.bin").write_bytes(raw[:1000])
    with pytest.raises(InputError, match="truncated"):
        export.read_lut(tmp_path / "t.bin")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_c_reader_reads_what_python_wrote(ref_map, tmp_path):
    p = tmp_path / "m.bin"
    export.write_lut(p, ref_map)
    exe = tmp_path / "reader"
    for compiler, src_flags in (("gcc", ["-std=c99"]), ("g++", ["-x", "c++"])):
        if shutil.which(compiler) is None:
            continue
        subprocess.run([compiler, *src_flags, "-Wall", "-Wextra", "-Werror", "-O2", "-I", str(REPO / "c"),
                        str(REPO / "c" / "test_reader.c"), "-o", str(exe)], check=True)
        pts = [(320, 240), (500, 240), (10, 10), (100, 300), (639, 479), (700, 10)]
        out = subprocess.run([str(exe), str(p)] + [str(a) for uv in pts for a in uv],
                             capture_output=True, text=True, check=True).stdout.splitlines()
        assert out[0] == "size 640 480 fields 6 yaml 1"
        for line, (u, v) in zip(out[1:], pts):
            f = line.split()
            assert (int(f[0]), int(f[1])) == (u, v)
            if u >= 640:
                assert f[2] == "-1"
                continue
            assert int(f[2]) == ref_map.status[v, u]
            if ref_map.status[v, u] == 0:
                assert float(f[3]) == pytest.approx(float(ref_map.x_mm[v, u]), rel=1e-7, abs=1e-6)
                assert float(f[4]) == pytest.approx(float(ref_map.y_mm[v, u]), rel=1e-7, abs=1e-6)
                assert float(f[6]) == pytest.approx(float(ref_map.resolution_mm_per_px[v, u]), rel=1e-7)
            else:
                assert math.isnan(float(f[3]))
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"CATAMAP\x00" + b"\x02\x00" + bytes(100))
    r = subprocess.run([str(exe), str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and r.stdout.strip() == "error 2"
