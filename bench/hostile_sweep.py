"""Issue 15's sweep, re-run: every command with hostile inputs, each as a
real subprocess in a scratch folder.  A case passes when it exits with the
status expected (2 for refusals), prints no traceback, finishes within the
time limit, and leaves every file of the folder as it was (refusals) or
writes only what it names (successes).

    python bench/hostile_sweep.py [--timeout 120] [-k WORD]

Prints one line per case and a summary; exits 1 if any case failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.util.fileio import png_bytes

REF = calib_mod.reference().to_yaml()
BOMB = "".join(f"  {c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))


def _png_header(w: int, h: int) -> bytes:
    ihdr = b"IHDR" + w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    return b"\x89PNG\r\n\x1a\n" + (13).to_bytes(4, "big") + ihdr + zlib.crc32(ihdr).to_bytes(4, "big")


def setup(d: Path) -> None:
    """The scratch folder's files: good inputs and hostile ones."""
    (d / "good.yaml").write_text(REF)
    (d / "deep.yaml").write_text("[" * 100000)
    (d / "laughs.yaml").write_text(REF + "x:\n  a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + BOMB)
    (d / "huge.yaml").write_text(REF.replace("image_size_px: [640, 480]", "image_size_px: [100000, 100000]"))
    (d / "frame.png").write_bytes(png_bytes(np.full((480, 640, 3), 60, np.uint8)))
    (d / "bomb.png").write_bytes(_png_header(30000, 30000) + b"\0" * 900000)
    rows = "".join(f"{100 + i},{200 + i},{1000 + i},{i}\n" for i in range(8))
    (d / "points.csv").write_text("u,v,x_mm,y_mm\n" + rows)
    (d / "points300.csv").write_text("u,v,x_mm,y_mm\n" + "1e300,2,3,4\n" * 8)
    (d / "scene.yaml").write_text("scene: 1\nsupersample: 1000000\n")
    (d / "corrupt.npz").write_bytes(b"PK\x03\x04" + bytes(200))
    (d / "m.bin").write_bytes(b"CATAMAP\x00" + bytes(64))
    (d / "afile").write_text("x")
    (d / "adir").mkdir()


# (name, argv after `catamap`, expected exit status)
CASES = [
    *[(f"{t[0]}-{y}", [a.replace("Y", y) for a in t], 2) for y in ("deep", "laughs", "huge") for t in (
        ("map", "Y.yaml", "-o", "o.npz"), ("trace", "Y.yaml", "1", "2"), ("project", "Y.yaml", "1", "2"),
        ("analyse", "Y.yaml"), ("render", "Y.yaml", "-o", "o.png"), ("render-chessboard", "Y.yaml", "-o", "boards"),
        ("birdseye", "frame.png", "Y.yaml", "-o", "o.png"), ("grid", "frame.png", "Y.yaml", "-o", "o.png"),
        ("check", "Y.yaml", "points.csv"), ("fit-points", "Y.yaml", "points.csv", "-o", "o.yaml"),
        ("drift", "Y.yaml", "frame.png"), ("features", "frame.png", "--calib", "Y.yaml", "-o", "f.json"),
        ("calibrate", "frame.png", "--base", "Y.yaml", "-o", "c.yaml"),
        ("rings", "frame.png", "Y.yaml", "-o", "r.yaml"),
        ("lens", "frame.png", "--board", "8x5", "--square-mm", "2", "--calib", "Y.yaml", "-o", "l.yaml"),
        ("app", "--calib", "Y.yaml", "--port", "0"),
        ("boards", "frame.png", "--board", "6x7", "--square-mm", "30", "--base", "Y.yaml", "-o", "b.yaml"))],
    ("features-bomb", ["features", "bomb.png", "-o", "f.json"], 2),
    ("calibrate-bomb", ["calibrate", "bomb.png", "-o", "c.yaml"], 2),
    ("info-corrupt", ["info", "corrupt.npz"], 2),
    ("info-bin", ["info", "m.bin"], 2),
    ("info-yaml", ["info", "good.yaml"], 2),
    ("boards-bomb", ["boards", "bomb.png", "--board", "6x7", "--square-mm", "30", "-o", "b.yaml"], 2),
    ("boards-noboard", ["boards", "frame.png", "frame.png", "frame.png", "--board", "6x7", "--square-mm", "30",
                        "-o", "b.yaml"], 2),
    ("boards-corners-corrupt", ["boards", "--corners", "corrupt.npz", "-o", "b.yaml"], 2),
    ("boards-corners-yaml", ["boards", "--corners", "good.yaml", "-o", "b.yaml"], 2),
    *[(f"opt{i}", argv, 2) for i, argv in enumerate([
        ["birdseye", "frame.png", "good.yaml", "-o", "o.png", "--robot-radius-mm", v]
        for v in ("nan", "-1", "1e9", "inf")] + [
        ["render", "-o", "o.png", "--seed", "-1"], ["render", "-o", "o.png", "--supersample", "10000"],
        ["render", "-o", "o.png", "--scene", "scene.yaml"],
        ["render-chessboard", "reference", "-o", "b", "--blur", "inf"],
        ["render-chessboard", "reference", "-o", "b", "--noise", "nan"],
        ["render-chessboard", "reference", "-o", "b", "--square-mm", "1e-9"],
        ["map", "good.yaml", "-o", "o.npz", "--max-range-mm", "-1"],
        ["lens", "frame.png", "--board", "8x5", "--square-mm", "inf", "-o", "l.yaml"],
        ["boards", "frame.png", "--board", "6x7", "--square-mm", "nan", "-o", "b.yaml"],
        ["boards", "frame.png", "--board", "6x7", "--square-mm", "30", "--rim-radius-mm", "-1", "-o", "b.yaml"],
        ["boards", "frame.png", "--board", "1x99999", "--square-mm", "30", "-o", "b.yaml"],
        ["lens", "frame.png", "--board", "8x5", "--square-mm", "2", "-o", "l.yaml", "--max-edge-px", "nan"],
        ["rings", "frame.png", "good.yaml", "-o", "r.yaml", "--radii-mm", "0"],
        ["grid", "frame.png", "good.yaml", "-o", "g.png", "--circles-mm", ",".join(["1000"] * 20000)],
        ["grid", "frame.png", "good.yaml", "-o", "g.png", "--circles-mm", "1e9"],
        ["trace", "good.yaml", "nan", "100"], ["check", "good.yaml", "points300.csv"],
        ["fit-points", "good.yaml", "points300.csv", "-o", "o.yaml"]])],
    *[(f"out{i}", argv, 2) for i, argv in enumerate([
        ["map", "good.yaml", "-o", "afile/o.npz"], ["map", "good.yaml", "-o", "adir"],
        ["map", "good.yaml", "-o", "ok.npz", "--lut", "afile/m.bin"],
        ["map", "good.yaml", "-o", "ok.npz", "--preview", "adir"],
        ["render", "good.yaml", "-o", "ok.png", "--truth", "afile/t.npz"],
        ["features", "frame.png", "-o", "ok.json", "--overlay", "afile/o.png"],
        ["features", "frame.png", "-o", "ok.json", "--mask", "adir"],
        ["calibrate", "frame.png", "-o", "ok.yaml", "--map", "afile/m.npz"],
        ["calibrate", "frame.png", "-o", "ok.yaml", "--report", "adir"],
        ["features", "frame.png", "-o", "frame.png"], ["map", "good.yaml", "-o", "good.yaml"],
        ["fit-points", "good.yaml", "points.csv", "-o", "points.csv"],
        ["birdseye", "frame.png", "good.yaml", "-o", "frame.png"],
        ["grid", "frame.png", "good.yaml", "-o", "frame.png"],
        ["map", "good.yaml", "--mask", "frame.png", "-o", "o.npz", "--preview", "frame.png"],
        ["calibrate", "frame.png", "--base", "good.yaml", "-o", "good.yaml"],
        ["fit-points", "good.yaml", "points.csv", "-o", "good.yaml"],
        ["map", "good.yaml", "-o", "m.npz", "--lut", "m.npz"],
        ["calibrate", "frame.png", "-o", "x.yaml", "--features", "x.yaml"],
        ["rings", "frame.png", "good.yaml", "-o", "good.yaml"],
        ["boards", "frame.png", "--board", "6x7", "--square-mm", "30", "-o", "frame.png"],
        ["boards", "frame.png", "--board", "6x7", "--square-mm", "30", "-o", "b.yaml", "--json", "b.yaml"],
        ["boards", "frame.png", "--board", "6x7", "--square-mm", "30", "-o", "b.yaml", "--report", "adir"],
        ["demo", "-o", "afile"]])],
    ("ok-map", ["map", "good.yaml", "-o", "new.npz", "--lut", "new.bin", "--preview", "new.png"], 0),
    ("ok-info-bin", ["info", "new.bin"], 0),
    ("ok-project-json", ["project", "good.yaml", "100000", "0", "--json"], 0),
]


def snapshot(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in d.rglob("*") if p.is_file()}


def run_case(d: Path, name: str, argv: list[str], want: int, timeout: float) -> str | None:
    """None if the case passed, else what went wrong."""
    before = snapshot(d)
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-m", "catamap", *argv], cwd=d, capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"ran past {timeout:g} s"
    dt = time.perf_counter() - t0
    if "Traceback" in r.stderr or "internal error" in r.stderr:
        return "traceback: " + r.stderr.strip().splitlines()[-1]
    if r.returncode != want:
        return f"exit {r.returncode}, expected {want}: {r.stderr.strip()[-200:]}"
    after = snapshot(d)
    changed = sorted(k for k in before if after.get(k) != before[k])
    if changed:
        return f"changed {changed}"
    if want != 0 and set(after) != set(before):
        return f"wrote {sorted(set(after) - set(before))}"
    print(f"ok   {name:<24} exit {r.returncode} in {dt:5.1f} s  {(r.stderr.strip().splitlines() or [''])[-1][:90]}")
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("-k", default="", help="only cases whose name contains this")
    args = ap.parse_args(argv)
    failed = []
    with tempfile.TemporaryDirectory(prefix="catamap-sweep-") as tmp:
        d = Path(tmp)
        setup(d)
        for name, cmd, want in CASES:
            if args.k in name:
                why = run_case(d, name, cmd, want, args.timeout)
                if why:
                    print(f"FAIL {name:<24} {why}")
                    failed.append(name)
    n = sum(args.k in c[0] for c in CASES)
    print(f"{n - len(failed)} of {n} cases clean" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
