"""A checker grid grown from saddle points by its topology.

A seed saddle and its four neighbours along its two edge lines give a 3 x 3
grid; the grid then grows one whole row or column at a time, each new corner
predicted from the last three along its grid line (the lines bend smoothly
in a mirror image, so a quadratic step follows them) and accepted only when
a saddle sits there and the new squares' colours alternate with their
neighbours'.  The grid stops where the checker pattern stops."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

MAX_GAPS = 1           # corners of a new grid line that may come from refining the prediction alone
STEP_TOL = 0.35        # a predicted corner matches a saddle within this fraction of the local spacing
MAX_SEEDS = 60         # seeds tried, strongest first
_K_NEAR = 12           # saddles looked at around a seed
_COS_OPPOSITE = np.cos(np.radians(25))  # two neighbours on one grid line: within 25 deg of opposite
_MIN_COLOUR_STEP = 0.3  # a square's colour step to its neighbour, as a fraction of the saddle contrast


class _Ctx:
    """The saddles, their k-d tree and the grey image a grid is grown over."""

    def __init__(self, xy: np.ndarray, edges: np.ndarray, contrast: np.ndarray, blur: np.ndarray,
                 refine: Callable[[np.ndarray], np.ndarray] | None = None):
        from scipy.spatial import cKDTree  # deferred: scipy.spatial costs 0.18 s at start-up (--corners needs none)

        self.xy, self.edges, self.contrast, self.blur, self.refine = xy, edges, contrast, blur, refine
        self.tree = cKDTree(xy)
        self.h, self.w = blur.shape

    def add(self, pts: np.ndarray) -> np.ndarray:
        """Append corners found by refining a prediction (no saddle there); their new indices."""
        n = len(self.xy)
        self.xy = np.vstack([self.xy, pts])
        self.contrast = np.r_[self.contrast, np.full(len(pts), np.median(self.contrast))]
        return np.arange(n, n + len(pts))

    def sample(self, pts: np.ndarray) -> np.ndarray:
        """Bilinear grey values at (n, 2) u, v (NaN outside the image)."""
        u, v = pts[:, 0], pts[:, 1]
        ok = (u >= 0) & (v >= 0) & (u <= self.w - 1.001) & (v <= self.h - 1.001)
        out = np.full(len(pts), np.nan)
        u0, v0 = np.floor(u[ok]).astype(int), np.floor(v[ok]).astype(int)
        fu, fv = u[ok] - u0, v[ok] - v0
        b = self.blur
        out[ok] = ((1 - fu) * (1 - fv) * b[v0, u0] + fu * (1 - fv) * b[v0, u0 + 1]
                   + (1 - fu) * fv * b[v0 + 1, u0] + fu * fv * b[v0 + 1, u0 + 1])
        return out

    def nearest(self, pred: np.ndarray, tol: np.ndarray) -> np.ndarray:
        """Index of the saddle nearest each predicted point if within tol, else -1."""
        d, j = self.tree.query(pred)
        return np.where(d <= tol, j, -1)


def _cross_neighbours(ctx: _Ctx, i: int) -> list[int] | None:
    """Saddle i's four grid neighbours: among its nearest saddles, the two
    pairs of nearly opposite ones (two grid lines through i) with the least
    total length, each pair's line along one of i's edge lines."""
    k = min(_K_NEAR, len(ctx.xy))
    _, idx = ctx.tree.query(ctx.xy[i], k=k)
    idx = np.atleast_1d(idx)[1:]
    d = ctx.xy[idx] - ctx.xy[i]
    n = np.linalg.norm(d, axis=1)
    u = d / n[:, None]
    cos = u @ u.T
    ratio = np.maximum(n[:, None], n[None]) / np.minimum(n[:, None], n[None])
    a, b = np.nonzero(np.triu((cos < -_COS_OPPOSITE) & (ratio < 1.8), 1))
    if len(a) < 2:
        return None
    axis = (u[a] - u[b]) / 2
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    along_edge = np.abs(axis @ ctx.edges[i].T).max(axis=1) > np.cos(np.radians(30))
    best, best_len = None, np.inf
    for p in range(len(a)):
        for q in range(p + 1, len(a)):
            if len({a[p], b[p], a[q], b[q]}) < 4 or not (along_edge[p] and along_edge[q]):
                continue
            if abs(axis[p] @ axis[q]) > np.cos(np.radians(35)):
                continue
            total = n[a[p]] + n[b[p]] + n[a[q]] + n[b[q]]
            if total < best_len:
                best, best_len = [idx[a[p]], idx[b[p]], idx[a[q]], idx[b[q]]], total
    return None if best is None else [int(j) for j in best]


def _colours_alternate(ctx: _Ctx, grid: np.ndarray) -> bool:
    """Every square of the grid differs in colour from its right and lower
    neighbour squares, with the sign of a checker pattern."""
    p = ctx.xy[grid]
    centres = (p[:-1, :-1] + p[1:, :-1] + p[:-1, 1:] + p[1:, 1:]) / 4
    c = ctx.sample(centres.reshape(-1, 2)).reshape(centres.shape[:2])
    if np.isnan(c).any():
        return False
    ii, jj = np.indices(c.shape)
    sign = np.where((ii + jj) % 2 == 0, 1.0, -1.0)
    s = (c - np.median(c)) * sign
    if s.mean() < 0:
        s = -s
    step = _MIN_COLOUR_STEP * np.median(ctx.contrast[grid]) / 2
    return bool((s > step).all())


def _seed(ctx: _Ctx, i: int) -> np.ndarray | None:
    """A 3 x 3 grid of saddle indices centred on saddle i, or None."""
    nb = _cross_neighbours(ctx, i)
    if nb is None:
        return None
    c = ctx.xy[i]
    r, left, up, down = (ctx.xy[j] for j in nb)
    lens = np.linalg.norm(np.array([r, left, up, down]) - c, axis=1)
    if lens.max() > 2.5 * lens.min():
        return None
    g = np.full((3, 3), -1, int)
    g[1, 1], g[1, 2], g[1, 0], g[0, 1], g[2, 1] = i, nb[0], nb[1], nb[2], nb[3]
    for (a, b) in ((0, 0), (0, 2), (2, 0), (2, 2)):
        pred = ctx.xy[g[1, b]] + ctx.xy[g[a, 1]] - c
        g[a, b] = ctx.nearest(pred[None], np.array([STEP_TOL * lens.min()]))[0]
    if (g < 0).any() or len(set(g.ravel())) != 9 or not _colours_alternate(ctx, g):
        return None
    return g


def _predict(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Next points beyond the last row of p (m, k, 2) and the local spacing (k,)."""
    step = p[-1] - p[-2]
    spacing = np.linalg.norm(step, axis=1)
    if len(p) >= 3:
        return p[-1] + 2 * step - (p[-2] - p[-3]), spacing
    return p[-1] + step, spacing


