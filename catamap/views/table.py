"""The bird's-eye remap table: for every output pixel of the view from
above, the camera pixel that sees its ground point.

Bird's-eye geometry (robot frame of REP-103, lengths in mm)
------------------------------------------------------------
The output is a square of ``N = round(extent_mm / mm_per_px)`` pixels a
side, covering ``extent_mm`` (the full side, i.e. +-extent/2 around the
robot).  The robot's front is at the top, its left on the left, its centre
at the middle of the picture.  Output pixel (col, row), centres at whole
numbers, shows the ground point::

    x_mm = (N/2 - 0.5 - row) * mm_per_px
    y_mm = (N/2 - 0.5 - col) * mm_per_px

and conversely ``row = N/2 - 0.5 - x_mm / mm_per_px``,
``col = N/2 - 0.5 - y_mm / mm_per_px``.

The table is the forward projection (:func:`catamap.model.project.pixel_from_ground`)
of traced nodes, interpolated by a local cubic; tables are cached per
calibration (keyed on ``calib.to_yaml()``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import calibration as calib_mod
from catamap.util.cache import LRUCache
from catamap.util.jit import jit
from catamap.views.project import OUTSIDE, VALID, project_ground

# map entries of output pixels without a source: far outside the frame, so
# cv2.remap with BORDER_CONSTANT returns transparent black there
NO_SOURCE = -64.0
NODE_MM = 80.0  # default ground spacing of the traced nodes of a table
_CACHE_SIZE = 8


def output_size(mm_per_px: float, extent_mm: float) -> int:
    """Side N of the square bird's-eye output, in pixels.

    Parameters
    ----------
    mm_per_px : float
        Ground size of one output pixel (mm).
    extent_mm : float
        Side of the square ground area shown (mm).

    Returns
    -------
    int, 2 to 8192

    Raises
    ------
    ValueError
        A size that is not positive and finite, or N out of range.
    """
    if not (mm_per_px > 0 and math.isfinite(mm_per_px)):
        raise ValueError(f"mm_per_px must be a positive number, got {mm_per_px}")
    if not (extent_mm > 0 and math.isfinite(extent_mm)):
        raise ValueError(f"extent_mm must be a positive number, got {extent_mm}")
    n = int(round(extent_mm / mm_per_px))
    if n < 2 or n > 8192:
        raise ValueError(f"extent_mm / mm_per_px = {extent_mm / mm_per_px:.0f} px: "
                         "expected 2 to 8192 output pixels a side")
    return n


def ground_from_output_pixel(col: ArrayLike, row: ArrayLike, n: int, mm_per_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame ground point of bird's-eye output pixels.

    Parameters
    ----------
    col, row : array_like
        Output pixels (fractional allowed), broadcast together.
    n : int
        Side of the output (px).
    mm_per_px : float

    Returns
    -------
    x_mm, y_mm : ndarray, float64, the broadcast shape
    """
    c = n / 2.0 - 0.5
    return (c - np.asarray(row, float)) * mm_per_px, (c - np.asarray(col, float)) * mm_per_px


