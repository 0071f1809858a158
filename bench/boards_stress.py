"""``catamap boards`` with the camera and mirror unknown, on renders of
cameras and mirrors unlike the reference robot's.

The shared OCamCalib sets are two cameras; the sets that judge the boards
path are others. Each case here draws a random knock of MODEL.md's ranges,
then an image size (640 x 480, or 1280 x 1024 with half the pixel pitch),
a focal length 0.75 to 1.25 times the knock's, and a mirror: a conic of
vertex radius 22 to 45 mm and conic constant -3 to -0.6, half the time an
even asphere with an r^4 term of up to 8e-7 / mm^3 (0.9 mm of sag at the
rim). render-boards' boards (7 x 11 corners, 30 mm) are rendered, their
corners found in the images, and the optics fitted with no base (the rim's
radius given, 35 mm, as --rim-radius-mm would).

Per case: the boards found, the corners' median and 95th-percentile
distance to the truth, the fit's mean and left-out errors, the verdict, and
the distance map's error at 1, 2, 3 and 5 m against the truth as a fraction
of the resolution (the ground and robot frame from the truth, the
assembly's turn matched: what the boards cannot see). Then the count of
cases within 0.3 of the resolution (issue 14's target for renders) and of
those more than the resolution off that the verdict passed.

With ``--jpeg Q`` the images are re-encoded as JPEG at quality Q before the
corners are found (the OCamCalib sets are JPEG files).

    python bench/boards_stress.py [--cases 12] [--boards 10] [--seed 0] [--jpeg Q] [--serial]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate.boards import corners as corners_mod
from catamap.calibrate.boards import pipeline, record
from catamap.calibrate.errors import StepError
from catamap.model import calibration as calib_mod
from catamap.model.presets import random_knock
from catamap.synth import mirror_boards
from catamap.synth.chessboard import BoardSpec
from catamap.util import workers

SPEC = BoardSpec(7, 11, 30.0)
RIM_MM = 35.0


def random_camera(rng: np.random.Generator) -> calib_mod.Calibration:
    """A random knock with a random image size, focal length and mirror (see the module docstring)."""
    d = random_knock(calib_mod.reference(), rng).to_dict()
    if rng.uniform() < 0.4:
        d["camera"]["image_size_px"] = [1280, 1024]
        d["camera"]["pixel_pitch_mm"] = [d["camera"]["pixel_pitch_mm"][0] / 2] * 2
    d["camera"]["focal_mm"] *= rng.uniform(0.75, 1.25)
    m = {"profile": "conic", "radius_mm": rng.uniform(22.0, 45.0), "conic_constant": rng.uniform(-3.0, -0.6)}
    if rng.uniform() < 0.5:
        m = {**m, "profile": "asphere", "coefficients": [rng.uniform(-8e-7, 8e-7), 0.0]}
    d["mirror"] = {**m, "rim_radius_mm": RIM_MM, "apex_height_mm": d["mirror"]["apex_height_mm"],
                   "axis_offset_mm": d["mirror"]["axis_offset_mm"]}
    return calib_mod.from_dict(d, "<random camera>")


def _found(images: list[np.ndarray], jpeg: int | None) -> tuple[list, list[np.ndarray]]:
    """The corners found in the images written as files (PNG, or JPEG at quality ``jpeg``), and the images read back."""
    with tempfile.TemporaryDirectory() as folder:
        paths = []
        for k, img in enumerate(images):
            paths.append(Path(folder) / (f"board_{k:02d}.jpg" if jpeg else f"board_{k:02d}.png"))
            cv2.imwrite(str(paths[-1]), img, [cv2.IMWRITE_JPEG_QUALITY, jpeg] if jpeg else [])
        read = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
        return corners_mod.detect_board_images(paths, SPEC.cols, SPEC.rows, SPEC.square_mm), read


def _corner_errors(dets: list, truth: dict) -> np.ndarray:
    out = []
    for d, e in zip(dets, truth["images"]):
        if d.corners_px is not None:
            ref = corners_mod.BoardCorners(d.file, np.array(e["corners_px"]), np.array(e["board_mm"]), "found",
                                           d.image_size)
            out.append(corners_mod.match_to_reference(d, ref))
    return np.concatenate(out) if out else np.array([np.nan])


def run_case(k: int, seed: int, n_boards: int, jpeg: int | None = None) -> dict:
    rng = np.random.default_rng(seed + k)
    true = random_camera(rng)
    row = {"case": k, "size": "x".join(map(str, true.image_size)), "mirror": true.mirror.profile}
    try:
        images, truth = mirror_boards.render_set(true, SPEC, n_boards, seed=seed + k, progress=None)
    except mirror_boards.BoardError as e:
        return {**row, "skipped": str(e)}
    dets, images = _found(images, jpeg)
    err = _corner_errors(dets, truth)
    row.update(found=sum(d.corners_px is not None for d in dets), corner_median_px=float(np.nanmedian(err)),
               corner_p95_px=float(np.nanpercentile(err, 95)))
    t0 = time.perf_counter()
    try:
        res = pipeline.calibrate_from_boards(dets, images, rim_radius_mm=RIM_MM)
    except StepError as e:
        return {**row, "error": str(e)}
    cmp = record.compare_with_truth(res.fit.calib, true)
    ratios = [r["error_over_resolution"] for r in cmp["map"]]
    return {**row, "fit_s": time.perf_counter() - t0, "mean_px": res.fit.mean_error_px,
            "loo_px": res.validation["mean_error_px"], "ok": res.ok, "rim": res.rim is not None,
            "fitted": res.fit.calib.mirror.profile, "ratios": ratios}


def _fmt(x) -> str:
    return "  -  " if x is None or x != x else f"{x:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--boards", type=int, default=10, help="boards rendered per case")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jpeg", type=int, metavar="Q", help="re-encode the images as JPEG at this quality")
    ap.add_argument("--serial", action="store_true", help="no worker process (the command uses one)")
    a = ap.parse_args()
    if not a.serial:
        workers.enable()
    print("case size       mirror  found corners med/p95 px | fit s  mean px  left-out | rim verdict "
          "| map error / resolution at 1, 2, 3, 5 m")
    rows = []
    for k in range(a.cases):
        r = run_case(k, a.seed, a.boards, a.jpeg)
        rows.append(r)
        head = f"{k:4d} {r['size']:<10} {r['mirror']:<7}"
        if "skipped" in r or "error" in r:
            print(f"{head} {r.get('skipped') or r.get('error')}", flush=True)
            continue
        print(f"{head} {r['found']:3d}/{a.boards:<3d} {r['corner_median_px']:.3f}/{r['corner_p95_px']:.3f}   | "
              f"{r['fit_s']:5.1f}  {r['mean_px']:.4f}  {r['loo_px']:.4f}  | {'yes' if r['rim'] else 'no ':<3} "
              f"{'good' if r['ok'] else 'doubtful':<8}| " + " ".join(_fmt(x) for x in r["ratios"]), flush=True)
    fitted = [r for r in rows if "ratios" in r]
    worst = [max((x for x in r["ratios"] if x is not None and x == x), default=np.inf) for r in fitted]
    print(f"\n{len(fitted)} of {len(rows)} cases fitted; within 0.3 of the resolution at every distance: "
          f"{sum(w <= 0.3 for w in worst)}; within the resolution: {sum(w <= 1.0 for w in worst)}; "
          f"more than the resolution off with a good verdict: "
          f"{sum(w > 1.0 and r['ok'] for w, r in zip(worst, fitted))}")


if __name__ == "__main__":
    main()
