"""Issue 15 on the command line: one test per class of hostile input. Each
asserts a clean outcome: exit 2 with one line naming the problem, no
traceback, and nothing written or damaged."""

import json
import zlib
from pathlib import Path

import numpy as np
import pytest

from catamap.cli import main
from catamap.model import calibration as calib_mod

REF_TEXT = calib_mod.reference().to_yaml()


def run(capsys, *args):
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:  # argparse refusals
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_error(err):
    lines = [ln for ln in err.splitlines() if not ln.startswith(("usage:", " "))]
    assert "Traceback" not in err and "internal error" not in err and len(lines) == 1, err
    return lines[0]


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "good.yaml").write_text(REF_TEXT)
    return tmp_path


def snapshot(folder):
    return {p.name: p.read_bytes() for p in Path(folder).iterdir() if p.is_file()}


def test_nested_yaml_and_alias_bombs_are_refused_quickly(capsys, folder):
    (folder / "deep.yaml").write_text("[" * 100000)
    bomb = "catamap: 1\nx:\n  a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"  {c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    (folder / "bomb.yaml").write_text(REF_TEXT + bomb.replace("catamap: 1\n", ""))
    for name, what in (("deep.yaml", "nested deeper"), ("bomb.yaml", "aliases")):
        rc, _, err = run(capsys, "map", folder / name, "-o", folder / "out.npz")
        assert rc == 2 and what in one_line_error(err)
    assert not (folder / "out.npz").exists()


def test_calibration_sizes_past_the_limit_are_refused(capsys, folder):
    text = REF_TEXT.replace("image_size_px: [640, 480]", "image_size_px: [8192, 8192]")
    (folder / "huge.yaml").write_text(text)
    for cmd in (("map", folder / "huge.yaml", "-o", folder / "m.npz"), ("analyse", folder / "huge.yaml")):
        rc, _, err = run(capsys, *cmd)
        assert rc == 2 and "camera.image_size_px: expected at most" in one_line_error(err)


def _png_header(w, h):
    ihdr = b"IHDR" + w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    chunk = len(ihdr[4:]).to_bytes(4, "big") + ihdr + zlib.crc32(ihdr).to_bytes(4, "big")
    return b"\x89PNG\r\n\x1a\n" + chunk


def test_decompression_bomb_image_is_refused_by_its_header(capsys, folder):
    (folder / "bomb.png").write_bytes(_png_header(30000, 30000) + b"\0" * 1000)
    rc, _, err = run(capsys, "features", folder / "bomb.png", "-o", folder / "f.json")
    assert rc == 2 and "declares 30000 x 30000 px" in one_line_error(err)
    assert not (folder / "f.json").exists()


@pytest.mark.parametrize("kind", ["corrupt", "float-status", "negative-status", "object", "empty", "bin-as-npz"])
def test_crafted_map_files_give_one_line(capsys, folder, kind):
    p = folder / "m.npz"
    good = {k: np.zeros((4, 5), np.float32) for k in ("x_mm", "y_mm", "r_mm", "phi_rad", "resolution_mm_per_px")}
    good["status"] = np.zeros((4, 5), np.uint8)
    good["calibration_yaml"] = np.array(REF_TEXT)
    if kind == "corrupt":
        p.write_bytes(b"PK\x03\x04" + b"\x00" * 50)
    elif kind == "bin-as-npz":
        p.write_bytes(b"CATAMAP\x00" + b"\x00" * 50)
    else:
        if kind == "float-status":
            good["status"] = good["status"].astype(float)
        elif kind == "negative-status":
            good["status"] = -np.ones((4, 5), np.int16)
        elif kind == "empty":
            good = {k: (np.zeros((0, 0), v.dtype) if v.ndim else v) for k, v in good.items()}
        np.savez(p, **good) if kind != "object" else p.write_bytes(_object_npz(folder, good))
    rc, out, err = run(capsys, "info", p)
    line = one_line_error(err)
    assert rc == 2 and str(p) in line and "allow_pickle" not in line and "nan" not in out


def _object_npz(folder, good):
    import io  # deferred: only this case builds an object array by hand
    buf = io.BytesIO()
    good = dict(good, status=np.array([None] * 20, dtype=object).reshape(4, 5))
    np.savez(buf, **good)
    return buf.getvalue()


@pytest.mark.parametrize("args", [
    ["--robot-radius-mm", "nan"], ["--robot-radius-mm", "-1"], ["--robot-radius-mm", "1e9"],
    ["--mm-per-px", "inf"], ["--extent-mm", "0"]])
def test_out_of_range_options_are_refused_like_calibration_keys(capsys, folder, args):
    rc, _, err = run(capsys, "birdseye", folder / "x.png", folder / "good.yaml", "-o", folder / "o.png", *args)
    assert rc == 2 and f"argument {args[0]}: expected a" in one_line_error(err)


@pytest.mark.parametrize("cmd", [
    ["render-chessboard", "reference", "-o", "d", "--blur", "nan"],
    ["render-chessboard", "reference", "-o", "d", "--noise", "inf"],
    ["render-chessboard", "reference", "-o", "d", "--square-mm", "1e-9"],
    ["render", "-o", "r.png", "--seed", "-1"],
    ["render", "-o", "r.png", "--supersample", "10000"],
    ["map", "good.yaml", "-o", "m.npz", "--max-range-mm", "0"],
    ["lens", "x.png", "--board", "8x5", "--square-mm", "inf", "-o", "l.yaml", "--max-edge-px", "nan"],
    ["rings", "x.png", "good.yaml", "-o", "r.yaml", "--radii-mm", "-1000"],
    ["grid", "x.png", "good.yaml", "-o", "g.png", "--circles-mm", ",".join(["1000"] * 20000)],
    ["grid", "x.png", "good.yaml", "-o", "g.png", "--circles-mm", "1e9"],
])
def test_every_numeric_option_is_validated(capsys, folder, monkeypatch, cmd):
    monkeypatch.chdir(folder)
    rc, _, err = run(capsys, *cmd)
    assert rc == 2 and "expected" in one_line_error(err)
    assert set(snapshot(folder)) == {"good.yaml"}


def test_non_numbers_and_json(capsys, folder):
    rc, _, err = run(capsys, "trace", folder / "good.yaml", "nan", "100")
    assert rc == 2 and "finite" in one_line_error(err)
    rc, out, _ = run(capsys, "project", folder / "good.yaml", "100000", "0", "--json")
    assert rc == 0 and json.loads(out)["u"] is None and "NaN" not in out


def test_unwritable_outputs_fail_before_computing(capsys, folder):
    (folder / "afile").write_text("x")
    (folder / "adir").mkdir()
    before = snapshot(folder)
    for out in (folder / "afile" / "m.npz", folder / "adir"):
        rc, _, err = run(capsys, "map", folder / "good.yaml", "-o", out)
        assert rc == 2 and "Traceback" not in err and str(out) in one_line_error(err)
    assert snapshot(folder) == before


def test_a_failing_second_output_leaves_the_first_unwritten(capsys, folder):
    (folder / "afile").write_text("x")
    rc, _, err = run(capsys, "map", folder / "good.yaml", "-o", folder / "ok.npz", "--lut", folder / "afile" / "m.bin")
    assert rc == 2 and not (folder / "ok.npz").exists()


@pytest.mark.parametrize("cmd", [
    ["map", "good.yaml", "-o", "good.yaml"],
    ["features", "frame.png", "-o", "frame.png"],
    ["fit-points", "good.yaml", "points.csv", "-o", "points.csv"],
    ["grid", "frame.png", "good.yaml", "-o", "frame.png"],
    ["birdseye", "frame.png", "good.yaml", "-o", "frame.png"],
    ["calibrate", "frame.png", "--base", "good.yaml", "-o", "good.yaml"],
    ["map", "good.yaml", "-o", "m.npz", "--lut", "m.npz"],
    ["calibrate", "frame.png", "-o", "x.yaml", "--features", "x.yaml"],
])
def test_outputs_over_inputs_or_each_other_are_refused(capsys, folder, monkeypatch, cmd):
    monkeypatch.chdir(folder)
    (folder / "frame.png").write_bytes(_png_header(640, 480))
    (folder / "points.csv").write_text("u,v,x_mm,y_mm\n1,2,3,4\n")
    before = snapshot(folder)
    rc, _, err = run(capsys, *cmd)
    line = one_line_error(err)
    assert rc == 2 and ("also an input" in line or "the same file as" in line)
    assert snapshot(folder) == before