def output_pixel_from_ground(x_mm: ArrayLike, y_mm: ArrayLike, n: int,
                             mm_per_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Bird's-eye output pixel of robot-frame ground points.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Ground points (mm), broadcast together.
    n : int
        Side of the output (px).
    mm_per_px : float

    Returns
    -------
    col, row : ndarray, float64 (fractional), the broadcast shape
    """
    c = n / 2.0 - 0.5
    return c - np.asarray(y_mm, float) / mm_per_px, c - np.asarray(x_mm, float) / mm_per_px


@dataclass(frozen=True)
class BirdseyeTable:
    """A bird's-eye remap table for one calibration, resolution and extent.

    Attributes
    ----------
    map_u, map_v : (N, N) float32
        Source column and row in the camera image of every output pixel
        (pass to ``cv2.remap``).  Where there is no source they hold
        ``NO_SOURCE`` (-64), far outside the frame.
    valid : (N, N) bool
        The output pixel's ground point is seen by the mirror inside the
        image frame (pixel_from_ground status 0).
    mm_per_px, extent_mm : float
    image_size : (W, H) of the camera image it samples.
    coarse : int
        Output pixels per traced node (1: every pixel traced exactly).
    """

    map_u: np.ndarray
    map_v: np.ndarray
    valid: np.ndarray
    mm_per_px: float
    extent_mm: float
    image_size: tuple
    coarse: int
    calibration_yaml: str = field(repr=False)

    @property
    def size(self) -> int:
        """Side N of the output (px)."""
        return self.map_u.shape[0]

    def ground_from_output_pixel(self, col: ArrayLike, row: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:func:`ground_from_output_pixel` for this table's size and resolution."""
        return ground_from_output_pixel(col, row, self.size, self.mm_per_px)

    def output_pixel_from_ground(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:func:`output_pixel_from_ground` for this table's size and resolution."""
        return output_pixel_from_ground(x_mm, y_mm, self.size, self.mm_per_px)


@jit(inline="always")
def _cr_weights(q, c, k):
    """Catmull-Rom (a = -0.5) cell index i0 and weights of nodes i0-1..i0+2
    for pixel q, nodes every c pixels, k nodes."""
    i0 = min(q // c, k - 2)
    t = (q - i0 * c) / c
    t2 = t * t
    t3 = t2 * t
    return i0, 0.5 * (-t + 2 * t2 - t3), 0.5 * (2 - 5 * t2 + 3 * t3), 0.5 * (t + 4 * t2 - 3 * t3), 0.5 * (t3 - t2)


@jit(inline="always")
def _cr_row(a, j, i0, w0, w1, w2, w3, k):
    """Interpolate column j of a along axis 0 (linear ghost nodes past the ends)."""
    g1, g2 = a[i0, j], a[i0 + 1, j]
    g0 = a[i0 - 1, j] if i0 >= 1 else 2 * g1 - g2
    g3 = a[i0 + 2, j] if i0 + 2 <= k - 1 else 2 * g2 - g1
    return w0 * g0 + w1 * g1 + w2 * g2 + w3 * g3


@jit(inline="always")
def _cr_col(a, p, i0, w0, w1, w2, w3, k):
    """Interpolate row p of a along axis 1 (linear ghost nodes past the ends)."""
    g1, g2 = a[p, i0], a[p, i0 + 1]
    g0 = a[p, i0 - 1] if i0 >= 1 else 2 * g1 - g2
    g3 = a[p, i0 + 2] if i0 + 2 <= k - 1 else 2 * g2 - g1
    return w0 * g0 + w1 * g1 + w2 * g2 + w3 * g3


@jit
def _table_kernel(au, av, c, n, W, H, map_u, map_v, valid, redo):
    """The whole table from the nodes in one pass: separable Catmull-Rom
    interpolation of the node pixels (au, av: (k, k), node i at output pixel
    i*c, NaN where unseen) to every output pixel, the in-frame test, the
    clamp of the half-pixel margin and float32 storage.  A pixel whose 4 x 4
    support holds an unseen node gets ``redo`` (traced exactly afterwards).
    One thread: a parallel loop did not pay (docs/decisions.md)."""
    k = au.shape[0]
    # the weights depend on the position only: once per output column
    I0 = np.empty(n, np.int64)
    Wt = np.empty((n, 4))
    for q in range(n):
        I0[q], Wt[q, 0], Wt[q, 1], Wt[q, 2], Wt[q, 3] = _cr_weights(q, c, k)
    tu = np.empty((n, k))
    tv = np.empty((n, k))
    for p in range(n):  # along axis 0
        i0, w0, w1, w2, w3 = I0[p], Wt[p, 0], Wt[p, 1], Wt[p, 2], Wt[p, 3]
        for j in range(k):
            tu[p, j] = _cr_row(au, j, i0, w0, w1, w2, w3, k)
            tv[p, j] = _cr_row(av, j, i0, w0, w1, w2, w3, k)
    for p in range(n):  # along axis 1
        for q in range(n):
            i0, w0, w1, w2, w3 = I0[q], Wt[q, 0], Wt[q, 1], Wt[q, 2], Wt[q, 3]
            u = _cr_col(tu, p, i0, w0, w1, w2, w3, k)
            v = _cr_col(tv, p, i0, w0, w1, w2, w3, k)
            if not (math.isfinite(u) and math.isfinite(v)):
                redo[p, q] = True
                valid[p, q] = False
                map_u[p, q] = NO_SOURCE
                map_v[p, q] = NO_SOURCE
                continue
            redo[p, q] = False
            ok = u >= -0.5 and u <= W - 0.5 and v >= -0.5 and v <= H - 0.5
            valid[p, q] = ok
            map_u[p, q] = min(max(u, 0.0), W - 1.0) if ok else NO_SOURCE
            map_v[p, q] = min(max(v, 0.0), H - 1.0) if ok else NO_SOURCE



# warm start: the nodes' pixels under the last calibration of each table
# geometry (the interactive tool nudges one parameter at a time)
_LAST_NODES = LRUCache(_CACHE_SIZE)
_TABLE_CACHE = LRUCache(_CACHE_SIZE)


def _build_table(calib, mm_per_px, extent_mm, coarse):
    n = output_size(mm_per_px, extent_mm)
    W, H = calib.image_size
    c = max(1, int(coarse))
    if c > 1:
        map_u, map_v, valid = _coarse_maps(calib, n, mm_per_px, extent_mm, c)
    else:
        map_u, map_v, valid = _exact_maps(calib, n, mm_per_px)
    return BirdseyeTable(map_u, map_v, valid, float(mm_per_px), float(extent_mm), (int(W), int(H)), c,
                         calib.to_yaml())


def _coarse_maps(calib, n, mm_per_px, extent_mm, c):
    """Maps from nodes every c output pixels, interpolated (Catmull-Rom)."""
    W, H = calib.image_size
    k = (n - 1 + c - 1) // c + 1  # nodes 0, c, .., >= n-1
    nodes = np.arange(k) * c
    cols, rows = np.meshgrid(nodes, nodes)
    x, y = ground_from_output_pixel(cols, rows, n, mm_per_px)
    wkey = (tuple(calib.image_size), float(mm_per_px), float(extent_mm), c)
    u, v, st = project_ground(calib, x, y, guess=_LAST_NODES.get(wkey))
    _LAST_NODES.put(wkey, (np.where(st == VALID, u, np.where(st == OUTSIDE, u, np.nan)),
                           np.where((st == VALID) | (st == OUTSIDE), v, np.nan)))
    # off-frame nodes (status 5) keep their pixel: they interpolate
    # cells that straddle the frame edge; unseen nodes are NaN
    seen = (st == VALID) | (st == OUTSIDE)
    map_u = np.empty((n, n), np.float32)
    map_v = np.empty((n, n), np.float32)
    valid = np.empty((n, n), np.bool_)
    redo = np.empty((n, n), np.bool_)
    _table_kernel(np.where(seen, u, np.nan), np.where(seen, v, np.nan), c, n, float(W), float(H),
                  map_u, map_v, valid, redo)
    # pixels next to an unseen node: trace them exactly
    if redo.any():
        rr, cc = np.nonzero(redo)
        xr, yr = ground_from_output_pixel(cc, rr, n, mm_per_px)
        ur, vr, sr = project_ground(calib, xr, yr)
        ok = sr == VALID
        valid[rr, cc] = ok
        map_u[rr, cc] = np.where(ok, np.clip(ur, 0.0, W - 1.0), NO_SOURCE)
        map_v[rr, cc] = np.where(ok, np.clip(vr, 0.0, H - 1.0), NO_SOURCE)
    return map_u, map_v, valid


def _exact_maps(calib, n, mm_per_px):
    """Maps with every output pixel projected."""
    W, H = calib.image_size
    cols, rows = np.meshgrid(np.arange(n), np.arange(n))
    x, y = ground_from_output_pixel(cols, rows, n, mm_per_px)
    u, v, st = project_ground(calib, x, y)
    valid = st == VALID
    # clamp the half-pixel margin at the frame edge (bilinear never
    # blends with the border, so alpha is exactly 0 or 255)
    map_u = np.where(valid, np.clip(u, 0.0, W - 1.0), NO_SOURCE).astype(np.float32)
    map_v = np.where(valid, np.clip(v, 0.0, H - 1.0), NO_SOURCE).astype(np.float32)
    return map_u, map_v, valid


def birdseye_table(calib: calib_mod.Calibration, mm_per_px: float = 10.0, extent_mm: float = 6000.0,
                   coarse: int | None = None) -> BirdseyeTable:
    """The bird's-eye remap table of a calibration (cached).

    Parameters
    ----------
    calib : Calibration
    mm_per_px : float
        Ground size of one output pixel (mm).
    extent_mm : float
        Side of the square ground area shown, robot at the centre (mm).
    coarse : int, optional
        Forward-project every ``coarse``-th output pixel (the nodes) and
        interpolate the rest with a local cubic (Catmull-Rom); pixels whose
        interpolation support holds an unseen node are projected exactly.
        1 projects every pixel.  Default: nodes every ``NODE_MM`` = 80 mm on
        the ground, ``coarse = max(1, floor(80 / mm_per_px))`` (8 at 10 mm/px),
        so the cost and the error do not depend on the resolution.  The error
        this costs is measured by ``bench/bench_views.py`` (``table_error_px``).

    Returns
    -------
    BirdseyeTable
    """
    if coarse is None:
        coarse = max(1, int(NODE_MM // mm_per_px)) if mm_per_px > 0 else 1
    key = (calib.to_yaml(), float(mm_per_px), float(extent_mm), int(coarse))
    return _TABLE_CACHE.get_or(key, lambda: _build_table(calib, mm_per_px, extent_mm, coarse))
