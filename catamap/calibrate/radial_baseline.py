"""The radial-only model many teams use, distance = a tan(b rho) about an
image centre (NuBot's form), fitted to the same line pixels as the full fit:
a measured baseline for the full model."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from catamap.calibrate.field_fit import Frame
from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model.calibration import Calibration
from catamap.synth.field import Field, field_from_robot
from catamap.util.fit2d import fit_rigid_2d
from catamap.util.jit import threads_for

# the fit's stages: the bounded cost's scale c, px
_STAGES_PX = (6.0, 2.5, 1.0)
# the radial model's pixels must map within this range (mm)
_RANGE_MM = 7000


@dataclass
class RadialModel:
    """distance_mm = a tan(b rho_px) about an image centre (NuBot's form),
    the ground azimuth following the image azimuth (mirror-reversed): one
    distance per image radius, no tilt, no offset."""

    cu: float
    cv: float
    a_mm: float
    b_per_px: float

    def ground_from_pixel(self, u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame (x, y) mm of pixels (u, v) (any shape)."""
        du = np.asarray(u, float) - self.cu
        dv = np.asarray(v, float) - self.cv
        rho = np.hypot(du, dv)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = self.a_mm * np.tan(np.clip(self.b_per_px * rho, 0, 1.55))
            s = np.where(rho > 0, r / rho, 0.0)
        # image up -> robot front (+x), image right -> robot left (+y)
        return -dv * s, du * s


def fit_tan_model(rho_px: np.ndarray, r_mm: np.ndarray) -> tuple[float, float]:
    """(a_mm, b_per_px) of the radial model r = a tan(b rho) through image
    radii ``rho_px`` and ground ranges ``r_mm`` (least squares, errors
    relative to 2 % of the range plus 10 mm; b below 1.55 / max(rho))."""
    rho = np.asarray(rho_px, float)
    r = np.asarray(r_mm, float)
    b_hi = 1.55 / max(float(rho.max()), 1.0) * 1e3
    fit = least_squares(lambda q: (q[0] * np.tan(q[1] * 1e-3 * rho) - r) / (0.02 * r + 10.0),
                        [1000.0, 0.6 * b_hi], bounds=([1.0, 1e-3], [1e5, b_hi]))
    return float(fit.x[0]), float(fit.x[1]) * 1e-3


def _radial_starts(base: Calibration, frame: Frame, start_ab) -> tuple[float, float, list]:
    """The image centre (cu, cv) px and the (a_mm, b_per_px) starts of the fit."""
    m = compute_map(base)
    rim = analysis.rim_in_image(base)
    cu, cv = frame.rim[:2] if frame.rim is not None else rim["center_px"]
    # start: a tan(b rho) through the starting calibration's map along rows
    ys, xs = np.nonzero(m.valid & (m.r_mm < 6000))
    rho = np.hypot(xs - cu, ys - cv)
    rr = m.r_mm[ys, xs].astype(float)
    if start_ab is not None:
        return cu, cv, [(float(start_ab[0]), float(start_ab[1]))]
    # two starts, the better fit kept (the bounded cost has neighbouring
    # minima that match lines to their neighbours): b fixed and the median
    # a, and a tan(b rho) fitted to the base map's ranges
    b0 = 1.2 / max(rho.max(), 1.0)
    starts = [(float(np.median(rr / np.tan(b0 * np.maximum(rho, 1.0)))), b0)]
    sel = np.random.default_rng(0).choice(rho.size, min(rho.size, 4000), replace=False)
    starts.append(fit_tan_model(rho[sel], rr[sel]))
    return cu, cv, starts


def _model(z) -> RadialModel:
    """The radial model of the fit's vector z = [cu, cv, a, 1000 b, pose...]."""
    return RadialModel(z[0], z[1], z[2], z[3] / 1000)


def _pose_of(p0, z) -> tuple:
    return (p0[0] + 1000 * z[4], p0[1] + 1000 * z[5], p0[2] + z[6])


def _bounded_line_cost(z, c, near, frame: Frame, field: Field, p0):
    x, y = _model(z[:4]).ground_from_pixel(frame.u_px, frame.v_px)
    X, Y = field_from_robot(_pose_of(p0, z), x, y)
    e = field.distance_to_lines(X, Y) / frame.res_mm_per_px
    e = np.where(np.isfinite(e) & near, e, 1e3)
    return c * e / np.sqrt(c * c + e * e)


def _within(z, frame: Frame):
    """The pixels within range, chosen at each stage's start (as the full fit
    does: chosen per evaluation, the fit could pull pixels inside)."""
    x, y = _model(z[:4]).ground_from_pixel(frame.u_px, frame.v_px)
    return np.hypot(x, y) < _RANGE_MM


def fit_radial_model(base: Calibration, frame: Frame, field: Field, pose: tuple | None = None,
                     start_ab: tuple | None = None) -> tuple[RadialModel, tuple]:
    """Fit the radial model and the pose to the same line pixels as the full
    fit (same bounded cost, same per-pixel weights).

    ``pose`` (x_mm, y_mm, heading_rad) starts the pose instead of
    ``frame.pose0``; ``start_ab`` = (a_mm, b_per_px) starts the model
    instead of the base calibration's map.  Returns (RadialModel, pose)."""
    cu, cv, starts = _radial_starts(base, frame, start_ab)
    p0 = np.array(pose if pose is not None else frame.pose0, float)
    best = None
    with threads_for(0):
        for a0, b0 in starts:
            z = np.r_[cu, cv, a0, b0 * 1000, 0.0, 0.0, 0.0]
            for c in _STAGES_PX:
                sol = least_squares(_bounded_line_cost, z, args=(c, _within(z, frame), frame, field, p0),
                                    method="trf", diff_step=1e-5, x_scale=np.r_[5, 5, 50, 0.05, 1, 1, 0.05],
                                    xtol=1e-10, ftol=1e-10, max_nfev=200)
                z = sol.x
            if best is None or sol.cost < best[0]:
                best = (sol.cost, z)
    z = best[1]
    return _model(z[:4]), _pose_of(p0, z)


def radial_map_error(model: RadialModel, truth_x: np.ndarray, truth_y: np.ndarray, truth_status: np.ndarray,
                     radii_mm: tuple = (1000, 2000, 3000, 5000), band: float = 0.1, align: bool = True) -> list[dict]:
    """Map error of the radial model against the true map.  With ``align``
    the model's map is first moved by the best rigid motion onto the true
    one (its robot frame is the image centre's, with an unknown heading),
    which favours the baseline.  ``truth_*``: (H, W) true map.  Returns
    one dict per radius: r_mm, count, median_mm, p95_mm."""
    H, W = truth_status.shape
    vv, uu = np.nonzero(truth_status == 0)
    x, y = model.ground_from_pixel(uu, vv)
    tx, ty = truth_x[vv, uu], truth_y[vv, uu]
    r_true = np.hypot(tx, ty)
    ok = np.isfinite(x) & (r_true < 6000)
    if align:
        theta, t = fit_rigid_2d(np.c_[x[ok], y[ok]], np.c_[tx[ok], ty[ok]])
        c, s = math.cos(theta), math.sin(theta)
        x, y = c * x - s * y + t[0], s * x + c * y + t[1]
    err = np.hypot(x - tx, y - ty)
    rows = []
    for Rr in radii_mm:
        s = np.isfinite(err) & (np.abs(r_true - Rr) <= band * Rr)
        e = err[s]
        rows.append({"r_mm": Rr, "count": int(e.size), "median_mm": float(np.median(e)) if e.size else math.nan,
                     "p95_mm": float(np.percentile(e, 95)) if e.size else math.nan})
    return rows

