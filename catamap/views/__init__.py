"""Visual feedback: the bird's-eye view and the ground grid overlay.

Two pictures let a person judge a calibration at a glance (the source
chapter's figures 12 and 13): the camera image re-projected onto the ground
seen from above, in which the field's lines must come out straight and
parallel and its circles round, and a ground grid (lines of constant x and
y every 0.5 m, circles of given radii) drawn over the camera image.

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

Everything here calls the one tracer, :mod:`catamap.trace`: the remap table
is :func:`catamap.model.project.pixel_from_ground` (forward projection) of the
output pixel centres; the splat method and the test images use
:func:`catamap.trace.ground_from_pixel`.  Tables and projected grids are
cached per calibration (keyed on ``calib.to_yaml()``), so an interactive tool
may call :func:`birdseye` and :func:`grid_overlay` many times a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from catamap.maps.distance_map import compute_map
from catamap.model import project, trace
from catamap.util.jit import jit

VALID, OUTSIDE = trace.VALID, trace.OUTSIDE

# map entries of output pixels without a source: far outside the frame, so
# cv2.remap with BORDER_CONSTANT returns transparent black there
NO_SOURCE = -64.0

_CACHE_SIZE = 8


def _cache_put(cache: dict, key, value):
    if len(cache) >= _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


# ---------------------------------------------------------------------------
# Forward projection with cheap starting points
# ---------------------------------------------------------------------------

class _GuessIndex:
    """Starting pixels for the forward projection: a padded pixel grid (every
    ``STEP`` px) traced once with ground_from_pixel, looked up by nearest
    ground point: a 4x coarser grid than the trace module's own log-polar
    table (built per calibration too); the Newton solve itself is the trace's."""

    STEP = 8.0

    def __init__(self, calib):
        from scipy.spatial import cKDTree

        W, H = calib.image_size
        pad = 0.35 * max(W, H)  # the mirror may reach beyond the frame
        us = np.arange(-pad, W - 1 + pad + self.STEP, self.STEP)
        vs = np.arange(-pad, H - 1 + pad + self.STEP, self.STEP)
        U, V = np.meshgrid(us, vs)
        x, y, st = trace.ground_from_pixel(calib, U, V)
        ok = st == VALID
        self.u, self.v = U[ok], V[ok]
        self.tree = cKDTree(np.c_[x[ok], y[ok]]) if ok.any() else None

    def guess(self, x, y):
        if self.tree is None:
            nan = np.full(x.shape, np.nan)
            return nan, nan.copy()
        _, i = self.tree.query(np.c_[x, y], workers=2 if x.size > 20000 else 1)
        return self.u[i], self.v[i]


_GUESS_CACHE: dict = {}


def _guess_index(calib) -> _GuessIndex:
    key = calib.to_yaml()
    g = _GUESS_CACHE.get(key)
    return g if g is not None else _cache_put(_GUESS_CACHE, key, _GuessIndex(calib))


def project_ground(calib, x_mm, y_mm, guess=None):
    """:func:`catamap.model.project.pixel_from_ground`, with cheaper starting points.

    Same contract: returns ``u, v`` (float64, NaN where no pixel sees the
    point) and ``status`` (uint8: 0 inside the image, 1 not seen by the
    mirror, 5 seen by the mirror but outside the image frame), broadcast
    shape of the inputs.  The starting pixels come from ``guess`` or from a
    nearest-sample index over a coarse traced grid, cheaper to build per
    calibration than the trace module's own table; the solve is the trace's.

    Parameters
    ----------
    guess : (u0, v0) arrays of the inputs' shape, optional
        Starting pixels (e.g. the same points' pixels under a slightly
        different calibration).  Points whose solve from it fails are solved
        again from the index, so a bad guess costs time, never a wrong answer.
    """
    x, y = np.broadcast_arrays(np.asarray(x_mm, dtype=np.float64), np.asarray(y_mm, dtype=np.float64))
    shape = x.shape
    xf = np.ascontiguousarray(x).ravel()
    yf = np.ascontiguousarray(y).ravel()
    index = _guess_index(calib)
    if guess is None:
        u, v, st = project.pixel_from_ground(calib, xf, yf, guess=index.guess(xf, yf))
    else:
        gu = np.broadcast_to(np.asarray(guess[0], np.float64), shape).ravel()
        gv = np.broadcast_to(np.asarray(guess[1], np.float64), shape).ravel()
        u, v, st = project.pixel_from_ground(calib, xf, yf, guess=(gu, gv))
        redo = np.nonzero((st != VALID) & (st != OUTSIDE))[0]
        if redo.size:
            xr, yr = xf[redo], yf[redo]
            u[redo], v[redo], st[redo] = project.pixel_from_ground(calib, xr, yr, guess=index.guess(xr, yr))
    return u.reshape(shape), v.reshape(shape), st.reshape(shape)


