"""``catamap boards``'s figures: the shared OCamCalib sets beside their
published anchors and OpenCV omnidir on the same corners, and catamap's own
renders against their truth (the optics alone, then the whole chain with a
field frame and ``calibrate --hold-optics``).

Real sets (../shared/data/ocamcalib): each set with the toolbox's corners
(corners.json), with those refined on the images as ``--refine-corners``
does (moved onto the junctions, those with none dropped), and with
catamap's own detected corners; mean and RMS
reprojection error, the leave-one-out error, OpenCV omnidir's on the same
corners, the time (median of --runs runs).

Renders: for the knocked preset and random knocks, render-boards' 15 boards
(7x11, 30 mm) -> the fit from the reference robot's optics -> the distance
map's error at 1, 2, 3 and 5 m against the truth, as a fraction of the
resolution (ground from the truth, the assembly's turn matched); then the
robot's field frame (the knocked scene) calibrated with --hold-optics on the
boards' optics, its map error against the true map beside half the
resolution; with --unknown also the fit with no base (camera and mirror
unknown), its optics' map error against the truth.

    python bench/boards_real.py [--runs 3] [--knocks 2] [--skip-real] [--skip-renders] [--unknown] [--serial]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from catamap.calibrate import evaluate
from catamap.calibrate import pipeline as field_pipeline
from catamap.calibrate.boards import corners as corners_mod
from catamap.calibrate.boards import omnidir, pipeline, record
from catamap.model import calibration as calib_mod
from catamap.model.presets import knocked_preset, random_knock
from catamap.synth import mirror_boards, render
from catamap.synth.chessboard import BoardSpec
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene
from catamap.util import workers
from catamap.util.fileio import read_image

OCAM = Path(__file__).resolve().parents[2] / "shared" / "data" / "ocamcalib"
ANCHORS = {"vmr": "OCamCalib 0.490; sub-pixel corners 0.336; Urban 0.304; OpenCV omnidir RMS 0.346 (published)",
           "mei": "OpenCV omnidir RMS 0.384 (published)"}


def _fit(dets, images, base=None, truth=None):
    t0 = time.perf_counter()
    res = pipeline.calibrate_from_boards(dets, images, base=base)
    dt = time.perf_counter() - t0
    used = res.fit.boards
    om = omnidir.omnidir_report_entry([b.corners_px for b in used], [b.board_mm for b in used],
                                      tuple(res.fit.calib.image_size))
    cmp = record.compare_with_truth(res.fit.calib, truth) if truth is not None else None
    return res, om, dt, cmp


def real_sets(runs: int) -> None:
    if not (OCAM / "vmr" / "corners.json").exists():
        print(f"no {OCAM}: the real sets are skipped")
        return
    print("set  corners   mean px  RMS px  left-out px | OpenCV omnidir mean / RMS px | time s (median)")
    for name in ("vmr", "mei"):
        (cols, rows), square, given = corners_mod.load_corners_json(OCAM / name / "corners.json")
        images = [read_image(d.file, grey=True) for d in given]
        t0 = time.perf_counter()
        found = [corners_mod.find_board_corners(img, cols, rows, square, path=d.file)
                 for img, d in zip(images, given)]
        t_detect = time.perf_counter() - t0
        refined = [corners_mod.refined_given(d, corners_mod.check_given_corners(img, d.corners_px, d.board_mm))
                   if d.corners_px is not None else d for img, d in zip(images, given)]
        for label, dets in (("toolbox", given), ("refined", refined), ("catamap", found)):
            times, res = [], None
            for _ in range(runs):
                res, om, dt, _ = _fit(dets, images)
                times.append(dt)
            f = res.fit
            extra = f" (+{t_detect:.1f} s to find them)" if label == "catamap" else ""
            print(f"{name:<4} {label:<8} {f.mean_error_px:7.4f} {f.rms_px:7.4f} {res.validation['mean_error_px']:9.4f}"
                  f"   | {om.get('mean_error_px', float('nan')):7.4f} / {om.get('rms_px', float('nan')):6.4f}"
                  f"               | {statistics.median(times):5.1f}{extra}", flush=True)
        print(f"     anchors: {ANCHORS[name]}")


def _render_boards(true, seed):
    spec = BoardSpec(7, 11, 30.0)
    images, truth = mirror_boards.render_set(true, spec, 15, seed=seed)
    with tempfile.TemporaryDirectory() as d:
        paths = mirror_boards.write_set(d, images, truth)
        pngs = [p for p in paths if p.suffix == ".png"]
        t0 = time.perf_counter()
        dets = corners_mod.detect_board_images(pngs, 7, 11, 30.0)
        t_detect = time.perf_counter() - t0
    return dets, images, t_detect


def _field_chain(true, boards_calib):
    """The knocked scene's frame of ``true``, calibrated with --hold-optics
    on the boards' optics (the ground and robot centre from the reference)."""
    scene = load_scene("knocked")
    img, t = render.render(true, scene)
    ref = calib_mod.reference()
    base = boards_calib.with_values({k: ref.get(k) for k in record.UNSEEN})
    res = field_pipeline.calibrate(img, base, compute_map=False,
                                   options=field_pipeline.Options(fields=(load_field(scene.field),),
                                                                  hold_optics=True))
    return evaluate.map_error_by_distance(res.calib, t["x_mm"], t["y_mm"], t["status"]), res.verdict.ok


