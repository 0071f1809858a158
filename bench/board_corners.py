"""Checkerboard corners in the mirror image against the OCamCalib toolbox's.

For each shared set (../shared/data/ocamcalib/{vmr,mei}) prints, per image,
the verdict, the median and 95th-percentile distance px to the toolbox's
corners (after matching the grid labelling) and the time; then the set's
figures over all corners, and over the images whose toolbox corners sit on
the image's junctions (docs/decisions.md: some toolbox grids do not).

With ``--stress N`` it also runs N random variants of each image (scaled
0.5-1, rotated, noise, re-encoded as JPEG at quality 60-95) against the
toolbox's corners carried through the same transform.

    python bench/board_corners.py [--stress N] [--opencv]

``--opencv`` also prints how far OpenCV's own finders get on the same frames.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate.boards.corners import BoardCorners, find_board_corners, load_corners_json, match_to_reference

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "ocamcalib"
# toolbox grids off the image's junctions, checked by eye (docs/decisions.md): 7 corners of mei 004 in
# mid-square, all of mei 007 1 px left, a third of mei 008 in mid-square
OFF_JUNCTION = {"imgMei_004.jpg", "imgMei_007.jpg", "imgMei_008.jpg"}


def _stats(d: np.ndarray) -> str:
    d = d[np.isfinite(d)]
    if not len(d):
        return "no corners"
    return (f"median {np.median(d):.3f} px  p95 {np.percentile(d, 95):.3f} px  "
            f"within 1 px {100 * np.mean(d <= 1):.1f} %  (n {len(d)})")


def _variant(grey: np.ndarray, ref: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A scaled, rotated, noisy, re-encoded copy of an image and the reference corners moved with it."""
    h, w = grey.shape
    s = rng.uniform(0.5, 1.0)
    m = cv2.getRotationMatrix2D((w / 2, h / 2), rng.uniform(-180, 180), s)
    # the toolbox's 0-based pixel centres map through the same affine transform as warpAffine's
    img = cv2.warpAffine(grey, m, (w, h), flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    img = np.clip(img + rng.normal(0, rng.uniform(0, 4), img.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(60, 96))])
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    pts = ref @ m[:, :2].T + m[:, 2]
    return img, pts


def _opencv_try(grey: np.ndarray, cols: int, rows: int) -> str:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    t = time.perf_counter()
    a, _ = cv2.findChessboardCorners(grey, (cols, rows), flags)
    ta = time.perf_counter() - t
    t = time.perf_counter()
    b, _ = cv2.findChessboardCornersSB(grey, (cols, rows), cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    tb = time.perf_counter() - t
    return f"opencv classic {'ok' if a else 'no'} {ta:.2f}s  SB {'ok' if b else 'no'} {tb:.2f}s"


def run_set(name: str, stress: int, opencv: bool, rng: np.random.Generator) -> None:
    (cols, rows), square, refs = load_corners_json(DATA / name / "corners.json")
    print(f"== {name}: {len(refs)} images, {cols}x{rows} corners, {square} mm")
    all_d, good_d, stress_d, found, times, n_stress = [], [], [], 0, [], 0
    for ref in refs:
        grey = cv2.imread(ref.file, cv2.IMREAD_GRAYSCALE)
        t = time.perf_counter()
        res = find_board_corners(grey, cols, rows, square, path=ref.file)
        times.append(time.perf_counter() - t)
        d = match_to_reference(res, ref)
        ok = Path(ref.file).name not in OFF_JUNCTION
        found += res.corners_px is not None
        all_d.append(d)
        if ok:
            good_d.append(d)
        extra = ("" if ok else "  (toolbox off its junctions)") + (f"  [{res.note}]" if res.note else "")
        cvs = f"  {_opencv_try(grey, cols, rows)}" if opencv else ""
        print(f"{Path(ref.file).name:16s} {res.reason:10s} median {np.nanmedian(d):6.3f}  "
              f"p95 {np.nanpercentile(d, 95):6.3f}  {times[-1]:.2f}s{extra}{cvs}")
        for _ in range(stress):
            img, pts = _variant(grey, ref.corners_px, rng)
            r2 = find_board_corners(img, cols, rows, square)
            n_stress += r2.corners_px is not None
            if ok:
                stress_d.append(match_to_reference(r2, BoardCorners("", pts, ref.board_mm, "found", r2.image_size)))
    print(f"found {found}/{len(refs)}; time per image median {np.median(times):.2f}s max {max(times):.2f}s")
    print(f"all images:          {_stats(np.concatenate(all_d))}")
    print(f"images whose toolbox corners sit on the junctions ({len(good_d)}): {_stats(np.concatenate(good_d))}")
    if stress:
        print(f"stress: found {n_stress}/{stress * len(refs)}; on those images: "
              f"{_stats(np.concatenate(stress_d)) if stress_d else 'none'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stress", type=int, default=0, help="random variants per image")
    ap.add_argument("--opencv", action="store_true", help="also time OpenCV's finders on each frame")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"{DATA} is absent (the shared data is not in the repo)")
    rng = np.random.default_rng(args.seed)
    for name in ("vmr", "mei"):
        run_set(name, args.stress, args.opencv, rng)
    print(json.dumps({"note": "distances px vs the toolbox's corners.json"}))


if __name__ == "__main__":
    main()
