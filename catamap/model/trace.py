"""The back-propagation trace: pixel -> sensor -> lens -> mirror -> ground.

The compiled scalar kernels here chain MODEL.md's steps for one (sub)pixel,
each step from its module (:mod:`~catamap.model.sensor`,
:mod:`~catamap.model.lens`, :mod:`~catamap.model.mirror`,
:mod:`~catamap.model.ground`); the public functions run them over arrays of
any shape on all cores.  Everything else in catamap (the distance map, the
renderer, the views, the fits, the projection) calls these: there is one
tracer.

Public functions (u, v in pixels, pixel centres at whole numbers; lengths
in mm; robot frame of REP-103)::

    ground_from_pixel(calib, u, v)      -> x_mm, y_mm, status
    ground_from_pixel_many(geoms, u, v) -> the same under M geometries, (M, ..)
    mirror_rays_from_pixel(calib, u, v) -> status, hit (.., 3), direction (.., 3)
    camera_rays_from_pixel(calib, u, v) -> world-side lens ray directions (.., 3)
    robot_from_camera(calib)            -> (R, O): p_robot = R (p_cam - O)

Status codes (MODEL.md): 0 valid, 1 the ray misses the mirror or meets it
beyond the rim, 2 at or above the horizon, 3 masked, 4 beyond the maximum
range.  Projections (:mod:`catamap.model.project`) add 5: seen by the
mirror but outside the image frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import layout as L
from catamap.model import mirror as mirror_mod
from catamap.model.geometry import CalibrationLike, Geometry, geometry
from catamap.model.ground import ground_point, ground_point_flat
from catamap.model.lens import lens_ray, lens_ray_flat
from catamap.model.mirror import conic
from catamap.util.jit import jit, pjit, prange, threads_for

# the scalar chain costs about 0.1 us a point, so a batch of this many
# (1 ms) outweighs the thread team's start-up several times over
SCALAR_SERIAL_BELOW = 10_000

VALID, MISS, HORIZON, MASKED, RANGE, OUTSIDE = 0, 1, 2, 3, 4, 5
STATUS_NAMES = {VALID: "valid", MISS: "misses the mirror", HORIZON: "at or above the horizon",
                MASKED: "masked", RANGE: "beyond the maximum range", OUTSIDE: "outside the image"}


# ---------------------------------------------------------------------------
# Scalar kernels: the chain
# ---------------------------------------------------------------------------

@jit(inline="always")
def _mirror_ray(u, v, P, kind, coef):
    """(status, hit point, reflected direction), camera frame."""
    dx, dy, dz = lens_ray(u, v, P)
    mcx, mtf, mcz = P[L.MCX], P[L.MTF], P[L.MCZ]
    t = mirror_mod.intersect_local(kind, coef, P[L.RIM], -mcx, -mtf, -mcz, dx, dy, dz)
    if t < 0.0:
        return MISS, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    hx, hy, hz = t * dx - mcx, t * dy - mtf, t * dz - mcz
    nx, ny, nz = mirror_mod.normal_local(kind, coef, hx, hy, hz)
    # reflection with the unnormalised normal: d - 2 (d.n)/(n.n) n
    f = 2.0 * (dx * nx + dy * ny + dz * nz) / (nx * nx + ny * ny + nz * nz)
    return VALID, hx + mcx, hy + mtf, hz + mcz, dx - f * nx, dy - f * ny, dz - f * nz


@jit(inline="always")
def _ground_one(u, v, P, kind, coef):
    """(status, x_mm, y_mm) in the robot frame for one (sub)pixel."""
    st, hx, hy, hz, rx, ry, rz = _mirror_ray(u, v, P, kind, coef)
    if st != VALID:
        return st, np.nan, np.nan
    hit, x, y = ground_point(hx, hy, hz, rx, ry, rz, P)
    if not hit:
        return HORIZON, np.nan, np.nan
    return VALID, x, y


@jit(inline="always")
def flat_chain_serves(kind, P) -> bool:
    """Whether :func:`ground_flat` traces this geometry: a conic mirror and
    the lens polynomial (the fits' exact lens has none)."""
    return kind == conic.KIND and P[L.LP] != 0.0


@jit(inline="always")
def ground_flat(u, v, P, coef):
    """:func:`_ground_one` for a conic mirror without branches, so that loops
    over pixels vectorise: (status, x_mm, y_mm, exact).  Where ``exact`` is
    False the caller must trace the pixel with :func:`_ground_one` (outside
    the lens polynomial, a ray along a paraboloid's axis)."""
    dx, dy, dz, exact = lens_ray_flat(u, v, P)
    mcx, mtf, mcz = P[L.MCX], P[L.MTF], P[L.MCZ]
    t, on_mirror, exact_t = conic.intersect_flat(coef, P[L.RIM], -mcx, -mtf, -mcz, dx, dy, dz)
    hx, hy, hz = t * dx - mcx, t * dy - mtf, t * dz - mcz
    nx, ny, nz = conic.normal(coef, hx, hy, hz)
    f = 2.0 * (dx * nx + dy * ny + dz * nz) / (nx * nx + ny * ny + nz * nz)
    down, x, y = ground_point_flat(hx + mcx, hy + mtf, hz + mcz, dx - f * nx, dy - f * ny, dz - f * nz, P)
    ok = on_mirror and down
    st = VALID if ok else (HORIZON if on_mirror else MISS)
    return st, x if ok else np.nan, y if ok else np.nan, exact and exact_t


@jit
def _ground_call(u, v, P, kind, coef):
    """:func:`_ground_one` as a real call, for kernels that trace one point
    many times (the Newton projection, the rim steps of the map's
    resolution): inlining the whole trace at each call site is slow to compile."""
    return _ground_one(u, v, P, kind, coef)


# ---------------------------------------------------------------------------
# Array kernels (parallel over points)
# ---------------------------------------------------------------------------

@pjit
def _ground_scalar_kernel(u, v, n, P, kind, coef, x, y, status):
    for i in prange(n):
        status[i], x[i], y[i] = _ground_one(u[i], v[i], P, kind, coef)


@pjit
def _ground_flat_kernel(u, v, n, P, coef, x, y, status, exact):
    for i in prange(n):
        status[i], x[i], y[i], exact[i] = ground_flat(u[i], v[i], P, coef)


@pjit
def _ground_fix_kernel(u, v, n, P, kind, coef, x, y, status, exact):
    for i in prange(n):
        if not exact[i]:
            status[i], x[i], y[i] = _ground_one(u[i], v[i], P, kind, coef)


@pjit
def _ground_many_kernel(u, v, n, Ps, kind, coefs, x, y, status):
    for k in prange(Ps.shape[0] * n):
        m = k // n
        i = k - m * n
        status[m, i], x[m, i], y[m, i] = _ground_one(u[i], v[i], Ps[m], kind, coefs[m])


@jit
def _ground_kernel(u, v, n, P, kind, coef, x, y, status):
    """Trace the first n points (u, v) into (x, y, status): conic mirrors by
    the vectorised path, then the points it hands back by the scalar chain
    (two loops: fused into one, the compiler would not vectorise it; whole
    arrays and a count, since slices would compile to a slower layout)."""
    if not flat_chain_serves(kind, P):
        _ground_scalar_kernel(u, v, n, P, kind, coef, x, y, status)
        return
    exact = np.empty(n, dtype=np.bool_)
    _ground_flat_kernel(u, v, n, P, coef, x, y, status, exact)
    _ground_fix_kernel(u, v, n, P, kind, coef, x, y, status, exact)


@pjit
def _rays_kernel(u, v, P, kind, coef, status, hit, rdir):
    for i in prange(u.size):
        st, hx, hy, hz, rx, ry, rz = _mirror_ray(u[i], v[i], P, kind, coef)
        status[i] = st
        hit[i, 0], hit[i, 1], hit[i, 2] = hx, hy, hz
        rdir[i, 0], rdir[i, 1], rdir[i, 2] = rx, ry, rz


@pjit
def _lens_kernel(u, v, P, out):
    for i in prange(u.size):
        a, b, c = lens_ray(u[i], v[i], P)
        out[i, 0], out[i, 1], out[i, 2] = a, b, c


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def flat_broadcast(*arrays: ArrayLike) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast arrays together; return the shape and contiguous 1-D float64 copies."""
    arrays = np.broadcast_arrays(*[np.asarray(a, dtype=np.float64) for a in arrays])
    shape = arrays[0].shape
    return shape, [np.ascontiguousarray(a).ravel() for a in arrays]


def ground_from_pixel(calib: CalibrationLike, u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot-frame ground points of (sub)pixels.

    Parameters
    ----------
    calib : Calibration or Geometry
    u, v : array_like
        Column and row (pixels, centres at whole numbers); broadcast together.

    Returns
    -------
    x_mm, y_mm : ndarray of float64, the broadcast shape
        Robot frame (x forward, y left), NaN where the status is not 0.
    status : ndarray of uint8, the broadcast shape
        0 valid, 1 misses the mirror / beyond the rim, 2 at or above the horizon.
    """
    g = geometry(calib)
    shape, (uf, vf) = flat_broadcast(u, v)
    x = np.empty(uf.size)
    y = np.empty(uf.size)
    st = np.empty(uf.size, dtype=np.uint8)
    with threads_for(uf.size):
        _ground_kernel(uf, vf, uf.size, g.P, g.kind, g.coef, x, y, st)
    return x.reshape(shape), y.reshape(shape), st.reshape(shape)


def ground_from_pixel_many(geoms: Sequence[Geometry], u: ArrayLike,
                           v: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ground_from_pixel` of the same pixels under M geometries at once.

    A fit's finite-difference Jacobian traces its pixels once per parameter;
    one call saves the per-call overhead.  Each point goes through the same
    float64 chain as in :func:`ground_from_pixel`, compiled in another loop:
    the results agree to about 1e-11 mm (where the compiler fuses
    multiply-adds differently), not always to the last bit.

    Parameters
    ----------
    geoms : sequence of M Geometry
    u, v : array_like
        Pixels, broadcast together to a shape S.

    Returns
    -------
    x_mm, y_mm : (M, S) float64 ndarrays
    status : (M, S) uint8 ndarray
    """
    shape, (uf, vf) = flat_broadcast(u, v)
    m, n = len(geoms), uf.size
    # the conic's vectorised path (with a lens polynomial) and mirrors of
    # different kinds go one geometry at a time, as ground_from_pixel does
    one_path = not any(flat_chain_serves(g.kind, g.P) for g in geoms)
    if m == 0 or not one_path or len({(g.kind, np.shape(g.coef)) for g in geoms}) != 1:
        out = [ground_from_pixel(g, uf, vf) for g in geoms]
        x, y, st = (np.stack([o[j] for o in out]) if out else np.empty((0, n)) for j in range(3))
        return x.reshape((m,) + shape), y.reshape((m,) + shape), st.astype(np.uint8).reshape((m,) + shape)
    Ps = np.ascontiguousarray(np.stack([g.P for g in geoms]))
    coefs = np.ascontiguousarray(np.stack([np.asarray(g.coef, np.float64) for g in geoms]))
    x = np.empty((m, n))
    y = np.empty((m, n))
    st = np.empty((m, n), dtype=np.uint8)
    with threads_for(m * n, SCALAR_SERIAL_BELOW):
        _ground_many_kernel(uf, vf, n, Ps, geoms[0].kind, coefs, x, y, st)
    return x.reshape((m,) + shape), y.reshape((m,) + shape), st.reshape((m,) + shape)


def mirror_rays_from_pixel(calib: CalibrationLike, u: ArrayLike,
                           v: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mirror hit points and reflected unit directions, camera frame (mm).

    Parameters
    ----------
    calib : Calibration or Geometry
    u, v : array_like
        Pixels, broadcast together to a shape S.

    Returns
    -------
    status : (S) uint8 ndarray
        0 or 1 (misses the mirror).
    hit, direction : (S, 3) float64 ndarrays
        Zero where the status is 1.
    """
    g = geometry(calib)
    shape, (uf, vf) = flat_broadcast(u, v)
    st = np.empty(uf.size, dtype=np.uint8)
    hit = np.empty((uf.size, 3))
    rd = np.empty((uf.size, 3))
    with threads_for(uf.size):
        _rays_kernel(uf, vf, g.P, g.kind, g.coef, st, hit, rd)
    return st.reshape(shape), hit.reshape(shape + (3,)), rd.reshape(shape + (3,))


def camera_rays_from_pixel(calib: CalibrationLike, u: ArrayLike, v: ArrayLike) -> np.ndarray:
    """World-side unit directions (camera frame) of the rays leaving the lens.

    ``u``, ``v`` (px) broadcast together to a shape S; ``calib`` is a
    Calibration or a Geometry.  Returns an (S, 3) float64 array: the rays
    before the mirror, for lens calibration and the reflection checks.
    """
    g = geometry(calib)
    shape, (uf, vf) = flat_broadcast(u, v)
    out = np.empty((uf.size, 3))
    with threads_for(uf.size):
        _lens_kernel(uf, vf, g.P, out)
    return out.reshape(shape + (3,))


def robot_from_camera(calib: CalibrationLike) -> tuple[np.ndarray, np.ndarray]:
    """(R, O) with p_robot = R @ (p_cam - O): R (3, 3) has the robot axes as
    rows, O (3,) is the robot origin in the camera frame (mm)."""
    g = geometry(calib)
    return g.robot_R.copy(), g.robot_O.copy()
