"""The commands, as a user runs them."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from catamap.cli import main
from catamap.model import calibration as calib_mod
from catamap.model import trace


def run(capsys, *args):
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture()
def calib_file(ref, tmp_path):
    p = tmp_path / "c.yaml"
    ref.with_values({"camera.ccd_offset_mm": [0.05, -0.03], "ground.tilt_deg": [0.5, 0.2]}).save(p)
    return p


def test_trace_json_matches_the_library(capsys, calib_file):
    rc, out, _ = run(capsys, "trace", calib_file, 100, 200, 320.5, 10.25, 0, 0, "--json")
    assert rc == 0
    rows = [json.loads(line) for line in out.splitlines()]
    c = calib_mod.load(calib_file)
    x, y, st = trace.ground_from_pixel(c, [100, 320.5, 0], [200, 10.25, 0])
    assert [r["status"] for r in rows] == list(st)
    assert rows[0]["x_mm"] == pytest.approx(x[0], rel=1e-12) and rows[0]["y_mm"] == pytest.approx(y[0], rel=1e-12)
    assert rows[0]["r_mm"] == pytest.approx(np.hypot(x[0], y[0]))
    assert set(rows[0]) == {"u", "v", "x_mm", "y_mm", "r_mm", "phi_rad", "status"}
    assert rows[2]["x_mm"] is None and rows[2]["status"] == 1


def test_project_json_inverts_trace(capsys, calib_file):
    rc, out, _ = run(capsys, "project", calib_file, 1500, -700, "--json")
    row = json.loads(out)
    rc, out, _ = run(capsys, "trace", calib_file, row["u"], row["v"], "--json")
    back = json.loads(out)
    assert back["x_mm"] == pytest.approx(1500, abs=1e-6) and back["y_mm"] == pytest.approx(-700, abs=1e-6)


def test_map_info_and_outputs(capsys, calib_file, tmp_path):
    out_npz = tmp_path / "sub" / "m.npz"
    rc, out, _ = run(capsys, "map", calib_file, "-o", out_npz, "--lut", tmp_path / "m.bin",
                     "--preview", tmp_path / "m.png", "--max-range-mm", 4000)
    assert rc == 0 and out_npz.exists() and (tmp_path / "m.bin").exists() and (tmp_path / "m.png").exists()
    rc, out, _ = run(capsys, "info", out_npz)
    assert "size: 640 x 480 px" in out and "status 4 (beyond the maximum range)" in out
    assert "1 m:" in out


def test_bad_calibration_is_a_clear_error_and_writes_nothing(capsys, ref, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(ref.to_yaml().replace("focal_mm: 4.56", "focal_mm: .nan"))
    out = tmp_path / "m.npz"
    rc, _, err = run(capsys, "map", p, "-o", out)
    assert rc == 2
    assert str(p) in err and "camera.focal_mm" in err and "finite" in err
    assert not out.exists()
    rc, _, err = run(capsys, "trace", p, 1, 2, 3)
    assert rc == 2


def test_failed_write_keeps_the_old_file(capsys, calib_file, tmp_path):
    target = tmp_path / "m.npz"
    target.write_bytes(b"precious")
    rc, _, err = run(capsys, "map", calib_file, "-o", target, "--mask", tmp_path / "missing.png")
    assert rc == 2 and "missing.png" in err
    assert target.read_bytes() == b"precious"


def test_analyse_prints_measured_and_claimed_figures(capsys):
    rc, out, _ = run(capsys, "analyse")
    assert rc == 0
    assert "radial resolution" in out and "chapter claim" in out
    assert "hmf +10 mm" in out and "1.44" in out   # MODEL.md: about 1.4 % for 10 mm
    assert "273." in out                          # rim radius in px
    assert "33.66 mm from the mirror's outer focus" in out


def test_console_entry_point_runs():
    r = subprocess.run([sys.executable, "-m", "catamap", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "trace" in r.stdout and "map" in r.stdout


def test_a_bug_is_one_line_not_a_traceback(capsys, monkeypatch):
    """A failure catamap did not foresee still ends in one line and exit 2
    (CATAMAP_TRACEBACK=1 shows the traceback)."""
    import catamap.commands.core as core  # deferred: the module whose command is broken on purpose

    def broken(args):
        raise AttributeError("no such thing")

    monkeypatch.setattr(core, "cmd_info", broken)
    monkeypatch.delenv("CATAMAP_TRACEBACK", raising=False)
    rc = main(["info", "x.npz"])   # main builds its parser anew, with the broken command
    err = capsys.readouterr().err
    assert rc == 2 and "internal error: AttributeError: no such thing" in err and "Traceback" not in err


def test_a_small_trace_runs_its_kernels_as_python_and_agrees(calib_file):
    """`python -m catamap trace` on a few pixels skips the compiler
    (catamap.cli.entry): the same ground points within 1e-6 mm, status
    for status, as the compiled library in this process; a larger trace,
    another command and a process that has numba already keep it."""
    from catamap import cli

    assert cli._interpreted(["trace", "c.yaml", "1", "2"])
    assert cli._interpreted(["--quiet", "trace", "c.yaml", "1", "2", "--json"])
    assert not cli._interpreted(["trace", "c.yaml"] + ["1"] * (2 * cli.INTERPRETED_BELOW))
    assert not cli._interpreted(["project", "c.yaml", "1", "2"])
    coords = [100, 200, 320.5, 10.25, 0, 0, 630, 470, -50, 900, 319.5, 239.5]
    r = subprocess.run([sys.executable, "-m", "catamap", "trace", str(calib_file), *map(str, coords), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    u, v = np.array(coords[0::2], float), np.array(coords[1::2], float)
    x, y, st = trace.ground_from_pixel(calib_mod.load(calib_file), u, v)
    assert [row["status"] for row in rows] == [int(s) for s in st]
    for row, xi, yi in zip(rows, x, y):
        if row["x_mm"] is not None:
            assert abs(row["x_mm"] - xi) < 1e-6 and abs(row["y_mm"] - yi) < 1e-6


def test_a_small_trace_does_not_import_the_compiler():
    """With the JIT off (catamap.cli.entry), catamap.util.jit does not import
    numba at all: the one-pixel trace's start-up is numpy's and catamap's."""
    code = ("import sys; from catamap.cli import main; rc = main(['trace', 'reference', '320', '100']); "
            "print('numba' in sys.modules, rc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == "False 0"
