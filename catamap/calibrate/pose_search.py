"""The robot's pose on the field from mapped line pixels, before any fit.

The heading modulo 90 degrees comes from the mapped lines' directions (field
lines are axis-parallel, :func:`heading_modulo_90`); then every position on
a grid over the field and four headings is scored with a precomputed
distance table and a bounded cost (400 mm, 2.5 degree steps), and the best
cells are refined on finer local grids before the candidates are picked
(:func:`search_pose`); poses the field's
symmetry makes equivalent are reported by :func:`symmetric_poses`.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.detect.lines import LinePixels
from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.synth.field import DistanceTable, Field
from catamap.util.jit import pjit, prange

C_MM = 150.0      # the bounded cost's width
REFINED = 60      # the grid's best distinct cells refined before the candidates are picked
SCANNED = 5000    # at most this many of the best cells are looked at to find them


def field_table(field: Field, cell_mm: float) -> DistanceTable:
    """The field's distance table (Field.distance_table, 2 m margin), built
    once per field object and cell size (mm)."""
    cache = field.__dict__.setdefault("_selfcal_tables", {})
    if cell_mm not in cache:
        cache[cell_mm] = field.distance_table(cell_mm=cell_mm, margin_mm=2000.0)
    return cache[cell_mm]


@pjit
def chamfer_scores(x, y, w, c2, Xs, Ys, hs, x0, y0, cell, table, out):
    """Bounded chamfer cost of robot-frame points (x, y) (mm, (N,)) at every
    pose of the grid Xs x Ys x hs (mm, mm, rad), into ``out`` (flat, heading
    fastest): per point ``w d^2 / (c2 + d^2)`` with ``d`` the distance-table
    value (bilinear), ``w`` the point's weight off the table; ``c2`` (N,)
    each point's squared cost width (mm^2)."""
    ny, nx = table.shape
    nh = hs.size
    for k in prange(Xs.size * Ys.size * nh):
        ih = k % nh
        ij = k // nh
        iy = ij % Ys.size
        ix = ij // Ys.size
        ch, sh = math.cos(hs[ih]), math.sin(hs[ih])
        s = 0.0
        for i in range(x.size):
            X = Xs[ix] + ch * x[i] - sh * y[i]
            Y = Ys[iy] + sh * x[i] + ch * y[i]
            fx = (X - x0) / cell
            fy = (Y - y0) / cell
            if fx < 0.0 or fy < 0.0 or fx > nx - 1.001 or fy > ny - 1.001:
                s += w[i]
                continue
            i0 = int(fx)
            j0 = int(fy)
            tx = fx - i0
            ty = fy - j0
            a = table[j0, i0] + (table[j0, i0 + 1] - table[j0, i0]) * tx
            b = table[j0 + 1, i0] + (table[j0 + 1, i0 + 1] - table[j0 + 1, i0]) * tx
            d = a + (b - a) * ty
            s += w[i] * d * d / (c2[i] + d * d)
        out[k] = s


def heading_modulo_90(calib: Calibration, lines: LinePixels, max_range_mm: float = 5000.0) -> tuple[float, float]:
    """The robot's heading modulo 90 degrees, from the directions of the
    mapped line pixels (field lines are parallel to the field's axes).

    Only pixels mapped within ``max_range_mm`` count.  Returns
    (heading_rad in [0, pi/2), peak strength 0..1)."""
    tu, tv = -lines.normal[:, 1], lines.normal[:, 0]   # along the line
    h = 0.75
    x0, y0, s0 = trace.ground_from_pixel(calib, lines.u_px - h * tu, lines.v_px - h * tv)
    x1, y1, s1 = trace.ground_from_pixel(calib, lines.u_px + h * tu, lines.v_px + h * tv)
    ok = (s0 == 0) & (s1 == 0) & (np.hypot(x0, y0) < max_range_mm)
    ang = np.arctan2(y1[ok] - y0[ok], x1[ok] - x0[ok])
    # directions modulo 90 degrees as angles on a circle (times 4)
    z = np.exp(4j * ang)
    hist_bins = 360
    idx = (np.floor(((4 * ang) % (2 * np.pi)) / (2 * np.pi) * hist_bins)).astype(int) % hist_bins
    hist = np.bincount(idx, minlength=hist_bins).astype(float)
    k = np.exp(-0.5 * (np.arange(-15, 16) / 4.0) ** 2)
    hs = np.convolve(np.r_[hist[-15:], hist, hist[:15]], k, mode="same")[15:-15]
    peak = int(np.argmax(hs))
    a4 = (peak + 0.5) / hist_bins * 2 * np.pi
    # refine by the circular mean around the peak
    near = np.abs(np.angle(z * np.exp(-1j * a4))) < 0.5
    if near.sum() > 5:
        a4 = a4 + np.angle(np.mean(z[near] * np.exp(-1j * a4)))
    strength = float(np.abs(np.mean(z))) if z.size else 0.0
    # the robot heading h maps robot directions to field ones: field = robot + h
    return float((-(a4 / 4.0)) % (np.pi / 2)), strength


