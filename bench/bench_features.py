"""Features and the full automatic mode: timing at 640 x 480 and accuracy
against the renderer's truth (printed as extra JSON fields).

    python bench/run.py features        # or: calibrate

Accuracy: the reference robot and random knocks (catamap.knock.random_knock,
seeds 1-8, rendered with the "knocked" scene) at the renderer's default
noise and at double noise.  Errors are maxima over those frames; the map
errors are the automatic mode's map against the true map, per radius
(pixels whose true ground distance is within 5 % of it), beside the true
map's resolution there and the chapter's claimed error.
"""

from __future__ import annotations

import numpy as np

from catamap.calibrate import from_features, pipeline
from catamap.detect.features import find_features
from catamap.detect.planes import planes
from catamap.detect.rim import find_rim, rim_guess_from_calib
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.synth.scene import load_scene

RADII = (1000.0, 2000.0, 3000.0, 5000.0)
CHAPTER_MM = {1000.0: 15.0, 2000.0: 40.0, 3000.0: None, 5000.0: 200.0}
SEEDS = (None, 1, 2, 3, 4, 5, 6, 7, 8)
NOISES = (1.0, 2.0)

_cache: dict = {}


def _frames():
    if "frames" not in _cache:
        from catamap.model import presets as knock
        from catamap.synth import render

        ref = calib_mod.reference()
        out = []
        for seed in SEEDS:
            c = ref if seed is None else knock.random_knock(ref, seed)
            for noise in NOISES:
                img, truth = render.render(c, "reference" if seed is None else "knocked", noise_scale=noise)
                out.append((seed, noise, c, img, truth))
        _cache["frames"] = out
    return _cache["frames"]


def _field():
    if "field" not in _cache:
        from catamap.synth.field import load_field

        _cache["field"] = load_field(load_scene("knocked").field)
    return _cache["field"]


def _ref_frame():
    return _frames()[0][3]


