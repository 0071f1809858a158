"""REPORT.json of ``catamap boards``: the record that checks read.

Each image's corners are listed with their board positions in the same
order and the board's pose in MODEL.md's camera frame (p = R [X, Y, 0] + t),
so that anyone can re-project them through an independent tracer of
MODEL.md.  Against a render's truth, the fitted optics are also compared as
distance maps: the ground and the robot frame, which the boards do not see,
are taken from the truth, so the map error is the optics' own.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.calibrate.boards import start
from catamap.calibrate.boards.pipeline import BoardsResult, residual_smoothness
from catamap.calibrate.evaluate import map_error_by_distance
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.model.errors import CalibrationError
from catamap.model.mounting import turned_about_axis

# what the boards do not see, taken from the truth for the map comparison; the
# turn of the camera and mirror about the axis, which the boards leave to their
# poses, is fitted to the true map as a field frame would give it
UNSEEN = ("ground.mirror_height_mm", "ground.tilt_deg", "robot.center_offset_mm")
TURN_RANGE_DEG = 10.0


def _rounded(a, digits: int = 4):
    return None if a is None else np.round(np.asarray(a, dtype=np.float64), digits).tolist()


def axis_pixel(calib: calib_mod.Calibration) -> list[float]:
    """Where the mirror axis (its apex) images, px."""
    m = calib.mirror
    u, v = project.pixel_from_camera_point(calib, np.array([[m.axis_offset_mm[0], m.apex_height_mm,
                                                             m.axis_offset_mm[1]]]))
    return [float(u[0]), float(v[0])]


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def image_entries(result: BoardsResult, detections: list) -> list[dict]:
    """One entry per image given, in order; images without a board keep
    their reason and null corners."""
    fitted = {b.file: b for b in result.fit.boards}
    loo = dict(zip([b.file for b in result.fit.boards], result.validation["per_image_mean_px"]))
    out = []
    for d in detections:
        b = fitted.get(d.file)
        if b is None:
            out.append({"file": d.file, "corners_px": _rounded(d.corners_px), "board_mm": _rounded(d.board_mm),
                        "R": None, "t_mm": None, "mean_error_px": None, "reprojected_px": None,
                        "reason": d.reason if d.corners_px is None else "no pose of the model fits this board"})
            continue
        e = np.hypot(*b.residuals_px.T)
        out.append({"file": d.file, "corners_px": _rounded(b.corners_px), "board_mm": _rounded(b.board_mm),
                    "R": _rounded(b.R, 9), "t_mm": _rounded(b.t_mm, 5), "mean_error_px": float(e.mean()),
                    "reprojected_px": _rounded(b.corners_px + b.residuals_px), "reason": "found",
                    "note": getattr(d, "note", ""),
                    "left_out_mean_error_px": loo.get(d.file),
                    "residual_smoothness": _finite_or_none(residual_smoothness(b))})
    return out


def _turn_aligned(calib: calib_mod.Calibration, truth_map) -> calib_mod.Calibration:
    """``calib`` turned about the mirror axis (:func:`turned_about_axis`) to
    best match the true map at 1 to 3 m (median ground error over a sample
    of pixels)."""
    r = np.hypot(truth_map.x_mm, truth_map.y_mm)
    vv, uu = np.nonzero((truth_map.status == 0) & (r > 800) & (r < 3500))
    pick = np.linspace(0, len(uu) - 1, min(3000, len(uu))).astype(int)
    u, v = uu[pick].astype(float), vv[pick].astype(float)
    tx, ty = truth_map.x_mm[vv[pick], uu[pick]], truth_map.y_mm[vv[pick], uu[pick]]
    def err(phi):
        x, y, st = trace.ground_from_pixel(turned_about_axis(calib, phi), u, v)
        e = np.hypot(x - tx, y - ty)[st == 0]
        return float(np.median(e)) if e.size else np.inf

    from scipy.optimize import minimize_scalar  # deferred: only the --truth comparison needs it

    best = minimize_scalar(err, bounds=(-TURN_RANGE_DEG, TURN_RANGE_DEG), method="bounded",
                           options={"xatol": 1e-3})
    return turned_about_axis(calib, float(best.x))


def compare_with_truth(calib: calib_mod.Calibration, truth: calib_mod.Calibration,
                       radii_mm: tuple = (1000, 2000, 3000, 5000)) -> dict:
    """The fitted optics against the true calibration: the distance map's
    error at ``radii_mm`` with the ground and robot frame taken from the
    truth and the assembly's turn about the axis matched to the true map
    (what a field frame gives), each radius also as a fraction of the resolution there."""
    seen = calib.with_values({k: truth.get(k) for k in UNSEEN})
    tm = compute_map(truth)
    seen = _turn_aligned(seen, tm)
    rows = map_error_by_distance(seen, tm.x_mm, tm.y_mm, tm.status, radii_mm)
    for r in rows:
        res = r["resolution_mm_per_px"]
        r["error_over_resolution"] = r["median_mm"] / res if res and res == res else None
    return {"map": rows}


def _in_form_of(truth: calib_mod.Calibration, fitted: calib_mod.Calibration) -> calib_mod.Calibration:
    """The truth with its mirror in the fitted profile's form, where one has it."""
    try:
        if fitted.mirror.profile == "conic":
            return start.as_conic(truth)
        if fitted.mirror.profile == "asphere":
            return start.as_asphere(start.as_conic(truth), len(fitted.mirror.shape.get("coefficients", ())))
    except ValueError:
        pass
    return truth


def report_dict(result: BoardsResult, detections: list, board: dict, omnidir: dict,
                anchors: list[dict] | None = None, truth: calib_mod.Calibration | None = None) -> dict:
    """The REPORT.json document (see the module docstring and docs/boards.md)."""
    f = result.fit
    params = [dict(p) for p in f.parameters]
    if truth is not None:
        same_form = _in_form_of(truth, f.calib)
        for p in params:
            try:
                p["truth"] = float(same_form.get(p["name"]))
            except (KeyError, ValueError, TypeError, IndexError, AttributeError, CalibrationError):
                p["truth"] = None
    doc = {
        "mean_error_px": f.mean_error_px, "rms_px": f.rms_px, "median_error_px": f.median_error_px,
        "board": board, "image_size": list(f.calib.image_size), "centre_px": axis_pixel(f.calib),
        "boards_used": len(f.boards), "images_given": len(detections),
        "images": image_entries(result, detections),
        "validation": result.validation,
        "opencv_omnidir": omnidir,
        "parameters": params,
        "scale_held_by": f.gauge,
        "mirror_models": result.models,
        "rim": result.rim,
        "notes": f.notes,
        "verdict": {"ok": result.ok, "doubts": result.doubts},
        "time_s": f.time_s,
    }
    if anchors:
        doc["anchors"] = anchors
    if truth is not None:
        doc["truth"] = compare_with_truth(f.calib, truth)
    return doc