def search_pose(calib: Calibration, lines: LinePixels, field: Field, *, step_mm: float = 400.0,
                max_range_mm: float = 4500.0, n_points: int = 300, top: int = 6, rng_seed: int = 0) -> list:
    """Global search of the robot's pose on the field.

    ``n_points`` of the pixels mapped within ``max_range_mm`` are scored on
    a ``step_mm`` grid.  Returns up to ``top`` candidates ((x_mm, y_mm,
    heading_rad), bounded cost per point), best first (distinct by at least
    0.5 m or 10 degrees); [] with fewer than 20 usable pixels."""
    x, y, st = trace.ground_from_pixel(calib, lines.u_px, lines.v_px)
    ok = (st == 0) & (np.hypot(x, y) < max_range_mm)
    x, y = x[ok], y[ok]
    if x.size < 20:
        return []
    rng = np.random.default_rng(rng_seed)
    if x.size > n_points:
        sel = rng.choice(x.size, n_points, replace=False)
        x, y = x[sel], y[sel]
    w = np.ones_like(x)
    h90, _ = heading_modulo_90(calib, lines)
    hs = np.array([h90 + k * np.pi / 2 + d for k in range(4) for d in np.radians([-2.5, 0, 2.5])])
    table = field_table(field, 40.0)
    hx, hy = 0.5 * field.length_mm, 0.5 * field.width_mm
    Xs = np.arange(-hx, hx + 1e-9, step_mm)
    Ys = np.arange(-hy, hy + 1e-9, step_mm)
    out = np.empty(Xs.size * Ys.size * hs.size)
    c2 = np.full(x.size, C_MM ** 2)
    chamfer_scores(x, y, w, c2, Xs, Ys, hs, table.x0, table.y0, table.cell_mm, table.table, out)
    order = np.argsort(out)
    grid = []
    for k in order[:SCANNED]:
        ih = k % hs.size
        ij = k // hs.size
        p = (Xs[ij // Ys.size], Ys[ij % Ys.size], hs[ih])
        # one cell per basin: a line seen alone scores alike all along it
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 1.5 * step_mm or
               abs(math.remainder(p[2] - q[2], 2 * math.pi)) > math.radians(10) for q in grid):
            grid.append(p)
        if len(grid) >= REFINED:
            break
    # the grid is coarser than the cost's width: the true pose's cell can
    # score worse than a wrong one's, so the best cells are refined first
    refined = sorted((_refine_locally(x, y, w, c2, table, p, step_mm) for p in grid), key=lambda pc: pc[1])
    cands, seen = [], []
    for p, cost in refined:
        # distinct from every candidate so far and from its symmetric twin
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 500 or
               abs(math.remainder(p[2] - q[2], 2 * math.pi)) > math.radians(10) for q in seen):
            cands.append((p, cost / x.size))
            seen += [p] + symmetric_poses(p, field)
        if len(cands) >= top:
            break
    return cands


def _refine_locally(x, y, w, c2, table, pose, step_mm: float, rounds: int = 3) -> tuple[tuple, float]:
    """A pose refined on local 5 x 5 x 5 grids about ``pose``, each round at
    half the last one's steps (from half the search's step and 1.25
    degrees); returns (pose, score)."""
    best, cost = tuple(pose), math.inf
    dx, dh = 0.5 * step_mm, math.radians(1.25)
    offs = np.arange(-2, 3, dtype=float)
    out = np.empty(125)
    for _ in range(rounds):
        Xs, Ys, hs = best[0] + dx * offs, best[1] + dx * offs, best[2] + dh * offs
        chamfer_scores(x, y, w, c2, Xs, Ys, hs, table.x0, table.y0, table.cell_mm, table.table, out)
        k = int(np.argmin(out))
        if out[k] < cost:
            cost = float(out[k])
            best = (float(Xs[(k // 5) // 5]), float(Ys[(k // 5) % 5]), float(hs[k % 5]))
        dx, dh = 0.5 * dx, 0.5 * dh
    return best, cost


def symmetric_poses(pose: tuple, field: Field, tol_mm: float = 1.0) -> list[tuple]:
    """Poses that the field's symmetry makes indistinguishable from ``pose``
    (the 180-degree rotation about the centre, for a field whose line
    centres map onto themselves within ``tol_mm``): a list of (x_mm, y_mm,
    heading_rad)."""
    X, Y, h = pose
    rot = (-X, -Y, math.remainder(h + math.pi, 2 * math.pi))
    cache = field.__dict__.setdefault("_symmetric", {})
    if tol_mm not in cache:
        pts = field.sample_centre_points(200.0)
        cache[tol_mm] = bool(np.all(field.distance_to_lines(-pts[:, 0], -pts[:, 1]) < tol_mm))
    return [rot] if cache[tol_mm] else []

