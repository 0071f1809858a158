"""Measured floor points (the chapter's validation, calibration mats): read
them, check a calibration against them, and fit a calibration to them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from catamap.calibrate.field_fit import FIT_PARAMS
from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import Geometry
from catamap.util.fileio import InputError
from catamap.util.jit import threads_for

POINT_PARAMS = FIT_PARAMS + (
    ("camera.ccd_rotation_deg[0]", 2.5, "deg"),
    ("robot.center_offset_mm[0]", 10.0, "mm"),
    ("robot.center_offset_mm[1]", 10.0, "mm"),
)


def read_points(path: str | Path) -> np.ndarray:
    """A POINTS.csv: rows ``u, v, x_mm, y_mm`` (a header line is allowed;
    ``#`` starts a comment).  Returns (N, 4) float64; errors name the file
    and the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read as text ({exc})") from None
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p.strip() for p in line.replace(";", ",").split(",")]
        if len(parts) == 1:
            parts = line.split()
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows and n == 1 or (not rows and any(c.isalpha() for c in line)):
                continue  # a header
            raise InputError(f"{path}: line {n}: expected four numbers u, v, x_mm, y_mm, got {line!r}") from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise InputError(f"{path}: line {n}: expected four finite numbers u, v, x_mm, y_mm, got {line!r}")
        rows.append(vals)
    if not rows:
        raise InputError(f"{path}: no points (expected rows u, v, x_mm, y_mm)")
    return np.array(rows)


def check_points(calib: Calibration, points: np.ndarray, bins_mm: tuple = (0, 1500, 2500, 4000, 6000, 1e9)) -> dict:
    """Errors of a calibration at measured floor points ((N, 4): u, v, x_mm, y_mm).

    Returns per point (u, v, measured x/y, mapped x/y, error mm, resolution
    mm/px there, error in px) and a table by measured distance with the
    resolution and the chapter's figures."""
    u, v, xm, ym = points.T
    x, y, st = trace.ground_from_pixel(calib, u, v)
    err = np.hypot(x - xm, y - ym)
    m = compute_map(calib)
    ui = np.clip(np.rint(u).astype(int), 0, m.shape[1] - 1)
    vi = np.clip(np.rint(v).astype(int), 0, m.shape[0] - 1)
    res = m.resolution_mm_per_px[vi, ui].astype(float)
    r = np.hypot(xm, ym)
    rows = []
    for lo, hi in zip(bins_mm[:-1], bins_mm[1:]):
        s = (r >= lo) & (r < hi) & (st == 0)
        if not s.any():
            continue
        claim = analysis.CHAPTER_ERROR_MM
        near = min(claim, key=lambda R: abs(R - np.median(r[s])))
        rows.append({"range": f"{lo / 1000:g}-{hi / 1000:g} m" if hi < 1e8 else f"> {lo / 1000:g} m",
                     "count": int(s.sum()), "median_mm": float(np.median(err[s])), "max_mm": float(err[s].max()),
                     "resolution_mm_per_px": float(np.median(res[s])),
                     "within_2_resolution": float(np.mean(err[s] < 2 * res[s])),
                     "chapter_mm": f"+-{claim[near]:.0f} at {near / 1000:.0f} m"})
    return {"u": u, "v": v, "x_mm": x, "y_mm": y, "status": st, "error_mm": err, "resolution": res,
            "table": rows}


def fit_points(base: Calibration, points: np.ndarray, params: tuple = POINT_PARAMS) -> dict:
    """Fit the calibration to measured floor points (u, v, x_mm, y_mm).

    The residual of each point is its mapped position's error in the
    robot frame divided by the local resolution (so every point counts in
    image pixels), with a soft-L1 loss; the priors of :data:`POINT_PARAMS`
    regularise what the points cannot separate.  Points in the robot frame
    also fix the sensor spin and the robot centre, which the field fit
    cannot.  Returns {"calib", "params" (rows as the field fit's), "cost"}."""
    u, v, xm, ym = points.T
    keys = [k for k, _, _ in params]
    sig = np.array([s for _, s, _ in params])
    th0 = np.array([float(base.get(k)) for k in keys])
    m = compute_map(base)
    ui = np.clip(np.rint(u).astype(int), 0, m.shape[1] - 1)
    vi = np.clip(np.rint(v).astype(int), 0, m.shape[0] - 1)
    res = np.nan_to_num(m.resolution_mm_per_px[vi, ui].astype(float), nan=50.0)
    res = np.maximum(res, 2.0)

    def fun(z):
        c = base.with_values(dict(zip(keys, th0 + sig * z)), validate=False)
        x, y, st = trace.ground_from_pixel(Geometry(c, exact_lens=True), u, v)
        ex = np.where(st == 0, (x - xm) / res, 50.0)
        ey = np.where(st == 0, (y - ym) / res, 50.0)
        return np.concatenate([ex, ey, z])

    with threads_for(0):
        sol = least_squares(fun, np.zeros(len(keys)), method="trf", loss="soft_l1", f_scale=2.0,
                            diff_step=1e-4, xtol=1e-10, ftol=1e-10, max_nfev=200)
    theta = th0 + sig * sol.x
    calib = base.with_values(dict(zip(keys, theta)))
    cov = np.linalg.pinv(sol.jac.T @ sol.jac)
    rows = [{"key": k, "unit": un, "start": float(a), "value": float(b),
             "sigma": float(math.sqrt(max(cov[i, i], 0)) * s), "prior_sigma": s,
             "determined": bool(math.sqrt(max(cov[i, i], 0)) < 0.5)}
            for i, ((k, s, un), a, b) in enumerate(zip(params, th0, theta))]
    return {"calib": calib, "params": rows, "cost": float(sol.cost)}

