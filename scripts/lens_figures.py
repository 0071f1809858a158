"""Pictures and accuracy table of docs/lens.md.

    python scripts/lens_figures.py               # figures + table, seeds 0-4
    python scripts/lens_figures.py --seeds 0     # quicker
    python scripts/lens_figures.py --supersample-study   # detector error vs supersampling
    python scripts/lens_figures.py --noise-study         # accuracy vs noise and blur

For each lens (the reference 4 mm lens and the chapter's 6 mm lens) and
each seed: render 15 boards (8x5 inner corners, 2.5 mm squares, default
noise, blur and supersampling) with catamap.chessboard, detect and fit them
with catamap.lenscal exactly as ``catamap lens`` does, compare with the
renderer's truth, and print one markdown table row.  Seed 0's fits give
docs/lens_*.png.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate import lens as lc
from catamap.model import calibration as calib_mod
from catamap.report import lens as lens_report
from catamap.synth import chessboard as cb
from catamap.util.fileio import write_png

DOCS = Path(__file__).resolve().parents[1] / "docs"
SPEC = cb.BoardSpec(8, 5, 2.5)


def montage(images, cols=5, scale=0.25):
    small = [cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) for im in images]
    h, w = small[0].shape
    rows = math.ceil(len(small) / cols)
    out = np.full((rows * (h + 4), cols * (w + 4)), 255, np.uint8)
    for k, im in enumerate(small):
        r, c = divmod(k, cols)
        out[r * (h + 4):r * (h + 4) + h, c * (w + 4):c * (w + 4) + w] = im
    return out


def run(lens_name, seed, folder, count=15):
    calib = cb.builtin_or_load(lens_name)
    t0 = time.perf_counter()
    images, truth = cb.render_set(calib, SPEC, count, seed=seed)
    t_render = time.perf_counter() - t0
    cb.write_set(folder, images, truth)
    t0 = time.perf_counter()
    dets = lc.detect_images(lc.image_paths([str(folder)]), SPEC, calib.image_size)
    # the fit never sees the truth: its base is the reference robot whatever the lens
    fit = lc.calibrate_lens(calib_mod.reference(), SPEC, dets)
    t_fit = time.perf_counter() - t0
    cmp = lc.compare_with_truth(fit, truth)
    return images, truth, fit, cmp, t_render, t_fit


def supersample_study(seed=1):
    """Detected corners against the true ones, 15 reference-lens boards, for
    several supersampling factors and without noise."""
    calib = calib_mod.reference()
    print("| supersample | noise (levels) | corner error RMS (px) | max (px) |")
    print("|---|---|---|---|")
    for ss, noise in ((4, 2.0), (6, 2.0), (8, 2.0), (16, 2.0), (8, 0.0)):
        images, truth = cb.render_set(calib, SPEC, 15, seed=seed, supersample=ss, noise=noise)
        err = []
        for img, b in zip(images, truth["boards"]):
            d = lc.detect_corners(img, SPEC)
            ok = np.all(np.isfinite(d.corners), axis=1)
            tc = np.asarray(b["corners_px"])
            err.append(np.linalg.norm(d.corners[ok][:, None] - tc[None], axis=2).min(axis=1))
        e = np.concatenate(err)
        print(f"| {ss} | {noise:g} | {np.sqrt(np.mean(e ** 2)):.4f} | {e.max():.3f} |", flush=True)


def noise_study(seed=0):
    """The reference-lens fit on 15 boards at more noise and blur than the default."""
    print("| noise (levels) | blur (px) | focal error | max C error (rad) | RMS (px) | OpenCV RMS (px) | rejected |")
    print("|---|---|---|---|---|---|---|")
    calib = calib_mod.reference()
    for noise, blur in ((0.0, 0.7), (2.0, 0.7), (5.0, 0.7), (8.0, 0.7), (2.0, 1.5)):
        with tempfile.TemporaryDirectory() as tmp:
            images, truth = cb.render_set(calib, SPEC, 15, seed=seed, noise=noise, blur_px=blur)
            cb.write_set(tmp, images, truth)
            dets = lc.detect_images(lc.image_paths([tmp]), SPEC, calib.image_size)
            fit = lc.calibrate_lens(calib, SPEC, dets)
            c = lc.compare_with_truth(fit, truth)
        print(f"| {noise:g} | {blur:g} | {c['focal_error_pct']:+.3f} % | {c['C_max_abs_error_rad']:.1e} | "
              f"{c['rms_px']:.4f} | {c['rms_opencv_px']:.4f} | {len(fit.rejected)} |", flush=True)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds (default 0-4)")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--supersample-study", action="store_true",
                    help="only print the detector's corner error against supersampling")
    ap.add_argument("--noise-study", action="store_true", help="only print the fit's accuracy against noise and blur")
    args = ap.parse_args(argv)
    if args.supersample_study:
        supersample_study()
        return 0
    if args.noise_study:
        noise_study()
        return 0
    seeds = [int(s) for s in args.seeds.split(",")]
    print("| lens | seed | focal error | OpenCV focal error | sigma(htf) | max C error (rad) | C at theta_max | "
          "RMS (px) | OpenCV RMS (px) | principal point error (px) | corner error (px) | fit (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    worst = {}
    for lens_name in ("reference", "6mm"):
        for seed in seeds:
            with tempfile.TemporaryDirectory() as tmp:
                images, truth, fit, cmp, t_render, t_fit = run(lens_name, seed, Path(tmp))
            c = cmp
            print(f"| {lens_name} | {seed} | {c['focal_error_pct']:+.3f} % | {c['focal_opencv_error_pct']:+.3f} % | "
                  f"{100 * fit.sigma['htf'] / c['focal_true_mm']:.3f} % | {c['C_max_abs_error_rad']:.1e} | "
                  f"{c['C_true_at_theta_max_rad']:.1e} | {c['rms_px']:.4f} | {c['rms_opencv_px']:.4f} | "
                  f"({c['principal_point_error_px'][0]:+.2f}, {c['principal_point_error_px'][1]:+.2f}) | "
                  f"{c['detector_rms_px']:.4f} | {fit.timing['fit_s']:.2f} |", flush=True)
            w = worst.setdefault(lens_name, [0.0, 0.0, 0.0])
            w[0] = max(w[0], abs(c["focal_error_pct"]))
            w[1] = max(w[1], c["C_max_abs_error_rad"])
            w[2] = max(w[2], c["rms_px"])
            if seed == seeds[0] and not args.no_figures:
                tk = truth["calibration"]["lens"]["radial_correction"]
                tag = "" if lens_name == "reference" else "_6mm"
                write_png(DOCS / f"lens_correction{tag}.png", lens_report.correction_png(fit, tk))
                if lens_name == "reference":
                    write_png(DOCS / "lens_boards.png", montage(images))
                    write_png(DOCS / "lens_coverage.png", lens_report.coverage_png(fit))
                    write_png(DOCS / "lens_residuals.png", lens_report.residuals_png(fit))
                print(f"<!-- {lens_name} seed {seed}: k fitted {c['k_fit'][2]:.5f}, {c['k_fit'][3]:.5f} "
                      f"+- {fit.sigma['k2']:.5f}, {fit.sigma['k3']:.5f}; true {c['k_true'][2]}, {c['k_true'][3]}; "
                      f"render {t_render:.1f} s -->")
    for k, (f, C, r) in worst.items():
        print(f"\nworst over seeds, {k}: focal {f:.3f} %, C {C:.1e} rad, RMS {r:.4f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