def _angle(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def feature_errors(res, truth) -> dict:
    """The automatic mode's features against the renderer's truth: rim
    centre and radius, lens centre (px), heading, worst post angle (degrees,
    inf when the count differs), mask intersection over union."""
    d = from_features.features_dict(res.features, res.parameters)
    e = {
        "rim_center_px": float(np.hypot(*(np.array(d["rim"]["center_px"]) - truth["rim_center_px"]))),
        "rim_radius_px": float(abs(d["rim"]["radius_px"] - truth["rim_radius_px"])),
        "lens_center_px": float(np.hypot(*(np.array(d["lens"]["center_px"]) - truth["lens_center_px"]))),
        "heading_deg": float(abs(_angle(d["body"]["heading_deg"] - truth["heading_deg"]))),
    }
    got = np.sort([p["angle_deg"] for p in d["posts"]])
    want = np.sort(truth["post_angles_deg"])
    e["post_angle_deg"] = float(np.max(np.abs(_angle(got - want)))) if got.size == want.size else float("inf")
    m, tm = res.mask, truth["mask"]
    e["mask_iou"] = float(((m == 1) & (tm == 1)).sum() / ((m == 1) | (tm == 1)).sum())
    return e


def accuracy() -> dict:
    ref = calib_mod.reference()
    worst = {"rim_center_px": 0.0, "rim_radius_px": 0.0, "lens_center_px": 0.0, "heading_deg": 0.0,
             "post_angle_deg": 0.0, "mask_iou_min": 1.0, "heading_true_ground_deg": 0.0,
             "heading_after_field_fit_deg": 0.0}
    per_r = {R: [] for R in RADII}
    res_r = {R: [] for R in RADII}
    frames = []
    for seed, noise, c, img, truth in _frames():
        res = pipeline.calibrate(img, ref, compute_map=True)
        e = feature_errors(res, truth)
        for k in worst:
            if k not in e and k != "mask_iou_min":
                continue
            if k == "mask_iou_min":
                worst[k] = min(worst[k], e["mask_iou"])
            else:
                worst[k] = max(worst[k], e[k])
        # the heading again with the true hmf and ground tilt in the base
        # (what the image cannot give; the robot frame's x axis lies in the
        # tilted ground)
        base_g = ref.with_values({"ground.mirror_height_mm": c.ground.mirror_height_mm,
                                  "ground.tilt_deg": list(c.ground.tilt_deg)})
        rg = pipeline.calibrate(img, base_g, compute_map=False)
        dg = from_features.features_dict(rg.features, rg.parameters)
        e["heading_true_ground_deg"] = float(abs(_angle(dg["body"]["heading_deg"] - truth["heading_deg"])))
        worst["heading_true_ground_deg"] = max(worst["heading_true_ground_deg"], e["heading_true_ground_deg"])
        # and after the field-line fit (calibrate --field), which finds the
        # ground tilt that the body outline cannot tell from a shift
        rf = pipeline.calibrate(img, ref, compute_map=False, field_model=_field())
        df_ = from_features.features_dict(rf.features, rf.parameters)
        e["heading_after_field_fit_deg"] = float(abs(_angle(df_["body"]["heading_deg"] - truth["heading_deg"])))
        key = "heading_after_field_fit_deg"
        worst[key] = max(worst[key], e[key])
        frames.append({"seed": seed, "noise": noise, **{k: round(v, 4) for k, v in e.items()}})
        # the map against the true map
        true_map = compute_map(c)
        ok = (res.dmap.status == 0) & (truth["status"] == 0)
        rt = np.hypot(truth["x_mm"], truth["y_mm"])
        err = np.hypot(res.dmap.x_mm - truth["x_mm"], res.dmap.y_mm - truth["y_mm"])
        for R in RADII:
            sel = ok & (np.abs(rt - R) <= 0.05 * R)
            if sel.any():
                per_r[R].append(err[sel])
                res_r[R].append(true_map.resolution_mm_per_px[sel & (true_map.status == 0)])
    mp = {}
    for R in RADII:
        if per_r[R]:
            a = np.concatenate(per_r[R])
            rr = np.concatenate(res_r[R])
            mp[f"{R / 1000:.0f}m"] = {"median_mm": round(float(np.median(a)), 1),
                                      "p95_mm": round(float(np.percentile(a, 95)), 1),
                                      "resolution_mm_per_px": round(float(np.median(rr)), 1),
                                      "chapter_mm": CHAPTER_MM[R], "pixels": int(a.size)}
        else:
            mp[f"{R / 1000:.0f}m"] = "not in view"
    return {"accuracy_worst": {k: round(v, 4) for k, v in worst.items()},
            "targets": {"rim_center_px": 0.3, "rim_radius_px": 0.3, "lens_center_px": 0.5, "heading_deg": 0.5,
                        "post_angle_deg": 0.5, "mask_iou_min": 0.98},
            "frames": frames, "map_error_vs_truth": mp}


def _features():
    find_features(_ref_frame(), calib_mod.reference())


def _rim_only():
    img = _ref_frame()
    find_rim(planes(img), rim_guess_from_calib(calib_mod.reference(), (640, 480)),
             planes_enc=planes(img, gamma=1.0))


def _calibrate():
    pipeline.calibrate(_ref_frame(), calib_mod.reference(), compute_map=True)


def _map_only():
    compute_map(calib_mod.reference().with_values({"mirror.apex_height_mm": 110.0 + np.random.rand()}))


BENCHMARKS = [
    {"name": "features 640x480 (rim, lens, body, posts)", "run": _features, "baseline": _rim_only,
     "baseline_name": "rim only", "target_ms": None, "repeat": 7},
    {"name": "calibrate 640x480 (features, parameters, mask, map)", "run": _calibrate, "baseline": _map_only,
     "baseline_name": "compute_map alone (new calibration)", "target_ms": 1000.0, "repeat": 7,
     "extra": accuracy},
]