def renders(knocks: int, unknown: bool = False) -> None:
    rng = np.random.default_rng(14)
    robots = [("preset", knocked_preset())] + [(f"random{k}", random_knock(calib_mod.reference(), rng))
                                               for k in range(knocks)]
    print("\nrenders: 15 boards 7x11 (30 mm) -> the fit from the reference's optics -> map error / resolution at "
          "1, 2, 3, 5 m; then the field frame with --hold-optics: median mm against half the resolution")
    for name, true in robots:
        dets, images, t_detect = _render_boards(true, seed=len(name))
        res, om, dt, cmp = _fit(dets, images, base=calib_mod.reference(), truth=true)
        optics = " ".join(f"{r['error_over_resolution']:.2f}" for r in cmp["map"])
        rows, ok = _field_chain(true, res.fit.calib)
        chain = " ".join(f"{r['median_mm']:.1f}/{0.5 * r['resolution_mm_per_px']:.1f}" for r in rows)
        print(f"{name:<8} boards {len(res.fit.boards)}/15, mean {res.fit.mean_error_px:.3f} px "
              f"(omnidir {om.get('mean_error_px', float('nan')):.3f}), fit {dt:.1f} s + find {t_detect:.1f} s | "
              f"optics map/res {optics} | hold-optics chain {chain} mm (verdict {'good' if ok else 'doubtful'})",
              flush=True)
        if unknown:
            res_u, _, dt_u, cmp_u = _fit(dets, images, truth=true)
            print(f"{'':<8} camera and mirror unknown: mean {res_u.fit.mean_error_px:.3f} px, fit {dt_u:.1f} s, "
                  f"optics map/res " + " ".join(f"{r['error_over_resolution']:.2f}" for r in cmp_u["map"])
                  + f" ({'good' if res_u.ok else 'doubtful'})", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="runs of each real-set fit, for the time's median")
    ap.add_argument("--knocks", type=int, default=2, help="random knocks beside the preset")
    ap.add_argument("--skip-real", action="store_true")
    ap.add_argument("--skip-renders", action="store_true")
    ap.add_argument("--unknown", action="store_true", help="also fit the renders with camera and mirror unknown")
    ap.add_argument("--serial", action="store_true", help="no worker process (the command uses one)")
    a = ap.parse_args()
    if not a.serial:
        workers.enable()
    print(f"fits {'in this process alone' if a.serial else 'shared with a worker process, as the command does'}")
    if not a.skip_real:
        real_sets(a.runs)
    if not a.skip_renders:
        renders(a.knocks, a.unknown)


if __name__ == "__main__":
    main()