def _try_extend(ctx: _Ctx, grid: np.ndarray) -> tuple[np.ndarray | None, float, bool]:
    """Grid with one more row at the bottom, its mean prediction error
    (fraction of spacing) and whether the predicted row left the image."""
    pred, spacing = _predict(ctx.xy[grid[-3:]] if len(grid) >= 3 else ctx.xy[grid])
    outside = bool(((pred < 0) | (pred > [ctx.w - 1, ctx.h - 1])).any())
    tol = STEP_TOL * spacing
    j = ctx.nearest(pred, tol)
    miss = j < 0
    if miss.sum() > MAX_GAPS or miss[0] or miss[-1] or len(set(j[~miss])) != (~miss).sum() \
            or np.isin(j[~miss], grid).any() or (miss.any() and (ctx.refine is None or len(j) < 3)):
        return None, np.inf, outside
    err = np.zeros(len(j))
    if miss.any():
        # a junction the saddle test missed (an over-exposed board pinches them): refine the prediction
        q = ctx.refine(pred[miss])
        if not (np.linalg.norm(q - pred[miss], axis=1) <= tol[miss]).all():   # NaN: no junction found
            return None, np.inf, outside
        j[miss] = ctx.add(q)
        err[miss] = STEP_TOL
    new = np.vstack([grid, j[None]])
    if not _colours_alternate(ctx, new[-3:] if len(new) >= 3 else new):
        return None, np.inf, outside
    err[~miss] = np.linalg.norm(ctx.xy[j[~miss]] - pred[~miss], axis=1) / spacing[~miss]
    return new, float(np.mean(err)), outside


_SIDES = (  # (to the bottom frame, back)
    (lambda g: g, lambda g: g),
    (lambda g: g[::-1], lambda g: g[::-1]),
    (lambda g: g.T, lambda g: g.T),
    (lambda g: g.T[::-1], lambda g: g[::-1].T),
)


def _grow(ctx: _Ctx, grid: np.ndarray, limit: int) -> tuple[np.ndarray, bool]:
    """Grow a seed grid side by side, best prediction first, until no side
    extends (or the grid holds ``limit`` corners); also whether a blocked
    side's prediction left the image."""
    while grid.size < limit:
        best, best_err, outside = None, np.inf, False
        for to_bottom, back in _SIDES:
            new, err, out = _try_extend(ctx, to_bottom(grid))
            outside |= out
            if new is not None and err < best_err:
                best, best_err = back(new), err
        if best is None:
            return grid, outside
        grid = best
    return grid, False


def grow_grids(xy: np.ndarray, edges: np.ndarray, contrast: np.ndarray, score: np.ndarray,
               blur: np.ndarray, limit: int = 4000, refine: Callable[[np.ndarray], np.ndarray] | None = None
               ) -> tuple[np.ndarray, list[tuple[np.ndarray, bool]]]:
    """Checker grids grown from the strongest saddles.

    Parameters
    ----------
    xy : (n, 2) saddle positions px (sub-pixel); edges : (n, 2, 2) unit edge
    directions; contrast : (n,); score : (n,) seed order (higher first);
    blur : (H, W) float grey image the square colours are read from;
    limit : most corners a grid may grow to; refine : (m, 2) -> (m, 2) px,
    a junction near each predicted point, NaN where none (None: every corner must be a saddle).

    Returns
    -------
    (xy2, [(grid, cut)] largest first): xy2 (n2, 2) is xy followed by the
    corners refined from predictions; grid is (rows, cols) int indices into
    xy2; cut is True when growth stopped at the image border.
    """
    if len(xy) < 9:
        return xy, []
    ctx = _Ctx(xy, edges, contrast, blur, refine)
    used = np.zeros(len(xy), bool)
    out = []
    for i in np.argsort(-score)[:MAX_SEEDS]:
        if used[i]:
            continue
        g = _seed(ctx, int(i))
        if g is None:
            continue
        g, cut = _grow(ctx, g, limit)
        used[g.ravel()[g.ravel() < len(used)]] = True
        out.append((g, cut))
    out.sort(key=lambda gc: -gc[0].size)
    return ctx.xy, out
