"""Self-calibration accuracy and speed on rendered frames with truth.

For the knocked preset and random knocks (MODEL.md ranges) on the knocked
scene: the distance-map error against the true map (median and 95th
percentile at 1, 2, 3, 5 m) of
  - the full chain from the frame alone (features, parameters, field fit),
  - the automatic mode alone (features and parameters),
  - a radial-only model (distance = a tan(b rho) about the rim centre, fitted
    to the same line pixels; its map rigidly aligned to the truth first,
    which favours it),
next to the resolution there and half of it (the target); and the full
chain once more with the lens calibrated first (its focal length and radial
correction held in the base, off by the lens calibration's worst measured
errors).  The timing is the
full chain (`calibrate --field`), the baseline the automatic mode alone.
"""

import os
import time

import numpy as np

from catamap.calibrate import evaluate, frames, from_features, pipeline, radial_baseline
from catamap.model import calibration as calib_mod
from catamap.model.presets import knocked_preset, random_knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene

N_RANDOM = int(os.environ.get("CATAMAP_BENCH_KNOCKS", "4"))
SCENE = load_scene("knocked")
FIELD = load_field(SCENE.field)
REF = calib_mod.reference()


def _frames():
    out = [("preset", knocked_preset())]
    rng = np.random.default_rng(2026)
    for k in range(N_RANDOM):
        out.append((f"random{k}", random_knock(REF, rng)))
    return out


_CACHE = {}


def _rendered(name, true):
    if name not in _CACHE:
        _CACHE[name] = render.render(true, SCENE)
    return _CACHE[name]


def _table(rows):
    return {f"{r['r_mm'] / 1000:.0f}m": [round(r["median_mm"], 1), round(r["p95_mm"], 1)] for r in rows}


def _evaluate():
    res_all = {}
    for name, true in _frames():
        img, truth = _rendered(name, true)
        t0 = time.perf_counter()
        result = pipeline.calibrate(img, REF, compute_map=False, field_model=FIELD)
        dt = (time.perf_counter() - t0) * 1000
        fit = result.field_fit
        full = evaluate.map_error_by_distance(result.calib, truth["x_mm"], truth["y_mm"], truth["status"])
        _, auto_c = from_features.parameters_from_features(REF, result.features)
        auto = evaluate.map_error_by_distance(auto_c, truth["x_mm"], truth["y_mm"], truth["status"])
        mask = pipeline.ground_mask(result.features, auto_c)
        fr, _ = frames.prepare_frame(img, auto_c, mask, FIELD, pose_hint=fit.poses[0])
        rm, _ = radial_baseline.fit_radial_model(auto_c, fr, FIELD)
        radial = radial_baseline.radial_map_error(rm, truth["x_mm"], truth["y_mm"], truth["status"])
        # the workflow with the lens calibrated first (catamap lens): the
        # base holds its focal length and radial correction, off by the lens
        # calibration's worst measured errors (docs/lens.md: focal 0.12 %,
        # C(theta) 6.5e-5 rad; here at theta = 0.5 rad through k3)
        k = list(true.lens.radial_correction)
        k[3] += 6.5e-5 / 0.5 ** 3
        lens_base = REF.with_values({"camera.focal_mm": true.camera.focal_mm * 1.0012, "lens.radial_correction": k})
        lens_res = pipeline.calibrate(img, lens_base, compute_map=False, field_model=FIELD, hold_lens=True)
        lens_rows = evaluate.map_error_by_distance(lens_res.calib, truth["x_mm"], truth["y_mm"], truth["status"])
        res_all[name] = {
            "calibrate_ms": round(dt, 1),
            "resolution_mm_per_px": {f"{r['r_mm'] / 1000:.0f}m": round(r["resolution_mm_per_px"], 1) for r in full},
            "full_median_p95_mm": _table(full),
            "auto_only_median_p95_mm": _table(auto),
            "radial_only_aligned_median_p95_mm": _table(radial),
            "full_below_half_resolution": {
                f"{r['r_mm'] / 1000:.0f}m": bool(max(r["median_mm"], r["p95_mm"]) < 0.5 * r["resolution_mm_per_px"])
                for r in full},
            "lens_calibrated_median_p95_mm": _table(lens_rows),
            "lens_calibrated_below_half_resolution": {
                f"{r['r_mm'] / 1000:.0f}m": bool(r["median_mm"] < 0.5 * r["resolution_mm_per_px"]
                                                 and r["p95_mm"] < 0.5 * r["resolution_mm_per_px"]) for r in lens_rows},
        }
    return res_all


def _accuracy():
    return {"frames": _evaluate()}


def _run_full():
    img, _ = _rendered("preset", knocked_preset())
    pipeline.calibrate(img, REF, compute_map=True, field_model=FIELD)


def _run_auto():
    img, _ = _rendered("preset", knocked_preset())
    pipeline.calibrate(img, REF, compute_map=True)


BENCHMARKS = [
    {"name": "calibrate_field_640x480", "run": _run_full, "target_ms": 2000.0, "repeat": 5,
     "baseline": _run_auto, "baseline_name": "automatic mode alone (features, parameters, map)",
     "extra": _accuracy},
]
