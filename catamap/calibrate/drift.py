"""Has a robot's calibration moved (a knock)?  The verdict from ordinary
match frames: pose-only fits under the stored calibration, then a joint
refit, compared with their uncertainties and by the map's change."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from catamap.calibrate.field_fit import FIT_PARAMS, FieldProblem, fit_field, solve_stages
from catamap.calibrate.frames import prepare_frame
from catamap.maps.distance_map import compute_map
from catamap.model.calibration import Calibration
from catamap.synth.field import Field
from catamap.util.jit import threads_for


def _pose_only(calib, frames, field) -> list[float]:
    """Fit each frame's pose alone under ``calib``; move the frames' starts
    there and return their median residuals (px)."""
    before = []
    with threads_for(0):
        prob = FieldProblem(calib, frames, field, FIT_PARAMS)
        npar = len(prob.keys)
        z = np.zeros(npar + 3 * len(frames))
        mask = np.zeros(z.size, bool)
        mask[npar:] = True
        z, _ = solve_stages(prob, z, [(8.0, 4000.0), (2.0, 6000.0), (1.0, 6000.0)], mask, max_nfev=60)
        errs = prob.line_errors_mm(z)
        for (d, _r, _), fr in zip(errs, frames):
            before.append(float(np.median(d / fr.res_mm_per_px)))
        for fr, k in zip(frames, range(len(frames))):
            q = z[npar + 3 * k: npar + 3 * k + 3]
            fr.pose0 = np.array([fr.pose0[0] + 1000 * q[0], fr.pose0[1] + 1000 * q[1], fr.pose0[2] + q[2]])
    return before


def _map_shift(calib, refit) -> tuple:
    """(median mm that ground points move between the two maps at 1, 2, 3 m, the first map)."""
    m0, m1 = compute_map(calib), compute_map(refit)
    ok = m0.valid & m1.valid
    shift = np.hypot(m0.x_mm - m1.x_mm, m0.y_mm - m1.y_mm)
    change = {}
    for R in (1000, 2000, 3000):
        s = ok & (np.abs(m0.r_mm - R) < 0.05 * R)
        change[R] = float(np.median(shift[s])) if s.any() else math.nan
    return change, m0


def drift(calib: Calibration, images: list, masks: list, field: Field,
          progress: Callable[[str, float], None] | None = None) -> dict:
    """Has a robot's calibration moved (a knock)?

    From ordinary match frames: each frame's line pixels are fitted with
    the pose alone under the stored calibration, then the calibration is
    refitted jointly over all frames.  The verdict compares the residuals
    and the parameter changes with their uncertainties.

    Returns
    -------
    dict
        ``moved`` (bool), ``residual_before_px`` and ``residual_after_px``
        (per frame), ``changed_params`` (rows of the refit), ``map_shift_mm``
        ({1000, 2000, 3000: mm}) and ``refit`` (FitResult).
    """
    frames = []
    for i, (img, mk) in enumerate(zip(images, masks)):
        if progress:
            progress(f"frame {i + 1}/{len(images)}", i / max(len(images), 1))
        fr, _ = prepare_frame(img, calib, mk, field)
        frames.append(fr)
    before = _pose_only(calib, frames, field)
    res = fit_field(calib, frames, field, progress=progress)
    after = [float(np.median(d / fr.res_mm_per_px)) for d, fr in zip(res.residuals_mm, frames)]
    moved = [p for p in res.params if abs(p["value"] - p["start"]) > 3 * max(p["sigma"], 1e-12) and p["determined"]]
    change, m0 = _map_shift(calib, res.calib)
    res_1m = m0.resolution_at(1000.0)["median"]
    verdict = bool(np.median(before) > 1.5 * max(np.median(after), 0.05) and change[1000] > 0.5 * res_1m)
    return {"moved": verdict, "residual_before_px": before, "residual_after_px": after,
            "changed_params": moved, "map_shift_mm": change, "refit": res}
