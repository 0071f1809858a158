"""How far a field fit's own uncertainty leaves the map: the parameters'
posterior covariance pushed through the trace to ground points at given
distances from the robot.

Lines seen in a few directions only (a robot near a field corner, say)
leave combinations of the ground tilt, the mirror height and the optics
that the residual cannot see but that move the map; this is where they
show.  The covariance is the fit's (:func:`catamap.calibrate.field_fit.
fit_field`), in the noise its residuals assume; the poses are marginalised
out (they place the robot on the field, not the map in the robot frame).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import project, trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import Geometry

RADII_MM = (1000.0, 2000.0, 3000.0)
N_DIRECTIONS = 36
# the parameter step of the central differences, in posterior sigmas
STEP_SIGMAS = 0.01


def _ground(calib: Calibration, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 2) robot-frame ground points (mm) of pixels (u, v)."""
    x, y, _ = trace.ground_from_pixel(Geometry(calib, exact_lens=True), u, v)
    return np.stack([x, y], axis=1)


def _ground_jacobian(calib: Calibration, keys: Sequence[str], steps: np.ndarray, u: np.ndarray,
                     v: np.ndarray) -> np.ndarray:
    """(N, 2, K) derivative of the pixels' ground points (mm) by each key
    (central differences, ``steps`` in the keys' units; 0 for a key not moved)."""
    d = np.zeros((u.size, 2, len(keys)))
    for k, (key, h) in enumerate(zip(keys, steps)):
        if h <= 0:
            continue
        x0 = float(calib.get(key))
        hi = _ground(calib.with_values({key: x0 + h}, validate=False), u, v)
        lo = _ground(calib.with_values({key: x0 - h}, validate=False), u, v)
        d[:, :, k] = (hi - lo) / (2.0 * h)
    return d


def _largest(m: np.ndarray, fn) -> np.ndarray:
    """(N,) ``fn`` of each finite (2, 2) matrix of ``m``; NaN for one with a
    NaN (a point half a pixel from the rim or the horizon): LAPACK fails the
    whole batch on a single one."""
    out = np.full(m.shape[0], np.nan)
    ok = np.isfinite(m).all(axis=(1, 2))
    if ok.any():
        out[ok] = fn(m[ok])
    return out


def _resolution(calib: Calibration, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) radial resolution (mm/px): the larger singular value of d(x, y)/d(u, v)."""
    du = (_ground(calib, u + 0.5, v) - _ground(calib, u - 0.5, v))
    dv = (_ground(calib, u, v + 0.5) - _ground(calib, u, v - 0.5))
    jac = np.stack([du, dv], axis=2)          # (N, 2, 2): columns d/du, d/dv
    return _largest(jac, lambda j: np.linalg.svd(j, compute_uv=False)[:, 0])


def map_sigma_by_distance(calib: Calibration, keys: Sequence[str], cov: ArrayLike,
                          radii_mm: Sequence[float] = RADII_MM, n_directions: int = N_DIRECTIONS) -> list[dict]:
    """The map's one-sigma error that the fit's covariance leaves, by distance.

    Parameters
    ----------
    calib : Calibration
        The fitted calibration.
    keys : sequence of str, length K
        The fitted keys, in the order of ``cov``.
    cov : (K, K) array_like
        Their posterior covariance, in the keys' units.
    radii_mm : sequence of float
        Distances from the robot centre (mm).
    n_directions : int
        Ground points per distance, evenly spaced in azimuth.

    Returns
    -------
    list of dict
        Per distance: ``r_mm``; ``points``, how many of the ring's points the
        image sees; ``sigma_mm``, the median over them of the larger
        semi-axis of the ground point's one-sigma error ellipse;
        ``resolution_mm_per_px``, the median resolution there.  NaN where no
        point is seen.
    """
    c = np.asarray(cov, float)
    if c.shape != (len(keys), len(keys)):
        raise ValueError(f"cov is {c.shape}, expected ({len(keys)}, {len(keys)}) for the keys given")
    steps = STEP_SIGMAS * np.sqrt(np.clip(np.diag(c), 0.0, None))
    phi = np.linspace(0.0, 2.0 * np.pi, n_directions, endpoint=False)
    r_all = np.repeat(np.asarray(radii_mm, float), n_directions)
    u, v, st = project.pixel_from_ground(calib, r_all * np.tile(np.cos(phi), len(radii_mm)),
                                         r_all * np.tile(np.sin(phi), len(radii_mm)))
    seen = (st == 0) & np.isfinite(u) & np.isfinite(v)
    big = np.full(r_all.size, np.nan)
    res = np.full(r_all.size, np.nan)
    if seen.any():
        # every ring's points in one trace per parameter step
        d = _ground_jacobian(calib, keys, steps, u[seen], v[seen])
        cxy = np.einsum("nik,kl,njl->nij", d, c, d)
        big[seen] = np.sqrt(np.clip(_largest(cxy, lambda m: np.linalg.eigvalsh(m)[:, -1]), 0.0, None))
        res[seen] = _resolution(calib, u[seen], v[seen])
    rows = []
    for r in radii_mm:
        at = (r_all == r) & seen
        ok = at & np.isfinite(big) & np.isfinite(res)
        rows.append({"r_mm": float(r), "points": int(at.sum()),
                     "sigma_mm": float(np.median(big[ok])) if ok.any() else float("nan"),
                     "resolution_mm_per_px": float(np.median(res[ok])) if ok.any() else float("nan")})
    return rows
