"""Errors of a calibration against a true map, and a field fit's residuals
binned by range and by azimuth."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from catamap.maps.distance_map import compute_map
from catamap.model.calibration import Calibration

if TYPE_CHECKING:   # the field fit and scipy.optimize load only with a command that fits
    from catamap.calibrate.field_fit import FitResult


def map_error_by_distance(calib_est: Calibration, truth_x: np.ndarray, truth_y: np.ndarray,
                          truth_status: np.ndarray, radii_mm: tuple = (1000, 2000, 3000, 5000),
                          band: float = 0.1) -> list[dict]:
    """Distance-map error of a calibration against a true map.

    For the valid true pixels whose true range lies within ``band`` of each
    radius: median and 95th percentile of the ground-position error (mm),
    and the resolution there (median mm/px of the true map's neighbourhood
    is not stored; the estimated map's is used).  ``truth_*``: (H, W) true
    map (mm, status 0 = valid).  Returns one dict per radius: r_mm, count,
    median_mm, p95_mm, resolution_mm_per_px."""
    m = compute_map(calib_est)
    r_true = np.hypot(truth_x, truth_y)
    ok = (truth_status == 0) & (m.status == 0)
    err = np.hypot(m.x_mm - truth_x, m.y_mm - truth_y)
    rows = []
    for R in radii_mm:
        sel = ok & (np.abs(r_true - R) <= band * R)
        e = err[sel]
        res = m.resolution_mm_per_px[sel]
        rows.append({"r_mm": R, "count": int(e.size),
                     "median_mm": float(np.median(e)) if e.size else math.nan,
                     "p95_mm": float(np.percentile(e, 95)) if e.size else math.nan,
                     "resolution_mm_per_px": float(np.median(res)) if e.size else math.nan})
    return rows


def residual_tables(res: FitResult, frame: int = 0) -> tuple[list, list]:
    """Residual line distances (mm) of one frame binned by range and by
    azimuth (robot frame): two lists of rows [bin, pixels, median mm, 90th
    percentile mm]."""
    d = res.residuals_mm[frame]
    r = res.ranges_mm[frame]
    a = np.degrees(res.azimuth_rad[frame]) % 360
    by_r = []
    for lo, hi in ((0, 1000), (1000, 2000), (2000, 3000), (3000, 5000), (5000, 8000)):
        s = (r >= lo) & (r < hi)
        if s.sum():
            by_r.append([f"{lo / 1000:.0f}-{hi / 1000:.0f} m", int(s.sum()), float(np.median(d[s])),
                         float(np.percentile(d[s], 90))])
    by_a = []
    for k in range(8):
        s = (a >= 45 * k) & (a < 45 * (k + 1)) & (r < 5000)
        if s.sum():
            by_a.append([f"{45 * k}-{45 * (k + 1)} deg", int(s.sum()), float(np.median(d[s])),
                         float(np.percentile(d[s], 90))])
    return by_r, by_a

