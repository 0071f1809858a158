"""The back-propagation trace: pixel -> sensor -> lens -> mirror -> ground.

One compiled scalar kernel (:func:`_trace_one`) does every step of MODEL.md
for one (sub)pixel; the public functions run it over arrays of any shape on
all cores.  Everything else in catamap (the distance map, the renderer, the
views, the fits) calls these functions: there is one tracer.

Public functions (u, v in pixels, pixel centres at whole numbers; lengths
in mm; robot frame of REP-103)::

    ground_from_pixel(calib, u, v)      -> x_mm, y_mm, status
    pixel_from_ground(calib, x_mm, y_mm) -> u, v, status
    mirror_rays_from_pixel(calib, u, v) -> status, hit (.., 3), direction (.., 3)
    camera_rays_from_pixel(calib, u, v) -> world-side lens ray directions (.., 3)
    pixel_from_camera_point(calib, p)   -> u, v  (bare camera, no mirror)
    robot_from_camera(calib)            -> (R, O): p_robot = R (p_cam - O)

Status codes (MODEL.md): 0 valid, 1 the ray misses the mirror or meets it
beyond the rim, 2 at or above the horizon, 3 masked, 4 beyond the maximum
range.  Projections add 5: seen by the mirror but outside the image frame.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from catamap.model import lens as lens_mod
from catamap.model import mirror as mirror_mod
from catamap.model.sensor import ccd_rotation, rot_x, rot_z
from catamap.util.jit import jit, pjit, threads_for

VALID, MISS, HORIZON, MASKED, RANGE, OUTSIDE = 0, 1, 2, 3, 4, 5
STATUS_NAMES = {VALID: "valid", MISS: "misses the mirror", HORIZON: "at or above the horizon",
                MASKED: "masked", RANGE: "beyond the maximum range", OUTSIDE: "outside the image"}

# Layout of the packed parameter vector P (float64), written once here.
(_W, _H, _SU, _SV, _HTF, _SIGN, _DX, _DZ) = range(8)
_RCCD = 8          # 9 entries, row-major R_ccd
_K = 17            # k0..k3
_MTF, _MCX, _MCZ, _RIM = 21, 22, 23, 24
_G0 = 25           # ground point on the mirror axis (3)
_GN = 28           # ground unit normal (3)
_O = 31            # robot origin (3)
_EX = 34           # robot x axis (3)
_EY = 37           # robot y axis (3)
_LP = 40           # lens polynomial: flag, w_max, n, sc[n], cs[n] (see _lens_poly)
_LP_N = 16
_NP = _LP + 3 + 2 * _LP_N


class Geometry:
    """A calibration packed for the compiled kernels (built once, cached).

    Every public function here accepts a Geometry wherever it takes a
    calibration; fitting loops build one per evaluation with
    ``exact_lens=True``, which skips the lens polynomial fit (~1 ms) and
    uses the exact trigonometric correction instead."""

    def __init__(self, calib, exact_lens: bool = False):
        self.calib = calib
        cam, mir = calib.camera, calib.mirror
        P = np.zeros(_NP)
        P[_W], P[_H] = cam.image_size_px
        P[_SU], P[_SV] = cam.pixel_pitch_mm
        P[_HTF] = cam.focal_mm
        P[_SIGN] = 1.0 if cam.flip_horizontal else -1.0
        P[_DX], P[_DZ] = cam.ccd_offset_mm
        self.R_ccd = ccd_rotation(*np.radians(cam.ccd_rotation_deg))
        P[_RCCD:_RCCD + 9] = self.R_ccd.ravel()
        P[_K:_K + 4] = calib.lens.radial_correction
        P[_MTF] = mir.apex_height_mm
        P[_MCX], P[_MCZ] = mir.axis_offset_mm
        P[_RIM] = mir.rim_radius_mm
        R, O, G0, n = _robot_frame(calib)
        P[_G0:_G0 + 3] = G0
        P[_GN:_GN + 3] = n
        P[_O:_O + 3] = O
        P[_EX:_EX + 3] = R[0]
        P[_EY:_EY + 3] = R[1]
        if not exact_lens:
            P[_LP:] = _lens_poly_cached(cam, calib.lens)
        self.P = P
        self.profile = calib.profile()
        self.kind, self.coef = self.profile.kernel()
        self.robot_R, self.robot_O = R, O
        self.image_size = tuple(int(s) for s in cam.image_size_px)


def _lens_poly(calib):
    """The lens correction as two polynomials in h = sin(theta), fitted
    once per calibration: sin(theta')/sin(theta) and cos(theta').  This
    replaces atan2, sin and cos per pixel (the trace's costliest steps) by
    two Horner evaluations; the fit is checked to 1e-10 rad and the kernel falls
    back to the exact formula outside its range or when it does not hold."""
    out = np.zeros(3 + 2 * _LP_N)
    cam = calib.camera
    k = np.array(calib.lens.radial_correction)
    if k[0] != 0.0:  # a cone at theta = 0: sin(theta')/sin(theta) is unbounded
        return out
    W, H = cam.image_size_px
    su, sv = cam.pixel_pitch_mm
    # the frame and a wide margin around it (projections search off-frame)
    us = np.array([-0.3 * W, 1.3 * W])
    vs = np.array([-0.3 * H, 1.3 * H])
    qx = np.abs(us - (W - 1) / 2).max() * su + abs(cam.ccd_offset_mm[0])
    qz = np.abs(vs - (H - 1) / 2).max() * sv + abs(cam.ccd_offset_mm[1])
    tilt = np.radians(np.abs(cam.ccd_rotation_deg[1:]).max())
    rho = math.hypot(qx, qz)
    theta_max = math.atan2(rho, cam.focal_mm) + tilt + 0.02
    if theta_max > 1.3:
        return out
    w_max = math.sin(theta_max)
    theta = np.linspace(0.0, theta_max, 400)
    w = np.sin(theta)
    t2 = theta + k[0] + theta * (k[1] + theta * (k[2] + theta * k[3]))
    sc = np.where(theta > 0, np.sin(t2) / np.where(theta > 0, np.sin(theta), 1.0), 1.0 + k[1])
    cs = np.cos(t2)
    x = w / w_max
    n = _LP_N
    csc = np.polynomial.chebyshev.Chebyshev.fit(x, sc, n - 1, domain=[0, 1]).convert(kind=np.polynomial.Polynomial).coef
    ccs = np.polynomial.chebyshev.Chebyshev.fit(x, cs, n - 1, domain=[0, 1]).convert(kind=np.polynomial.Polynomial).coef
    err = max(np.abs(np.polynomial.polynomial.polyval(x, csc) - sc).max(),
              np.abs(np.polynomial.polynomial.polyval(x, ccs) - cs).max())
    if not err < 1e-10:
        return out
    out[0], out[1], out[2] = 1.0, w_max, n
    out[3:3 + n] = csc
    out[3 + n:3 + 2 * n] = ccs
    return out


_LENS_POLY_CACHE: dict = {}


def _lens_poly_cached(camera, lens):
    """The lens polynomial depends on the camera and lens sections only: a
    slider on the mirror or the ground must not refit it (~1-10 ms)."""
    key = (camera, lens)
    out = _LENS_POLY_CACHE.get(key)
    if out is None:
        if len(_LENS_POLY_CACHE) > 256:
            _LENS_POLY_CACHE.clear()
        from types import SimpleNamespace

        out = _LENS_POLY_CACHE[key] = _lens_poly(SimpleNamespace(camera=camera, lens=lens))
    return out


def _robot_frame(calib):
    mir, gnd, rob = calib.mirror, calib.ground, calib.robot
    mcx, mcz = mir.axis_offset_mm
    G0 = np.array([mcx, mir.apex_height_mm - gnd.mirror_height_mm, mcz])
    tx, tz = np.radians(gnd.tilt_deg)
    n = rot_z(tz) @ rot_x(tx) @ np.array([0.0, 1.0, 0.0])
    Z = np.array([0.0, 0.0, 1.0])
    ex = Z - (Z @ n) * n
    ex /= np.linalg.norm(ex)
    ey = np.cross(n, ex)
    ox, oy = rob.center_offset_mm
    O = G0 + ox * ex + oy * ey
    R = np.stack([ex, ey, n])
    return R, O, G0, n


_GEOMETRY_CACHE: dict = {}


def geometry(calib) -> Geometry:
    """The packed geometry of a calibration, cached on its values."""
    if isinstance(calib, Geometry):
        return calib
    key = calib.to_yaml()
    g = _GEOMETRY_CACHE.get(key)
    if g is None:
        if len(_GEOMETRY_CACHE) > 64:
            _GEOMETRY_CACHE.clear()
        g = _GEOMETRY_CACHE[key] = Geometry(calib)
    return g


def robot_from_camera(calib):
    """(R, O) with p_robot = R @ (p_cam - O); R's rows are the robot axes."""
    g = geometry(calib)
    return g.robot_R.copy(), g.robot_O.copy()


# ---------------------------------------------------------------------------
# Scalar kernels
# ---------------------------------------------------------------------------

@jit(inline="always")
def _sensor_point(u, v, P):
    """Pp, the camera-frame point of pixel (u, v) on the misaligned CCD."""
    qx = P[_DX] + P[_SIGN] * (u - 0.5 * (P[_W] - 1.0)) * P[_SU]
    qz = P[_DZ] + (v - 0.5 * (P[_H] - 1.0)) * P[_SV]
    # R_ccd @ (qx, 0, qz) + (0, -htf, 0)
    px = P[_RCCD + 0] * qx + P[_RCCD + 2] * qz
    py = P[_RCCD + 3] * qx + P[_RCCD + 5] * qz - P[_HTF]
    pz = P[_RCCD + 6] * qx + P[_RCCD + 8] * qz
    return px, py, pz


@jit(inline="always")
def _lens_ray(u, v, P):
    """World-side unit direction of the ray leaving the pinhole for (u, v)."""
    px, py, pz = _sensor_point(u, v, P)
    r2 = px * px + py * py + pz * pz
    inv = -1.0 / math.sqrt(r2)
    if P[_LP] != 0.0:
        w = math.sqrt((px * px + pz * pz) / r2)
        if w <= P[_LP + 1]:
            x = w / P[_LP + 1]
            n = _LP_N
            sc = P[_LP + 2 + n]
            cs = P[_LP + 2 + 2 * n]
            for i in range(n - 2, -1, -1):
                sc = sc * x + P[_LP + 3 + i]
                cs = cs * x + P[_LP + 3 + n + i]
            f = sc * inv
            return px * f, cs, pz * f
    return lens_mod.bend(px * inv, py * inv, pz * inv, P[_K], P[_K + 1], P[_K + 2], P[_K + 3])


@jit(inline="always")
def _mirror_ray(u, v, P, kind, coef):
    """(status, hit point, reflected direction), camera frame."""
    dx, dy, dz = _lens_ray(u, v, P)
    mcx, mtf, mcz = P[_MCX], P[_MTF], P[_MCZ]
    t = mirror_mod.intersect_local(kind, coef, P[_RIM], -mcx, -mtf, -mcz, dx, dy, dz)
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
    nx, ny, nz = P[_GN], P[_GN + 1], P[_GN + 2]
    den = rx * nx + ry * ny + rz * nz
    if den >= 0.0:
        return HORIZON, np.nan, np.nan
    s = ((P[_G0] - hx) * nx + (P[_G0 + 1] - hy) * ny + (P[_G0 + 2] - hz) * nz) / den
    qx = hx + s * rx - P[_O]
    qy = hy + s * ry - P[_O + 1]
    qz = hz + s * rz - P[_O + 2]
    x = qx * P[_EX] + qy * P[_EX + 1] + qz * P[_EX + 2]
    y = qx * P[_EY] + qy * P[_EY + 1] + qz * P[_EY + 2]
    return VALID, x, y


@jit
def _ground_call(u, v, P, kind, coef):
    """:func:`_ground_one` as a real call: kernels that trace one point many
    times (the Newton projection, the rim steps of the map's resolution)
    call this, because inlining the whole trace at each of their call sites
    made them take minutes to compile."""
    return _ground_one(u, v, P, kind, coef)


# ---------------------------------------------------------------------------
# Array kernels (parallel over points)
# ---------------------------------------------------------------------------

@pjit
def _ground_kernel(u, v, P, kind, coef, x, y, status):
    for i in nb.prange(u.size):
        st, a, b = _ground_one(u[i], v[i], P, kind, coef)
        status[i] = st
        x[i] = a
        y[i] = b


@pjit
def _rays_kernel(u, v, P, kind, coef, status, hit, rdir):
    for i in nb.prange(u.size):
        st, hx, hy, hz, rx, ry, rz = _mirror_ray(u[i], v[i], P, kind, coef)
        status[i] = st
        hit[i, 0], hit[i, 1], hit[i, 2] = hx, hy, hz
        rdir[i, 0], rdir[i, 1], rdir[i, 2] = rx, ry, rz


@pjit
def _lens_kernel(u, v, P, out):
    for i in nb.prange(u.size):
        a, b, c = _lens_ray(u[i], v[i], P)
        out[i, 0], out[i, 1], out[i, 2] = a, b, c


@pjit
def _camera_point_kernel(p, P, u, v):
    """Bare camera projection: camera-frame points -> pixels."""
    R = P[_RCCD:_RCCD + 9]
    # sensor normal N = R_ccd (0, 1, 0), sensor centre S0 = (0, -htf, 0)
    Nx, Ny, Nz = R[1], R[4], R[7]
    htf = P[_HTF]
    for i in nb.prange(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        inv = 1.0 / math.sqrt(x * x + y * y + z * z)
        ex, ey, ez = lens_mod.unbend(x * inv, y * inv, z * inv, P[_K], P[_K + 1], P[_K + 2], P[_K + 3])
        # Pp = -s e on the plane (Pp - S0).N = 0
        den = ex * Nx + ey * Ny + ez * Nz
        s = htf * Ny / den
        qx, qy, qz = -s * ex, -s * ey + htf, -s * ez
        # q = R^T (Pp - S0)
        ax = R[0] * qx + R[3] * qy + R[6] * qz
        az = R[2] * qx + R[5] * qy + R[8] * qz
        u[i] = (ax - P[_DX]) / (P[_SIGN] * P[_SU]) + 0.5 * (P[_W] - 1.0)
        v[i] = (az - P[_DZ]) / P[_SV] + 0.5 * (P[_H] - 1.0)


@pjit
def _project_kernel(x, y, u0, v0, P, kind, coef, u, v, status):
    """Forward projection by damped Newton on ground_from_pixel(u, v) = (x, y).

    The Jacobian comes from central differences of the trace (h = 1e-4 px,
    accurate to ~1e-9 relative on this smooth map).  Starting points come
    from a coarse inverse table, so a few iterations reach 1e-9 px."""
    h = 1e-4
    for i in nb.prange(x.size):
        uu, vv = u0[i], v0[i]
        tx, ty = x[i], y[i]
        st = MISS
        if not (math.isfinite(uu) and math.isfinite(vv)):
            status[i] = MISS
            u[i] = np.nan
            v[i] = np.nan
            continue
        s0, gx, gy = _ground_call(uu, vv, P, kind, coef)
        for it in range(40):
            if s0 != VALID:
                break
            ex, ey = gx - tx, gy - ty
            s1, ax, ay = _ground_call(uu + h, vv, P, kind, coef)
            s2, bx, by = _ground_call(uu - h, vv, P, kind, coef)
            s3, cx, cy = _ground_call(uu, vv + h, P, kind, coef)
            s4, dx, dy = _ground_call(uu, vv - h, P, kind, coef)
            if s1 != VALID or s2 != VALID or s3 != VALID or s4 != VALID:
                # at the rim: one-sided differences
                if s1 != VALID:
                    ax, ay, hu1 = gx, gy, 0.0
                else:
                    hu1 = h
                if s2 != VALID:
                    bx, by, hu2 = gx, gy, 0.0
                else:
                    hu2 = h
                if s3 != VALID:
                    cx, cy, hv1 = gx, gy, 0.0
                else:
                    hv1 = h
                if s4 != VALID:
                    dx, dy, hv2 = gx, gy, 0.0
                else:
                    hv2 = h
                if hu1 + hu2 == 0.0 or hv1 + hv2 == 0.0:
                    break
                j11 = (ax - bx) / (hu1 + hu2)
                j21 = (ay - by) / (hu1 + hu2)
                j12 = (cx - dx) / (hv1 + hv2)
                j22 = (cy - dy) / (hv1 + hv2)
            else:
                j11 = (ax - bx) / (2 * h)
                j21 = (ay - by) / (2 * h)
                j12 = (cx - dx) / (2 * h)
                j22 = (cy - dy) / (2 * h)
            det = j11 * j22 - j12 * j21
            if det == 0.0:
                break
            du = -(j22 * ex - j12 * ey) / det
            dv = -(-j21 * ex + j11 * ey) / det
            # damp: never jump more than 64 px, and backtrack off the mirror
            step = math.sqrt(du * du + dv * dv)
            if step > 64.0:
                du *= 64.0 / step
                dv *= 64.0 / step
                step = 64.0
            lam = 1.0
            err0 = ex * ex + ey * ey
            ok = False
            for _ in range(30):
                sn, nx_, ny_ = _ground_call(uu + lam * du, vv + lam * dv, P, kind, coef)
                if sn == VALID:
                    en = (nx_ - tx) ** 2 + (ny_ - ty) ** 2
                    if en < err0 or lam * step < 1e-7:
                        ok = True
                        break
                lam *= 0.5
            if not ok:
                break
            uu += lam * du
            vv += lam * dv
            s0, gx, gy = sn, nx_, ny_
            if lam * step < 1e-10:
                st = VALID
                break
        if s0 == VALID and st != VALID:
            # converged to the ground point within 1e-6 of the local scale?
            if (gx - tx) ** 2 + (gy - ty) ** 2 < 1e-12 * (1.0 + tx * tx + ty * ty):
                st = VALID
        status[i] = st
        if st == VALID:
            u[i] = uu
            v[i] = vv
            if uu < -0.5 or vv < -0.5 or uu > P[_W] - 0.5 or vv > P[_H] - 0.5:
                status[i] = OUTSIDE
        else:
            u[i] = np.nan
            v[i] = np.nan


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def _flat(*arrays):
    arrays = np.broadcast_arrays(*[np.asarray(a, dtype=np.float64) for a in arrays])
    shape = arrays[0].shape
    return shape, [np.ascontiguousarray(a).ravel() for a in arrays]


def ground_from_pixel(calib, u, v):
    """Robot-frame ground points of (sub)pixels.

    Parameters
    ----------
    calib : Calibration
    u, v : array_like
        Column and row (pixels, centres at whole numbers); broadcast together.

    Returns
    -------
    x_mm, y_mm : ndarray of float64, the broadcast shape
        Robot frame (x forward, y left), NaN where the status is not 0.
    status : ndarray of uint8
        0 valid, 1 misses the mirror / beyond the rim, 2 at or above the horizon.
    """
    g = geometry(calib)
    shape, (uf, vf) = _flat(u, v)
    x = np.empty(uf.size)
    y = np.empty(uf.size)
    st = np.empty(uf.size, dtype=np.uint8)
    with threads_for(uf.size):
        _ground_kernel(uf, vf, g.P, g.kind, g.coef, x, y, st)
    return x.reshape(shape), y.reshape(shape), st.reshape(shape)


def mirror_rays_from_pixel(calib, u, v):
    """Mirror hit points and reflected unit directions, camera frame (mm).

    Returns ``status`` (uint8, 0 or 1), ``hit`` and ``direction`` of shape
    ``(..., 3)``; hit/direction are zero where status is 1.
    """
    g = geometry(calib)
    shape, (uf, vf) = _flat(u, v)
    st = np.empty(uf.size, dtype=np.uint8)
    hit = np.empty((uf.size, 3))
    rd = np.empty((uf.size, 3))
    with threads_for(uf.size):
        _rays_kernel(uf, vf, g.P, g.kind, g.coef, st, hit, rd)
    return st.reshape(shape), hit.reshape(shape + (3,)), rd.reshape(shape + (3,))


def camera_rays_from_pixel(calib, u, v):
    """World-side unit directions (camera frame) of the rays leaving the lens."""
    g = geometry(calib)
    shape, (uf, vf) = _flat(u, v)
    out = np.empty((uf.size, 3))
    with threads_for(uf.size):
        _lens_kernel(uf, vf, g.P, out)
    return out.reshape(shape + (3,))


def pixel_from_camera_point(calib, points_mm):
    """Pixels of camera-frame points seen directly through the lens (no
    mirror; used for lens calibration).  points_mm: (..., 3) -> u, v."""
    g = geometry(calib)
    p = np.asarray(points_mm, dtype=np.float64)
    shape = p.shape[:-1]
    pf = np.ascontiguousarray(p.reshape(-1, 3))
    u = np.empty(pf.shape[0])
    v = np.empty(pf.shape[0])
    with threads_for(pf.shape[0]):
        _camera_point_kernel(pf, g.P, u, v)
    return u.reshape(shape), v.reshape(shape)


class _InverseTable:
    """Coarse pixel guesses for ground points: a log-polar grid in the robot
    frame filled from a traced pixel grid (built once per calibration)."""

    N_PHI = 720
    N_R = 400
    R_MIN = 50.0
    R_MAX = 1e6

    def __init__(self, calib):
        W, H = calib.image_size
        calib = geometry(calib)
        # pad beyond the frame: the mirror may extend past the image edges
        pad = 0.35 * max(W, H)
        step = 2.0
        us = np.arange(-pad, W - 1 + pad + step, step)
        vs = np.arange(-pad, H - 1 + pad + step, step)
        U, V = np.meshgrid(us, vs)
        x, y, st = ground_from_pixel(calib, U, V)
        ok = st == VALID
        U, V, x, y = U[ok], V[ok], x[ok], y[ok]
        self.log_r0 = math.log(self.R_MIN)
        self.dlog = (math.log(self.R_MAX) - self.log_r0) / self.N_R
        iphi, ir = self._bins(x, y)
        idx = iphi * self.N_R + ir
        # keep, per bin, the sample nearest the bin's own centre is overkill:
        # the Newton step mends a guess a bin wide.
        table_u = np.full(self.N_PHI * self.N_R, np.nan)
        table_v = np.full(self.N_PHI * self.N_R, np.nan)
        table_u[idx] = U
        table_v[idx] = V
        tu = table_u.reshape(self.N_PHI, self.N_R)
        tv = table_v.reshape(self.N_PHI, self.N_R)
        # fill empty bins: along r from the nearest filled bin (outwards,
        # then inwards), then empty rows from neighbouring rows in phi
        for arr in (tu, tv):
            _fill_nearest(arr, axis=1)
            _fill_nearest(arr, axis=0, wrap=True)
        self.tu, self.tv = tu, tv
        # ground points under the mirror axis: the centre of the image
        self.r_min_seen = float(np.min(np.hypot(x, y))) if x.size else 0.0

    def _bins(self, x, y):
        phi = np.arctan2(y, x)
        iphi = np.floor((phi + np.pi) / (2 * np.pi) * self.N_PHI).astype(np.int64) % self.N_PHI
        lr = np.log(np.maximum(np.hypot(x, y), self.R_MIN))
        ir = np.clip(((lr - self.log_r0) / self.dlog).astype(np.int64), 0, self.N_R - 1)
        return iphi, ir

    def guess(self, x, y):
        iphi, ir = self._bins(x, y)
        return self.tu[iphi, ir], self.tv[iphi, ir]


def _fill_nearest(a, axis, wrap=False):
    """Fill NaNs in place from the last non-NaN value before them along
    ``axis``, then from the first after them (vectorised forward fill)."""
    if axis == 0:
        a = a.T
    n = a.shape[1]
    for rev in (False, True):
        b = a[:, ::-1] if rev else a
        if wrap:
            b2 = np.concatenate([b, b], axis=1)
        else:
            b2 = b
        idx = np.where(~np.isnan(b2), np.arange(b2.shape[1]), 0)
        np.maximum.accumulate(idx, axis=1, out=idx)
        filled = np.take_along_axis(b2, idx, axis=1)
        filled = filled[:, -n:] if wrap else filled
        miss = np.isnan(b)
        b[miss] = filled[miss]


_INVERSE_CACHE: dict = {}


def _inverse_table(calib) -> _InverseTable:
    if isinstance(calib, Geometry):
        calib = calib.calib
    key = calib.to_yaml()
    t = _INVERSE_CACHE.get(key)
    if t is None:
        if len(_INVERSE_CACHE) > 16:
            _INVERSE_CACHE.clear()
        t = _INVERSE_CACHE[key] = _InverseTable(calib)
    return t


def pixel_from_ground(calib, x_mm, y_mm, guess=None):
    """Forward projection of robot-frame ground points to sub-pixels.

    Solves the non-single-viewpoint projection by Newton's method on the
    trace itself, so it holds under every misalignment and round-trips with
    :func:`ground_from_pixel` to better than 1e-6 px.

    Parameters
    ----------
    x_mm, y_mm : array_like, robot frame, broadcast together.
    guess : (u, v) arrays of the same shape, optional
        Starting pixels (e.g. a previous calibration's solution, for tools
        that re-project the same ground points on every parameter change);
        non-finite entries fall back to the built-in inverse table.

    Returns
    -------
    u, v : ndarray of float64, NaN where no pixel sees the point
    status : ndarray of uint8
        0 seen inside the image, 1 not seen by the mirror, 5 seen by the
        mirror but outside the image frame.
    """
    g = geometry(calib)
    shape, (xf, yf) = _flat(x_mm, y_mm)
    if guess is not None:
        u0 = np.broadcast_to(np.asarray(guess[0], np.float64), shape).ravel().copy()
        v0 = np.broadcast_to(np.asarray(guess[1], np.float64), shape).ravel().copy()
        bad = ~(np.isfinite(u0) & np.isfinite(v0))
        if bad.any():
            gu, gv = _inverse_table(calib).guess(xf[bad], yf[bad])
            u0[bad], v0[bad] = gu, gv
    else:
        u0, v0 = _inverse_table(calib).guess(xf, yf)
    u = np.empty(xf.size)
    v = np.empty(xf.size)
    st = np.empty(xf.size, dtype=np.uint8)
    # each point costs ~20 traces: parallel pays from ~2000 points
    with threads_for(20 * xf.size):
        _project_kernel(xf, yf, np.ascontiguousarray(u0), np.ascontiguousarray(v0), g.P, g.kind, g.coef, u, v, st)
    return u.reshape(shape), v.reshape(shape), st.reshape(shape)