# ---------------------------------------------------------------------------
# Bird's-eye remap table
# ---------------------------------------------------------------------------

def output_size(mm_per_px: float, extent_mm: float) -> int:
    """Side N of the square bird's-eye output, in pixels."""
    if not (mm_per_px > 0 and math.isfinite(mm_per_px)):
        raise ValueError(f"mm_per_px must be a positive number, got {mm_per_px}")
    if not (extent_mm > 0 and math.isfinite(extent_mm)):
        raise ValueError(f"extent_mm must be a positive number, got {extent_mm}")
    n = int(round(extent_mm / mm_per_px))
    if n < 2 or n > 8192:
        raise ValueError(f"extent_mm / mm_per_px = {extent_mm / mm_per_px:.0f} px: expected 2 to 8192 output pixels a side")
    return n


def ground_from_output_pixel(col, row, n: int, mm_per_px: float):
    """Robot-frame ground point (x_mm, y_mm) of bird's-eye output pixels."""
    c = n / 2.0 - 0.5
    return (c - np.asarray(row, float)) * mm_per_px, (c - np.asarray(col, float)) * mm_per_px


def output_pixel_from_ground(x_mm, y_mm, n: int, mm_per_px: float):
    """Bird's-eye output pixel (col, row), fractional, of ground points."""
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
    fixed: tuple = field(repr=False)  # cv2.convertMaps fixed-point maps

    @property
    def size(self) -> int:
        return self.map_u.shape[0]

    def ground_from_output_pixel(self, col, row):
        return ground_from_output_pixel(col, row, self.size, self.mm_per_px)

    def output_pixel_from_ground(self, x_mm, y_mm):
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
    One thread: on the shared machine a parallel loop waited for busy cores
    far longer than it saved."""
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


_LAST_NODES: dict = {}


def _build_table(calib, mm_per_px, extent_mm, coarse):
    n = output_size(mm_per_px, extent_mm)
    W, H = calib.image_size
    c = max(1, int(coarse))
    if c > 1:
        k = (n - 1 + c - 1) // c + 1  # nodes 0, c, .., >= n-1
        nodes = np.arange(k) * c
        cols, rows = np.meshgrid(nodes, nodes)
        x, y = ground_from_output_pixel(cols, rows, n, mm_per_px)
        # warm start: the same nodes' pixels under the last calibration
        # (the interactive tool nudges one parameter at a time)
        wkey = (tuple(calib.image_size), float(mm_per_px), float(extent_mm), c)
        u, v, st = project_ground(calib, x, y, guess=_LAST_NODES.get(wkey))
        _LAST_NODES[wkey] = (np.where(st == VALID, u, np.where(st == OUTSIDE, u, np.nan)),
                             np.where((st == VALID) | (st == OUTSIDE), v, np.nan))
        if len(_LAST_NODES) > _CACHE_SIZE:
            _LAST_NODES.pop(next(iter(_LAST_NODES)))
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
    else:
        cols, rows = np.meshgrid(np.arange(n), np.arange(n))
        x, y = ground_from_output_pixel(cols, rows, n, mm_per_px)
        u, v, st = project_ground(calib, x, y)
        valid = st == VALID
        # clamp the half-pixel margin at the frame edge (bilinear never
        # blends with the border, so alpha is exactly 0 or 255)
        map_u = np.where(valid, np.clip(u, 0.0, W - 1.0), NO_SOURCE).astype(np.float32)
        map_v = np.where(valid, np.clip(v, 0.0, H - 1.0), NO_SOURCE).astype(np.float32)
    fixed = cv2.convertMaps(map_u, map_v, cv2.CV_16SC2)
    return BirdseyeTable(map_u, map_v, valid, float(mm_per_px), float(extent_mm), (int(W), int(H)), c,
                         calib.to_yaml(), fixed)


_TABLE_CACHE: dict = {}


NODE_MM = 80.0  # default ground spacing of the traced nodes of a table


def birdseye_table(calib, mm_per_px: float = 10.0, extent_mm: float = 6000.0, coarse: int | None = None) -> BirdseyeTable:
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
    t = _TABLE_CACHE.get(key)
    return t if t is not None else _cache_put(_TABLE_CACHE, key, _build_table(calib, mm_per_px, extent_mm, coarse))


def _as_rgba(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGBA)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2RGBA)
    if img.ndim == 3 and img.shape[2] == 4:
        return img
    raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {img.shape}")


def _check_size(image, calib):
    H, W = np.asarray(image).shape[:2]
    if (W, H) != tuple(calib.image_size):
        raise ValueError(f"image is {W} x {H} px, but the calibration expects "
                         f"{calib.image_size[0]} x {calib.image_size[1]} (camera.image_size_px)")


def birdseye(image, calib, mm_per_px: float = 10.0, extent_mm: float = 6000.0, method: str = "inverse",
             table: BirdseyeTable | None = None, mask: np.ndarray | None = None,
             out: np.ndarray | None = None) -> np.ndarray:
    """The camera image re-projected onto the ground, seen from above.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) RGB or (H, W, 4) uint8
        A camera frame of the calibration's image size.
    calib : Calibration
    mm_per_px, extent_mm : float
        Output resolution and side (see the module docstring).
    method : "inverse" or "splat"
        ``inverse``: every output pixel samples the image (bilinear) at its
        forward projection, through the cached :func:`birdseye_table`.
        ``splat`` (the source chapter's method): every camera pixel lands at
        its ground point (the distance map); output pixels hit by several are
        averaged; each empty one gets the average of the four nearest samples
        weighted by inverse distance, if the nearest lies within 0.75 of the
        local sample spacing (the map's resolution).
    table : BirdseyeTable, optional
        A precomputed table (inverse method); overrides mm_per_px/extent_mm.
    mask : (H, W) array, optional
        0 where camera pixels are to be ignored (robot body, posts): those
        output pixels become transparent.
    out : (N, N, 4) uint8, optional
        Buffer to write into (inverse method, no mask), saves an allocation.

    Returns
    -------
    (N, N, 4) uint8 RGBA; alpha 0 (and RGB 0) where there is no source pixel.
    """
    _check_size(image, calib)
    if method == "splat":
        return _splat(image, calib, mm_per_px, extent_mm, mask)
    if method != "inverse":
        raise ValueError(f"method must be 'inverse' or 'splat', got {method!r}")
    if table is None:
        table = birdseye_table(calib, mm_per_px, extent_mm)
    elif table.calibration_yaml != calib.to_yaml():
        raise ValueError("the table was built for another calibration")
    src = _as_rgba(image)
    m1, m2 = table.fixed
    res = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, dst=out if mask is None else None,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != src.shape[:2]:
            raise ValueError(f"mask is {m.shape[1]} x {m.shape[0]} px, expected {src.shape[1]} x {src.shape[0]}")
        keep = cv2.remap((m > 0).astype(np.uint8), table.map_u, table.map_v, cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        res[keep == 0] = 0
    return res


_MAP_CACHE: dict = {}


def _ground_map(calib):
    key = calib.to_yaml()
    m = _MAP_CACHE.get(key)
    return m if m is not None else _cache_put(_MAP_CACHE, key, compute_map(calib))


def _splat(image, calib, mm_per_px, extent_mm, mask):
    from scipy.spatial import cKDTree

    n = output_size(mm_per_px, extent_mm)
    dm = _ground_map(calib)
    src = _as_rgba(image).reshape(-1, 4)[:, :3].astype(np.float64)
    ok = dm.valid.ravel()
    if mask is not None:
        ok = ok & (np.asarray(mask).ravel() > 0)
    col, row = output_pixel_from_ground(dm.x_mm.ravel()[ok].astype(np.float64),
                                        dm.y_mm.ravel()[ok].astype(np.float64), n, mm_per_px)
    colour = src[ok]
    spacing = np.maximum(dm.resolution_mm_per_px.ravel()[ok] / mm_per_px, 1.0)
    near = (col > -2) & (col < n + 1) & (row > -2) & (row < n + 1)  # keep a margin for the fill
    col, row, colour, spacing = col[near], row[near], colour[near], spacing[near]
    out = np.zeros((n, n, 4), dtype=np.uint8)
    if col.size == 0:
        return out
    ic, ir = np.rint(col).astype(np.int64), np.rint(row).astype(np.int64)
    inside = (ic >= 0) & (ic < n) & (ir >= 0) & (ir < n)
    idx = ir[inside] * n + ic[inside]
    count = np.bincount(idx, minlength=n * n)
    acc = np.stack([np.bincount(idx, weights=colour[inside, ch], minlength=n * n) for ch in range(3)], axis=1)
    hit = count > 0
    rgb = np.zeros((n * n, 3))
    rgb[hit] = acc[hit] / count[hit, None]
    # fill the empty pixels from the four nearest samples (inverse distance)
    tree = cKDTree(np.c_[col, row])
    empty = np.nonzero(~hit)[0]
    er, ec = np.divmod(empty, n)
    d, j = tree.query(np.c_[ec, er].astype(np.float64), k=min(4, col.size), workers=-1)
    if d.ndim == 1:
        d, j = d[:, None], j[:, None]
    reach = 0.75 * spacing[j[:, 0]]
    fill = d[:, 0] <= reach
    w = 1.0 / np.maximum(d[fill], 1e-6)
    rgb[empty[fill]] = (w[:, :, None] * colour[j[fill]]).sum(axis=1) / w.sum(axis=1)[:, None]
    have = hit.copy()
    have[empty[fill]] = True
    out.reshape(-1, 4)[:, :3] = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    out.reshape(-1, 4)[:, 3] = np.where(have, 255, 0)
    out.reshape(-1, 4)[~have, :3] = 0
    return out


# ---------------------------------------------------------------------------
# Annotations on the bird's-eye view
# ---------------------------------------------------------------------------

def draw_scale_bar_and_robot(view: np.ndarray, mm_per_px: float, robot_radius_mm: float = 250.0,
                             bar_mm: float | None = None, colour=(255, 255, 255)) -> np.ndarray:
    """Draw, in place, a scale bar (bottom left, labelled) and the robot's
    outline (a circle of ``robot_radius_mm`` at the centre with a tick to its
    front) on a bird's-eye view of ``mm_per_px``.  Returns ``view``.

    ``bar_mm`` defaults to the largest of 0.5, 1, 2, 5 m that is at most a
    quarter of the view's width."""
    n = view.shape[1]
    col4 = tuple(int(c) for c in colour) + ((255,) if view.shape[2] == 4 else ())
    if bar_mm is None:
        width_mm = n * mm_per_px
        bar_mm = max([b for b in (100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0) if b <= width_mm / 4] or [100.0])
    S = 16  # sub-pixel shift for cv2 drawing
    c = n / 2.0 - 0.5
    # robot outline: centre at ground (0, 0), front (+x) at the top
    cv2.circle(view, (int(round(c * S)), int(round(c * S))), int(round(robot_radius_mm / mm_per_px * S)),
               col4, 1, cv2.LINE_AA, shift=4)
    front = c - robot_radius_mm / mm_per_px
    tip = c - 1.4 * robot_radius_mm / mm_per_px
    cv2.line(view, (int(round(c * S)), int(round(front * S))), (int(round(c * S)), int(round(tip * S))),
             col4, 2, cv2.LINE_AA, shift=4)
    # scale bar
    length = bar_mm / mm_per_px
    x0, y0 = 10.0, view.shape[0] - 12.0
    pts = np.array([[x0, y0 - 4], [x0, y0], [x0 + length, y0], [x0 + length, y0 - 4]])
    cv2.polylines(view, [np.rint(pts * S).astype(np.int32)], False, col4, 2, cv2.LINE_AA, shift=4)
    label = f"{bar_mm / 1000:g} m" if bar_mm >= 1000 else f"{bar_mm:g} mm"
    cv2.putText(view, label, (int(x0), int(y0 - 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, col4, 1, cv2.LINE_AA)
    return view


def flatten(view_rgba: np.ndarray, background=(96, 96, 96)) -> np.ndarray:
    """An RGBA view composited over a neutral colour: (N, N, 3) uint8 RGB."""
    a = view_rgba[..., 3:4].astype(np.uint16)
    bg = np.asarray(background, dtype=np.uint16)
    return ((view_rgba[..., :3] * a + bg * (255 - a) + 127) // 255).astype(np.uint8)


# ---------------------------------------------------------------------------
# Ground grid projected into the camera image
# ---------------------------------------------------------------------------

@dataclass
class Curve:
    """One ground curve projected into the camera image.

    ``kind`` is "x" (constant x), "y" (constant y), "circle" or "field";
    ``value_mm`` the constant (or radius); ``u``, ``v`` the sub-pixel
    points, NaN where the curve is not seen (a break); ``label`` and
    ``label_px`` where to write the label (None if not seen)."""

    kind: str
    value_mm: float
    u: np.ndarray
    v: np.ndarray
    label: str
    label_px: tuple | None

    def runs(self):
        """The unbroken pieces, each an (n, 2) array of (u, v), n >= 2."""
        ok = np.isfinite(self.u) & np.isfinite(self.v)
        if not ok.any():
            return []
        edges = np.diff(np.r_[0, ok.astype(np.int8), 0])
        starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        return [np.c_[self.u[a:b], self.v[a:b]] for a, b in zip(starts, stops) if b - a >= 2]

    def smooth_runs(self, k: int = 4):
        """The runs refined ``k`` times by a Catmull-Rom spline through the
        projected points (in the image): smooth curves from few projections."""
        return [_catmull_rom_polyline(r, k) for r in self.runs()]


def _catmull_rom_polyline(p: np.ndarray, k: int) -> np.ndarray:
    """(n, 2) points -> ((n-1) k + 1, 2) points on the centripetal-free
    (uniform) Catmull-Rom spline through them; ends extrapolated linearly."""
    if k <= 1 or len(p) < 3:
        return p
    g = np.vstack([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    t = (np.arange(k) / k)[:, None, None]
    t2, t3 = t * t, t * t * t
    p0, p1, p2, p3 = g[:-3][None], g[1:-2][None], g[2:-1][None], g[3:][None]
    seg = 0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2 + (-p0 + 3 * p1 - 3 * p2 + p3) * t3)
    return np.vstack([seg.transpose(1, 0, 2).reshape(-1, 2), p[-1:]])


def _ground_curves(spacing_mm, circles_mm, extent_mm, step_mm):
    """Ground polylines (kind, value, x, y, label, label anchor)."""
    half = extent_mm / 2.0
    out = []
    if spacing_mm:
        k = int(math.floor(half / spacing_mm + 1e-9))
        t = np.linspace(-half, half, int(math.ceil(extent_mm / step_mm)) + 1)
        for i in range(-k, k + 1):
            c = i * spacing_mm
            lab = f"{c / 1000:g}"
            out.append(("x", c, np.full_like(t, c), t, f"x {lab}", (c, 0.25 * spacing_mm)))
            out.append(("y", c, t, np.full_like(t, c), f"y {lab}", (0.25 * spacing_mm, c)))
    for r in circles_mm or ():
        m = max(16, int(math.ceil(2 * math.pi * r / step_mm)))
        a = np.linspace(0.0, 2 * math.pi, m + 1)
        anchor = (r * math.cos(math.pi / 4), r * math.sin(math.pi / 4))
        out.append(("circle", float(r), r * np.cos(a), r * np.sin(a), f"{r / 1000:g} m", anchor))
    return out


def field_curves(field, pose, step_mm):
    """The field model's line centres in the robot frame.

    Parameters
    ----------
    field : catamap.field.Field
    pose : (x_mm, y_mm, heading_rad) of the robot on the field
    step_mm : spacing of the points along each line

    Returns
    -------
    list of ("field", 0.0, x_mm (M,), y_mm (M,), "", None): one per segment
    or arc, in the grid curves' tuple form (kind, radius, x, y, label,
    label anchor).
    """
    from catamap.synth.field import robot_from_field

    out = []
    for x0, y0, x1, y1 in np.asarray(field.segments, float).reshape(-1, 4):
        m = max(2, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / step_mm)) + 1)
        t = np.linspace(0.0, 1.0, m)
        X, Y = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        out.append((X, Y))
    for cx, cy, r, a0, a1 in np.asarray(field.arcs, float).reshape(-1, 5):
        m = max(8, int(math.ceil(abs(a1 - a0) * r / step_mm)) + 1)
        a = np.linspace(a0, a1, m)
        out.append((cx + r * np.cos(a), cy + r * np.sin(a)))
    curves = []
    for X, Y in out:
        x, y = robot_from_field(pose, X, Y)
        curves.append(("field", 0.0, np.asarray(x, float), np.asarray(y, float), "", None))
    return curves


_GRID_CACHE: dict = {}


def grid_curves(calib, spacing_mm: float = 500.0, circles_mm=(1000.0, 2000.0), extent_mm: float = 6000.0,
                field=None, pose=None, step_mm: float = 40.0) -> list[Curve]:
    """The ground grid (and optionally a field's lines) projected into the
    camera image by forward projection, one :class:`Curve` per line.

    Parameters
    ----------
    spacing_mm : float or None
        Lines of constant x and of constant y every ``spacing_mm`` within
        +-extent_mm/2 (None or 0: no lines).
    circles_mm : sequence of float
        Radii of circles about the robot centre.
    extent_mm : float
        Side of the square ground area the lines span.
    field, pose : catamap.field.Field and (x_mm, y_mm, heading_rad)
        The field model's line centres for that robot pose, drawn too.
    step_mm : float
        Ground sampling step of the projected points (40 mm; drawing refines
        them 4 times with a spline through them, see :meth:`Curve.smooth_runs`,
        within 0.05 px of a dense projection: ``tests/views/test_views.py``).

    Points seen outside the image frame (status 5) stay on the curve so it
    runs to the frame edge (drawing clips it there); points the mirror does
    not see (status 1) break it.
    """
    fkey = None
    if field is not None:
        if pose is None:
            raise ValueError("a field needs a robot pose (x_mm, y_mm, heading_rad)")
        fkey = (id(field), tuple(float(p) for p in pose))
    key = (calib.to_yaml(), spacing_mm, tuple(circles_mm or ()), extent_mm, fkey, step_mm)
    hit = _GRID_CACHE.get(key)
    if hit is not None:
        return hit
    parts = _ground_curves(spacing_mm, circles_mm, extent_mm, step_mm)
    if field is not None:
        parts += field_curves(field, pose, step_mm)
    curves = []
    if parts:
        xs = np.concatenate([p[2] for p in parts] + [np.array([p[5][0] for p in parts if p[5] is not None])])
        ys = np.concatenate([p[3] for p in parts] + [np.array([p[5][1] for p in parts if p[5] is not None])])
        u, v, st = project_ground(calib, xs, ys)
        seen = (st == VALID) | (st == OUTSIDE)
        u = np.where(seen, u, np.nan)
        v = np.where(seen, v, np.nan)
        i = 0
        anchors = len(xs) - sum(1 for p in parts if p[5] is not None)
        a = anchors
        for kind, value, x, y, label, anchor in parts:
            cu, cv = u[i:i + x.size], v[i:i + x.size]
            i += x.size
            lp = None
            if anchor is not None:
                if st[a] == VALID:
                    lp = (float(u[a]), float(v[a]))
                a += 1
            curves.append(Curve(kind, float(value), cu, cv, label, lp))
    if field is None:  # a field object may change under the same id
        _cache_put(_GRID_CACHE, key, curves)
    return curves


GRID_COLOURS = {"x": (255, 80, 60), "y": (60, 160, 255), "circle": (255, 230, 0), "field": (255, 0, 255)}


def grid_overlay(image, calib, spacing_mm: float = 500.0, circles_mm=(1000.0, 2000.0), extent_mm: float = 6000.0,
                 field=None, pose=None, thickness: int = 1, labels: bool = True, colours=None,
                 step_mm: float = 40.0) -> np.ndarray:
    """The ground grid drawn over a camera image.

    Lines of constant x (red) and constant y (blue) every ``spacing_mm``,
    circles of ``circles_mm`` (yellow) and, with ``field`` and ``pose``, the
    field model's line centres (magenta), each projected with the forward
    trace and drawn anti-aliased at 1/16 px precision; the axes x = 0 and
    y = 0 are drawn thicker.  Labels give the line's constant in metres.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 RGB
    calib : Calibration
    other parameters : see :func:`grid_curves`.

    Returns
    -------
    (H, W, 3) uint8 RGB, a new array.
    """
    _check_size(image, calib)
    img = np.asarray(image)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if img.ndim == 2 else img[..., :3].copy()
    cols = dict(GRID_COLOURS, **(colours or {}))
    S = 16
    for cur in grid_curves(calib, spacing_mm, circles_mm, extent_mm, field, pose, step_mm):
        colour = cols[cur.kind]
        th = thickness + (1 if cur.kind in ("x", "y") and cur.value_mm == 0 else 0)
        runs = cur.smooth_runs(4)
        if runs:
            # off-frame points may lie far out: clip to a safe int32 range
            pts = [np.rint(np.clip(r, -1e5, 1e5) * S).astype(np.int32) for r in runs]
            cv2.polylines(out, pts, False, colour, th, cv2.LINE_AA, shift=4)
        if labels and cur.label and cur.label_px is not None:
            cv2.putText(out, cur.label, (int(round(cur.label_px[0])) + 2, int(round(cur.label_px[1])) - 2),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.3, colour, 1, cv2.LINE_AA)
    return out
