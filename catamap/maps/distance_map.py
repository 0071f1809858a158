"""The per-pixel distance map (MODEL.md, "What a distance map holds").

For a W x H image: float32 ``x_mm``, ``y_mm``, ``r_mm``, ``phi_rad`` (robot
frame), uint8 ``status`` (0 valid, 1 misses the mirror, 2 horizon, 3 masked,
4 beyond the maximum range) and float32 ``resolution_mm_per_px``, the larger
singular value of d(x, y)/d(u, v): how far the ground point moves for one
pixel step.  The calibration text travels with it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model.geometry import geometry
from catamap.model.mirror import conic
from catamap.model.trace import (
    MASKED,
    MISS,
    RANGE,
    VALID,
    _ground_call,
    _ground_one,
    flat_chain_serves,
    ground_flat,
)
from catamap.util.fileio import InputError, read_image, write_with
from catamap.util.jit import jit, pjit, prange
from catamap.util.limits import MAX_IMAGE_PIXELS
from catamap.util.npzfile import read_npz

MAP_KEYS = ("x_mm", "y_mm", "r_mm", "phi_rad", "status", "resolution_mm_per_px")


@dataclass
class DistanceMap:
    """A distance map: (H, W) arrays (see the module docstring) and the calibration text it came from."""

    x_mm: np.ndarray
    y_mm: np.ndarray
    r_mm: np.ndarray
    phi_rad: np.ndarray
    status: np.ndarray
    resolution_mm_per_px: np.ndarray
    calibration_yaml: str

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) px."""
        return self.status.shape

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, True where the status is 0."""
        return self.status == VALID

    def calibration(self) -> calib_mod.Calibration:
        """The calibration the map was computed from."""
        return calib_mod.loads(self.calibration_yaml, "<map calibration>")

    def save(self, path: str | Path) -> None:
        """Write the map as ``.npz`` (atomically)."""
        arrays = {k: getattr(self, k) for k in MAP_KEYS}
        arrays["calibration_yaml"] = np.array(self.calibration_yaml)

        def write(tmp):
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)

        write_with(path, write)

    def resolution_at(self, r_mm: float, band: float = 0.05) -> dict:
        """Radial resolution statistics of the valid pixels within
        ``r_mm * (1 +- band)``: median, min, max (mm/px) and the pixel count."""
        sel = self.valid & (np.abs(self.r_mm - r_mm) <= band * r_mm)
        vals = self.resolution_mm_per_px[sel]
        if vals.size == 0:
            return {"r_mm": r_mm, "count": 0, "median": math.nan, "min": math.nan, "max": math.nan}
        return {"r_mm": r_mm, "count": int(vals.size), "median": float(np.median(vals)),
                "min": float(vals.min()), "max": float(vals.max())}


def load_map(path: str | Path) -> DistanceMap:
    """Read a map written by :meth:`DistanceMap.save`, checking every key.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file.

    Returns
    -------
    DistanceMap, float32 arrays and a uint8 status (H, W)

    Raises
    ------
    InputError
        One line naming the file: corrupt, a key missing or of another
        kind or shape, an empty map, a status outside MODEL.md's codes.
    """
    path = Path(path)
    kinds = {k: ("iu" if k == "status" else "f") for k in MAP_KEYS}
    arrays = read_npz(path, dict(kinds, calibration_yaml="U"), "a catamap distance map")
    text = arrays.pop("calibration_yaml")
    if text.ndim != 0:
        raise InputError(f"{path}: key 'calibration_yaml': expected one text, got an array of shape {text.shape}")
    shape = arrays["status"].shape
    for k, a in arrays.items():
        if a.shape != shape or a.ndim != 2:
            raise InputError(f"{path}: key {k!r} has shape {a.shape}, expected {shape} (two dimensions)")
    if 0 in shape:
        raise InputError(f"{path}: an empty map ({shape[1]} x {shape[0]} px)")
    if shape[0] * shape[1] > MAX_IMAGE_PIXELS:
        raise InputError(f"{path}: {shape[1]} x {shape[0]} px is over the limit of {MAX_IMAGE_PIXELS} pixels")
    st = arrays["status"]
    if st.min() < 0 or st.max() > RANGE:
        raise InputError(f"{path}: key 'status': expected codes 0 to {RANGE}, got {st.min()} to {st.max()}")
    out = {k: (a.astype(np.uint8) if k == "status" else a.astype(np.float32, copy=False))
           for k, a in arrays.items()}
    return DistanceMap(**out, calibration_yaml=str(text))


@jit(inline="always")
def _sv_max(j11, j12, j21, j22):
    e = 0.5 * (j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22)
    det = j11 * j22 - j12 * j21
    return math.sqrt(e + math.sqrt(max(e * e - det * det, 0.0)))


@pjit
def _map_kernel(W, H, P, kind, coef, xs, ys, st):
    if not flat_chain_serves(kind, P):     # every pixel by the scalar chain
        for j in prange(H):
            for i in range(W):
                st[j, i], xs[j, i], ys[j, i] = _ground_one(float(i), float(j), P, kind, coef)
        return
    # conic mirrors: each row's span on the mirror branch-free (vectorised), then the few
    # pixels it could not do
    nc = (W + SPAN_STRIDE_PX - 1) // SPAN_STRIDE_PX
    for j in prange(H):
        exact = np.empty(W, dtype=np.bool_)
        sj, xj, yj = st[j], xs[j], ys[j]
        a, b = _row_span(j, W, P, coef, np.empty(nc, dtype=np.uint8), np.empty(nc, dtype=np.bool_))
        for i in range(a, b):
            sj[i], xj[i], yj[i], exact[i] = ground_flat(float(i), float(j), P, coef)
        for i in range(0, a):
            sj[i], xj[i], yj[i], exact[i] = MISS, np.nan, np.nan, True
        for i in range(b, W):
            sj[i], xj[i], yj[i], exact[i] = MISS, np.nan, np.nan, True
        for i in range(W):
            if not exact[i]:
                sj[i], xj[i], yj[i] = _ground_one(float(i), float(j), P, kind, coef)


SPAN_STRIDE_PX = 16


@jit(inline="always")
def _row_span(j, W, P, coef, cs, ce):
    """The columns [a, b) of row j that may see the mirror: every
    SPAN_STRIDE_PX-th pixel traced (branch-free), then the run from the
    stride before the first that is not a plain miss to the stride after
    the last.  The pixels that see the mirror make one run per row (the
    rim's image is a closed convex curve), so every pixel outside misses.
    A row where no sample sees it (a cap narrower than the stride) is traced
    whole."""
    for k in range(cs.size):
        cs[k], _, _, ce[k] = ground_flat(float(k * SPAN_STRIDE_PX), float(j), P, coef)
    first, last = -1, -1
    for k in range(cs.size):
        if cs[k] != MISS or not ce[k]:
            first = k if first < 0 else first
            last = k
    if first < 0:
        return 0, W
    return max(0, (first - 1) * SPAN_STRIDE_PX + 1), min(W, (last + 1) * SPAN_STRIDE_PX)


@jit(inline="always")
def _stencil_ok(st, j, i, du, dv, W, H):
    """The five-point stencil along one pixel axis lies on valid pixels."""
    i1, j1, i0, j0 = i + du, j + dv, i - du, j - dv
    i2, j2, im, jm = i + 2 * du, j + 2 * dv, i - 2 * du, j - 2 * dv
    return (0 <= im and 0 <= jm and i2 < W and j2 < H and st[j1, i1] == 0 and st[j0, i0] == 0
            and st[j2, i2] == 0 and st[jm, im] == 0)


@jit(inline="always")
def _stencil(xs, ys, j, i, du, dv):
    """d(x, y) along one pixel axis by the five-point stencil (fourth order)."""
    i1, j1, i0, j0 = i + du, j + dv, i - du, j - dv
    i2, j2, im, jm = i + 2 * du, j + 2 * dv, i - 2 * du, j - 2 * dv
    return ((8.0 * (xs[j1, i1] - xs[j0, i0]) - (xs[j2, i2] - xs[jm, im])) / 12.0,
            (8.0 * (ys[j1, i1] - ys[j0, i0]) - (ys[j2, i2] - ys[jm, im])) / 12.0)


_QUARTER = 0.25


@jit(inline="always")
def _quarter_steps(sa, xa, ya, sb, xb, yb, x0, y0):
    """d(x, y) from the traced points a quarter pixel ahead (a) and behind
    (b): central where both are valid, else one-sided, else NaN."""
    h = _QUARTER
    if sa == 0 and sb == 0:
        return (xa - xb) / (2 * h), (ya - yb) / (2 * h)
    if sa == 0:
        return (xa - x0) / h, (ya - y0) / h
    if sb == 0:
        return (x0 - xb) / h, (y0 - yb) / h
    return np.nan, np.nan


@jit(inline="always")
def _diff(P, kind, coef, xs, ys, st, j, i, du, dv, W, H):
    """Derivative of (x, y) along one pixel axis at (i, j): the five-point
    stencil of the traced grid where the two neighbours on each side are
    valid, else (a band two pixels wide along the rim and the frame) traced
    quarter-pixel steps."""
    if _stencil_ok(st, j, i, du, dv, W, H):
        return _stencil(xs, ys, j, i, du, dv)
    h = _QUARTER
    sa, xa, ya = _ground_call(i + h * du, j + h * dv, P, kind, coef)
    sb, xb, yb = _ground_call(i - h * du, j - h * dv, P, kind, coef)
    return _quarter_steps(sa, xa, ya, sb, xb, yb, xs[j, i], ys[j, i])


# atan(t) = t + t z Q(z), z = t^2, for |t| <= tan(pi/8): Q's coefficients
# from a least-squares fit (relative error, 400 Chebyshev nodes, 50 digits;
# scripts/atan_coefficients.py), within 1 ulp of atan there in float64
_ATAN_Q = (-0.33333333333333187, 0.19999999999951815, -0.14285714280044026, 0.11111110776759447,
           -0.09090897585414695, 0.07692057439988456, -0.06663075229586649, 0.05847696323165607,
           -0.05038499894536994, 0.03804554892856584, -0.017887779925664465)
_TAN_PI_8 = 0.41421356237309503


@jit(inline="always")
def atan2_flat(y, x):
    """atan2(y, x) (rad) without branches or calls, so that loops vectorise
    (libm's atan2 does not): within 3 ulp of it, the same float32."""
    ax, ay = abs(x), abs(y)
    mx, mn = max(ax, ay), min(ax, ay)
    t = mn / mx if mx > 0.0 else 0.0
    big = t > _TAN_PI_8
    t = (t - 1.0) / (t + 1.0) if big else t
    z = t * t
    q = _ATAN_Q[10]
    for k in range(9, -1, -1):
        q = q * z + _ATAN_Q[k]
    a = t + t * z * q
    a = a + 0.7853981633974483 if big else a
    a = 1.5707963267948966 - a if ay > ax else a
    a = 3.141592653589793 - a if x < 0.0 else a
    return math.copysign(a, y)


@jit(inline="always")
def _finish_row(j, W, H, P, kind, coef, xs, ys, st, x32, y32, r32, phi32, res32, need):
    """One row of the map's float32 arrays: values and the interior
    five-point stencil branch-free (vectorised), then the pixels whose
    stencil leaves the mirror or the frame by :func:`_diff`.

    The trace leaves NaN exactly where the status is not 0, so a stencil
    over a pixel that is not valid comes out NaN by itself; each value is
    computed whatever the status and selected after (a select around a
    call the compiler keeps as a branch, and the loop no longer vectorises)."""
    s0, x0, y0 = st[j], xs[j], ys[j]
    xr, yr, rr, pr, sr = x32[j], y32[j], r32[j], phi32[j], res32[j]
    for i in range(W):
        ok = s0[i] == 0
        x, y = x0[i], y0[i]
        r = math.sqrt(x * x + y * y)
        a = atan2_flat(y, x)
        xr[i] = x if ok else np.nan
        yr[i] = y if ok else np.nan
        rr[i] = r if ok else np.nan
        pr[i] = a if ok else np.nan
        sr[i] = np.nan
        need[i] = ok
    if 2 <= j < H - 2:
        xm2, xm1, xp1, xp2 = xs[j - 2], xs[j - 1], xs[j + 1], xs[j + 2]
        ym2, ym1, yp1, yp2 = ys[j - 2], ys[j - 1], ys[j + 1], ys[j + 2]
        for i in range(2, W - 2):
            a = (8.0 * (x0[i + 1] - x0[i - 1]) - (x0[i + 2] - x0[i - 2])) / 12.0
            c = (8.0 * (y0[i + 1] - y0[i - 1]) - (y0[i + 2] - y0[i - 2])) / 12.0
            b = (8.0 * (xp1[i] - xm1[i]) - (xp2[i] - xm2[i])) / 12.0
            d = (8.0 * (yp1[i] - ym1[i]) - (yp2[i] - ym2[i])) / 12.0
            res = _sv_max(a, b, c, d)
            inner = need[i] & (res == res)   # valid, and its eight neighbours too (no NaN)
            sr[i] = res if inner else np.nan
            need[i] = need[i] & ~inner
    if flat_chain_serves(kind, P):
        _rim_row(j, W, H, P, coef, xs, ys, st, sr, need)
        return
    for i in range(W):
        if need[i]:
            a, c = _diff(P, kind, coef, xs, ys, st, j, i, 1, 0, W, H)
            b, d = _diff(P, kind, coef, xs, ys, st, j, i, 0, 1, W, H)
            sr[i] = _sv_max(a, b, c, d)


@jit(inline="always")
def _rim_row(j, W, H, P, coef, xs, ys, st, sr, need):
    """:func:`_diff` for one row's band pixels (``need``) of a conic mirror,
    the same numbers: the quarter-pixel steps of all of them traced first in
    one branch-free loop (which vectorises; one :func:`_ground_call` after
    another does not), then each derivative from them or from the stencil.
    The loops are trace._ground_kernel's, written here: it calls parallel
    kernels, which cannot run inside this pass's own parallel rows."""
    idx = np.flatnonzero(need)
    n = idx.size
    if n == 0:
        return
    h = _QUARTER
    m = 4 * n   # per pixel: +u, -u, +v, -v
    qu, qv = np.empty(m), np.empty(m)
    for k in range(n):
        i = float(idx[k])
        qu[4 * k], qu[4 * k + 1], qu[4 * k + 2], qu[4 * k + 3] = i + h, i - h, i, i
        qv[4 * k], qv[4 * k + 1], qv[4 * k + 2], qv[4 * k + 3] = j, j, j + h, j - h
    qs, qx, qy = np.empty(m, dtype=np.uint8), np.empty(m), np.empty(m)
    exact = np.empty(m, dtype=np.bool_)
    for q in range(m):
        qs[q], qx[q], qy[q], exact[q] = ground_flat(qu[q], qv[q], P, coef)
    for q in range(m):
        if not exact[q]:
            qs[q], qx[q], qy[q] = _ground_one(qu[q], qv[q], P, conic.KIND, coef)
    for k in range(n):
        i = idx[k]
        a, c = _diff_from(xs, ys, st, j, i, 1, 0, W, H, qs, qx, qy, 4 * k)
        b, d = _diff_from(xs, ys, st, j, i, 0, 1, W, H, qs, qx, qy, 4 * k + 2)
        sr[i] = _sv_max(a, b, c, d)


@jit(inline="always")
def _diff_from(xs, ys, st, j, i, du, dv, W, H, qs, qx, qy, q):
    """:func:`_diff` with the quarter steps already traced (ahead at q, behind at q + 1)."""
    if _stencil_ok(st, j, i, du, dv, W, H):
        return _stencil(xs, ys, j, i, du, dv)
    return _quarter_steps(qs[q], qx[q], qy[q], qs[q + 1], qx[q + 1], qy[q + 1], xs[j, i], ys[j, i])


@pjit
def _finish_kernel(W, H, P, kind, coef, xs, ys, st, x32, y32, r32, phi32, res32):
    for j in prange(H):
        need = np.empty(W, dtype=np.bool_)
        _finish_row(j, W, H, P, kind, coef, xs, ys, st, x32, y32, r32, phi32, res32, need)


_WORK = threading.local()


def _work_buffers(H: int, W: int):
    """The float64 x, y grids of the trace, reused between calls of the same
    size in the same thread: fresh ones cost their page faults on every map."""
    bufs = getattr(_WORK, "bufs", None)
    if bufs is None or bufs[0].shape != (H, W):
        bufs = _WORK.bufs = (np.empty((H, W)), np.empty((H, W)))
    return bufs


def compute_map(calib: calib_mod.Calibration, mask: np.ndarray | None = None,
                max_range_mm: float | None = None) -> DistanceMap:
    """The distance map of a calibration.

    Parameters
    ----------
    calib : Calibration
    mask : (H, W) array, optional
        0 where pixels are to be ignored (status 3: body, lens, posts, ...).
    max_range_mm : float, optional
        Valid pixels whose ground point is farther get status 4.

    Returns
    -------
    DistanceMap
        (H, W) arrays for the calibration's image size.
    """
    g = geometry(calib)
    W, H = g.image_size
    xs, ys = _work_buffers(H, W)
    st = np.empty((H, W), dtype=np.uint8)
    _map_kernel(W, H, g.P, g.kind, g.coef, xs, ys, st)
    # one block, not five arrays: freed, a block this size stays on the heap for the next
    # map, where five arrays' worth is trimmed and its pages faulted in again every call
    out = np.empty((5, H, W), dtype=np.float32)
    _finish_kernel(W, H, g.P, g.kind, g.coef, xs, ys, st, *out)
    x32, y32, r32, phi32, res32 = out
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != (H, W):
            raise InputError(f"mask is {mask.shape[1]} x {mask.shape[0]} px, expected {W} x {H}")
        st[(mask == 0) & (st == VALID)] = MASKED
    if max_range_mm is not None:
        st[(st == VALID) & (r32 > max_range_mm)] = RANGE
    return DistanceMap(x32, y32, r32, phi32, st, res32, calib.to_yaml())


def read_mask(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """A mask image (0 = ignore) as a boolean-ish uint8 array of (H, W)."""
    img = read_image(path, expected_size=size, grey=True)
    return (img > 0).astype(np.uint8)


STATUS_RGB = {1: (0, 0, 0), 2: (90, 90, 140), 3: (70, 40, 40), 4: (40, 40, 40)}


def preview_rgb(dmap: DistanceMap, ring_mm: float = 500.0) -> np.ndarray:
    """A picture of the map: hue by ground azimuth, brightness falling with
    distance, white rings every ``ring_mm`` to 3 m, then every metre to 8 m;
    statuses 1-4 in flat colours.
    Returns (H, W, 3) uint8."""
    import cv2  # deferred: OpenCV's start-up time, paid only for a preview

    H, W = dmap.shape
    ok = dmap.valid
    r = np.where(ok, dmap.r_mm, 0.0)
    phi = np.where(ok, dmap.phi_rad, 0.0)
    hue = ((phi + np.pi) / (2 * np.pi) * 180).astype(np.uint8)
    val = (255 * np.clip(1.0 - np.log1p(r / 1000.0) / np.log1p(8.0), 0.15, 1.0)).astype(np.uint8)
    hsv = np.dstack([hue, np.full_like(hue, 170), val])
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    # rings where a pixel straddles a multiple of ring_mm (a ring is one
    # resolution wide, so it stays visible far out)
    res = np.where(ok, dmap.resolution_mm_per_px, 1.0)
    step = np.where(r < 3000.0 + 0.5 * ring_mm, ring_mm, 1000.0)
    k = np.round(r / step)
    ring = ok & (np.abs(r - k * step) < 0.5 * res) & (k > 0) & (r < 8500.0)
    rgb[ring] = 255
    for code, col in STATUS_RGB.items():
        rgb[dmap.status == code] = col
    return rgb
