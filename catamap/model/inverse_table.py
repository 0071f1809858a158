"""The projection's starting points: a coarse inverse of the trace, a
log-polar table of robot-frame ground points filled from a pixel grid
traced every few pixels, one per calibration and step (cached).

    inverse_table(calib, step_px) -> table;  table.guess(x_mm, y_mm) -> u, v
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model.geometry import CalibrationLike, Geometry, geometry
from catamap.model.trace import VALID, ground_from_pixel
from catamap.util.cache import LRUCache
from catamap.util.jit import jit, pjit, prange, threads_for


class _InverseTable:
    """Coarse pixel guesses for ground points: a log-polar grid in the robot
    frame filled from a pixel grid traced every ``step_px`` (built once per
    calibration and step)."""

    N_PHI = 720
    N_R = 400
    R_MIN = 50.0
    R_MAX = 1e6

    def __init__(self, calib: CalibrationLike, step_px: float = 2.0):
        W, H = calib.image_size
        calib = geometry(calib)
        # pad beyond the frame: the mirror may extend past the image edges
        pad = 0.35 * max(W, H)
        step = step_px
        # bins about as fine as the samples: a coarser grid fills half the bins per axis
        scale = 1 if step_px <= 2.0 else 2
        self.n_phi, self.n_r = self.N_PHI // scale, self.N_R // scale
        us = np.arange(-pad, W - 1 + pad + step, step)
        vs = np.arange(-pad, H - 1 + pad + step, step)
        U, V = np.meshgrid(us, vs)
        x, y, st = ground_from_pixel(calib, U, V)
        ok = st == VALID
        U, V, x, y = U[ok], V[ok], x[ok], y[ok]
        self.log_r0 = math.log(self.R_MIN)
        self.dlog = (math.log(self.R_MAX) - self.log_r0) / self.n_r
        idx = self._bins(x, y)
        # one traced sample per bin is enough: the Newton step mends a guess a bin wide
        table_u = np.full(self.n_phi * self.n_r, np.nan)
        table_v = np.full(self.n_phi * self.n_r, np.nan)
        table_u[idx] = U
        table_v[idx] = V
        tu = table_u.reshape(self.n_phi, self.n_r)
        tv = table_v.reshape(self.n_phi, self.n_r)
        # fill empty bins: along r from the nearest filled bin (outwards,
        # then inwards), then empty rows from neighbouring rows in phi
        _fill_nearest(tu)
        _fill_nearest(tv)
        self.tu, self.tv = tu, tv
        # ground points under the mirror axis: the centre of the image
        self.r_min_seen = float(np.min(np.hypot(x, y))) if x.size else 0.0

    def _bins(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The flat (phi, r) bin of each ground point (x, y), mm."""
        idx = np.empty(x.size, dtype=np.int64)
        with threads_for(x.size):
            _bins_kernel(np.ascontiguousarray(x, np.float64).ravel(), np.ascontiguousarray(y, np.float64).ravel(),
                         self.n_phi, self.n_r, self.log_r0, self.dlog, self.R_MIN, idx)
        return idx.reshape(np.shape(x))

    def guess(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Starting pixels (u, v) for robot-frame ground points (x, y), mm."""
        idx = self._bins(x, y)
        return self.tu.ravel()[idx], self.tv.ravel()[idx]


@pjit
def _bins_kernel(x, y, n_phi, n_r, log_r0, dlog, r_min, idx):
    """idx[i]: the log-polar bin of (x[i], y[i]), phi-major; bin 0 for a
    point that is not finite (its Newton then fails, as it must)."""
    for i in prange(x.size):
        if not (math.isfinite(x[i]) and math.isfinite(y[i])):
            idx[i] = 0
            continue
        phi = math.atan2(y[i], x[i])
        iphi = int(math.floor((phi + math.pi) / (2.0 * math.pi) * n_phi)) % n_phi
        lr = math.log(max(math.hypot(x[i], y[i]), r_min))
        ir = min(max(int((lr - log_r0) / dlog), 0), n_r - 1)
        idx[i] = iphi * n_r + ir


@jit
def _fill_nearest(a):
    """Fill NaNs of a (n_phi, n_r) table in place: along r from the nearest
    filled bin before, then after; then rows left empty, around phi (wrapping)
    from the nearest filled row before.  One pass per direction, O(bins)."""
    n_phi, n_r = a.shape
    for i in range(n_phi):
        last = np.nan
        for j in range(n_r):
            if np.isnan(a[i, j]):
                a[i, j] = last
            else:
                last = a[i, j]
        nxt = np.nan
        for j in range(n_r - 1, -1, -1):
            if np.isnan(a[i, j]):
                a[i, j] = nxt
            else:
                nxt = a[i, j]
    for j in range(n_r):
        last = np.nan
        for i in range(n_phi - 1, -1, -1):
            if not np.isnan(a[i, j]):
                last = a[i, j]
                break
        for i in range(n_phi):
            if np.isnan(a[i, j]):
                a[i, j] = last
            else:
                last = a[i, j]


_INVERSE_TABLES = LRUCache(16)


def inverse_table(calib: CalibrationLike, step_px: float = 2.0) -> _InverseTable:
    """The inverse table of a calibration, traced every ``step_px`` pixels
    (cached on its YAML text and the step).  The default's starts suit
    projections of many points; a coarser table (8 px) is 16 times cheaper to
    build, for callers that build one per calibration, such as the views."""
    if isinstance(calib, Geometry):
        calib = calib.calib
    return _INVERSE_TABLES.get_or((calib.to_yaml(), step_px), lambda: _InverseTable(calib, step_px))
