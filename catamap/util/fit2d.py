"""Two-dimensional fits on image points, and the image-angle convention.

Points are image pixels (u, v) = (column, row) with v down.  Image angles are
degrees counter-clockwise from the image's +u axis as displayed:
``atan2(-(v - vc), u - uc)``, in [0, 360).

Functions::

    image_angle_deg(du, dv)            -> degrees in [0, 360)
    fit_circle(u, v)                   -> (cu, cv, r)   algebraic (Kasa)
    ransac_circle(u, v, tol_px)        -> (cu, cv, r)   three-point consensus
    fit_circle_robust(u, v, ...)       -> (cu, cv, r, inliers, rms)  geometric, Huber
    ellipse_params(u, v)               -> (cu, cv, a, b, angle_deg)
    fit_ellipse(u, v)                  -> dict (FEATURES.json layout) or None
    fit_line(u, v)                     -> (point, unit direction)  total least squares
    line_distance(u, v, point, dirn)   -> |distance| of points from a line
    fit_rigid_2d(p, q)                 -> (theta_rad, t)  q ~ R(theta) p + t, least squares
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike


def wrap_deg(a_deg: float) -> float:
    """An angle in degrees reduced to [-180, 180) (one already there is returned as it is, unrounded)."""
    a = float(a_deg)
    return a if -180.0 <= a < 180.0 else (a + 180.0) % 360.0 - 180.0


def image_angle_deg(du: ArrayLike, dv: ArrayLike) -> np.ndarray:
    """Image angle of offsets (du, dv) with v down.

    Parameters
    ----------
    du, dv : array_like, same shape
        Offsets in pixels along +u (right) and +v (down).

    Returns
    -------
    ndarray, the broadcast shape
        Degrees counter-clockwise from +u as displayed, in [0, 360).
    """
    return np.degrees(np.arctan2(-np.asarray(dv, float), np.asarray(du, float))) % 360.0


def fit_circle(u: ArrayLike, v: ArrayLike) -> tuple[float, float, float]:
    """Least-squares (Kasa) circle through points.

    Parameters
    ----------
    u, v : array_like, (N,)
        Point coordinates in pixels (N >= 3).

    Returns
    -------
    cu, cv, r : float
        Centre and radius in pixels.
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    A = np.column_stack((2 * u, 2 * v, np.ones_like(u)))
    b = u * u + v * v
    (cu, cv, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    return float(cu), float(cv), float(math.sqrt(c + cu * cu + cv * cv))


def ransac_circle(u: np.ndarray, v: np.ndarray, tol_px: float, trials: int = 600,
                  seed: int = 0) -> tuple[float, float, float]:
    """The circle through three of the points that has the most points within
    ``tol_px`` of it.

    Parameters
    ----------
    u, v : ndarray, (N,)
        Point coordinates in pixels.
    tol_px : float
        Inlier distance in pixels.
    trials : int
        Number of random point triples.
    seed : int
        Seed of the triples (fixed: the result is repeatable).

    Returns
    -------
    cu, cv, r : float
        Centre and radius in pixels.
    """
    rng = np.random.default_rng(seed)
    n = u.size
    i = rng.integers(0, n, size=(trials, 3))
    x1, y1, x2, y2, x3, y3 = u[i[:, 0]], v[i[:, 0]], u[i[:, 1]], v[i[:, 1]], u[i[:, 2]], v[i[:, 2]]
    d = 2 * (x1 * (y2 - y3) + x2 * (y3 - y1) + x3 * (y1 - y2))
    ok = np.abs(d) > 1e-6
    d = np.where(ok, d, 1.0)
    s1, s2, s3 = x1 ** 2 + y1 ** 2, x2 ** 2 + y2 ** 2, x3 ** 2 + y3 ** 2
    cu = (s1 * (y2 - y3) + s2 * (y3 - y1) + s3 * (y1 - y2)) / d
    cv = (s1 * (x3 - x2) + s2 * (x1 - x3) + s3 * (x2 - x1)) / d
    r = np.hypot(x1 - cu, y1 - cv)
    res = np.abs(np.hypot(u[None, :] - cu[:, None], v[None, :] - cv[:, None]) - r[:, None])
    score = np.where(ok, (res < tol_px).sum(axis=1), -1)
    k = int(np.argmax(score))
    return float(cu[k]), float(cv[k]), float(r[k])


def _huber_cost(res: np.ndarray, scale: float) -> float:
    a = np.abs(res)
    return float(np.sum(np.where(a <= scale, 0.5 * res * res, scale * a - 0.5 * scale * scale)))


def _huber_circle(u: np.ndarray, v: np.ndarray, cu: float, cv: float, r: float, scale: float,
                  steps: int = 50) -> tuple[float, float, float]:
    """The circle minimising the Huber loss (scale px) of the points' signed
    distances, from (cu, cv, r): Gauss-Newton on the reweighted squares, a
    step halved while it raises the loss (the Huber loss is convex in the
    residuals, so the reweighted step descends near the minimum)."""
    p = np.array([cu, cv, r], float)
    for _ in range(steps):
        du, dv = u - p[0], v - p[1]
        d = np.maximum(np.hypot(du, dv), 1e-12)
        res = d - p[2]
        w = np.minimum(1.0, scale / np.maximum(np.abs(res), 1e-300))
        J = np.stack([-du / d, -dv / d, -np.ones_like(d)], axis=1)
        JW = J * w[:, None]
        try:
            step = np.linalg.solve(JW.T @ J, -(JW.T @ res))
        except np.linalg.LinAlgError:
            break
        cost = _huber_cost(res, scale)
        for _ in range(20):
            q = p + step
            if _huber_cost(np.hypot(u - q[0], v - q[1]) - q[2], scale) <= cost:
                break
            step *= 0.5
        else:
            break
        p = q
        if np.max(np.abs(step)) < 1e-10 * max(1.0, abs(p[2])):
            break
    return float(p[0]), float(p[1]), float(p[2])


def fit_circle_robust(u: ArrayLike, v: ArrayLike, scale: float = 0.7, iterations: int = 4,
                      ransac_px: float = 0.0) -> tuple[float, float, float, np.ndarray, float]:
    """Geometric circle fit with a Huber loss after an algebraic start, and
    rejection of points farther than max(1.5 px, 3 robust sigma).

    Parameters
    ----------
    u, v : array_like, (N,)
        Point coordinates in pixels.
    scale : float
        Huber scale in pixels.
    iterations : int
        Rounds of rejection and refit (stops early below 8 inliers).
    ransac_px : float
        If non-zero, start from :func:`ransac_circle` with this tolerance
        (for edge points with many outliers) instead of :func:`fit_circle`.

    Returns
    -------
    cu, cv, r : float
        Centre and radius in pixels.
    inliers : ndarray of bool, (N,)
    rms : float
        RMS residual of the inliers in pixels (inf without inliers).
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    keep = np.ones(u.size, bool)
    if ransac_px:
        cu, cv, r = ransac_circle(u, v, ransac_px)
    else:
        cu, cv, r = fit_circle(u, v)
    for _ in range(iterations):
        res = np.hypot(u - cu, v - cv) - r
        sig = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        keep = np.abs(res) < max(1.5, 3.0 * sig)
        if keep.sum() < 8:
            break
        cu, cv, r = _huber_circle(u[keep], v[keep], cu, cv, r, scale)
    res = np.hypot(u - cu, v - cv) - r
    rms = float(np.sqrt(np.mean(res[keep] ** 2))) if keep.any() else math.inf
    return float(cu), float(cv), float(abs(r)), keep, rms


def ellipse_params(u: ArrayLike, v: ArrayLike) -> tuple[float, float, float, float, float]:
    """Ellipse through points (OpenCV's least squares).

    Parameters
    ----------
    u, v : array_like, (N,)
        Point coordinates in pixels (N >= 5).

    Returns
    -------
    cu, cv : float
        Centre in pixels.
    a, b : float
        Semi-axes in pixels, a >= b.
    angle_deg : float
        Image angle of the a axis, in [0, 180).
    """
    (cu, cv), (w, h), ang = cv2.fitEllipse(np.c_[u, v].astype(np.float32))
    if w >= h:
        a, b, th = 0.5 * w, 0.5 * h, ang
    else:
        a, b, th = 0.5 * h, 0.5 * w, ang + 90.0
    # OpenCV's angle turns +u towards +v (clockwise as displayed)
    return cu, cv, a, b, (-th) % 180.0


def fit_ellipse(u: ArrayLike, v: ArrayLike) -> dict | None:
    """:func:`ellipse_params` in the FEATURES.json layout.

    Parameters
    ----------
    u, v : array_like, (N,)
        Point coordinates in pixels.

    Returns
    -------
    dict or None
        ``center_px`` [u, v], ``semi_axes_px`` [a, b] with a >= b, and
        ``angle_deg``, the image angle of the a axis in [0, 180); None with
        fewer than 20 points.
    """
    if len(u) < 20:
        return None
    eu, ev, a, b, ang = ellipse_params(u, v)
    return {"center_px": [float(eu), float(ev)], "semi_axes_px": [float(a), float(b)],
            "angle_deg": float(ang)}


def fit_line(u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Total least-squares line through points.

    Parameters
    ----------
    u, v : array_like, (N,)
        Point coordinates in pixels, in order along the line.

    Returns
    -------
    point : ndarray, (2,)
        The points' centroid in pixels.
    direction : ndarray, (2,)
        Unit direction, pointing from the first towards the last point.
    """
    P = np.c_[u, v]
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    d = vt[0]
    if (P[-1] - P[0]) @ d < 0:
        d = -d
    return c, d


def line_distance(u: ArrayLike, v: ArrayLike, point: ArrayLike, direction: ArrayLike) -> np.ndarray:
    """Distances (px) of points (u, v) from the line through ``point`` along
    the unit ``direction`` (as :func:`fit_line` returns them); shapes of u, v."""
    return np.abs((np.asarray(u, float) - point[0]) * -direction[1] + (np.asarray(v, float) - point[1]) * direction[0])


def fit_rigid_2d(p: ArrayLike, q: ArrayLike) -> tuple[float, np.ndarray]:
    """The rotation and translation that best carry points ``p`` onto ``q``
    (least squares, no reflection): ``q ~ R(theta) p + t``.

    Parameters
    ----------
    p, q : (N, 2) array_like
        Corresponding points, any one unit; N >= 2.

    Returns
    -------
    theta_rad : float
        Counter-clockwise rotation (rad).
    t : (2,) ndarray
        Translation, in the points' unit.
    """
    a, b = np.asarray(p, float), np.asarray(q, float)
    ca, cb = a.mean(0), b.mean(0)
    da, db = a - ca, b - cb
    theta = math.atan2(float(np.sum(da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0])), float(np.sum(da * db)))
    c, s = math.cos(theta), math.sin(theta)
    return theta, cb - np.array([c * ca[0] - s * ca[1], s * ca[0] + c * ca[1]])
