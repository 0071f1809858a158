"""The field-line fit's section of the automatic mode's report: the grid and
the bird's-eye view before and after, the residuals by distance and by
azimuth, and the parameters found with their uncertainties."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.calibrate.evaluate import residual_tables
from catamap.calibrate.field_fit import FitResult
from catamap.model.calibration import Calibration
from catamap.report.html import Report
from catamap.synth.field import Field
from catamap.views import birdseye, flatten, grid_overlay


def report_section(res: FitResult, image: np.ndarray, start_calib: Calibration, field: Field) -> str:
    """HTML of the field-line fit for the automatic mode's report: the
    bird's-eye view and the grid before and after, the residuals by distance
    and by azimuth, and the parameters found with their uncertainties.
    ``image``: the (H, W, 3) uint8 frame; ``start_calib``: the calibration
    before the fit."""
    rep = Report("")
    rep.parts = []
    pose = res.poses[0]
    rep.paragraph(f"Pose on the field {field.name}: x {pose[0]:.0f} mm, y {pose[1]:.0f} mm, heading "
                  f"{math.degrees(pose[2]):.1f} deg, from {res.n_points[0]} line pixels; median residual "
                  f"{res.cost_px['median_px']:.2f} px.  Fit {res.timings_ms.get('fit_ms', 0):.0f} ms.")
    if res.ambiguous_poses and res.ambiguous_poses[0]:
        q = res.ambiguous_poses[0][0]
        rep.paragraph(f"The field's symmetry makes the pose ({q[0]:.0f}, {q[1]:.0f}) mm, "
                      f"{math.degrees(q[2]):.1f} deg equally good; the calibration is the same for both.")
    for title, c in (("before the fit", start_calib), ("after the fit", res.calib)):
        be = flatten(birdseye(image, c, mm_per_px=15.0, extent_mm=9000.0))
        gr = grid_overlay(image, c, field=field, pose=pose)
        rep.image(np.concatenate([gr, _fit_height(be, gr.shape[0])], axis=1),
                  f"grid and field lines on the image, and bird's-eye view, {title}")
    by_r, by_a = residual_tables(res)
    rep.paragraph("Line residuals (distance of each mapped line pixel to the nearest line centre):")
    rep.table(["range", "pixels", "median mm", "90th pct mm"], by_r)
    rep.table(["azimuth", "pixels", "median mm", "90th pct mm"], by_a)
    rows = [[p["key"], p["start"], p["value"], p["sigma"], p["prior_sigma"],
             "determined" if p["determined"] else "held near its prior"] for p in res.params]
    rep.paragraph("Parameters (uncertainty: 1 sigma from the Jacobian; 'determined' where it is below half the "
                  "prior spread):")
    rep.table(["key", "start", "fitted", "sigma", "prior sigma", "the image"], rows)
    rep.paragraph("Held: " + ", ".join(f"{h['key']} = {h['value']}" for h in res.held)
                  + " (a single frame cannot separate them from the pose; the body gives them).")
    return "\n".join(rep.parts)


def _fit_height(img, h):
    """``img`` resized to ``h`` rows (aspect kept)."""
    if img.shape[0] == h:
        return img
    w = int(round(img.shape[1] * h / img.shape[0]))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)

