"""The coarse global search that starts an unknown mirror: which radial
mapping (pixel radius -> ground range) and which pose on the field put the
frame's line pixels on the field's lines.

A single frame cannot tell a mirror twice as large and twice as far from the
original, nor the robot's pose: these are what the image cannot pin down, so
they are searched, not guessed.  The mapping is the two-parameter family
r = a tan(b rho) about the lens axis's image (rho px), with the ground
azimuth following the image azimuth; it spans the single-viewpoint mirrors
met in practice (hyperbolic, conic, NuBot's).  Steps:

1. a grid over the shape s = b rho_rim (how fast the range grows towards the
   rim) and the range at half the rim radius; for each model the heading
   modulo 90 degrees comes from the mapped lines' directions and every
   position on a grid over the field is scored by the compiled chamfer
   score (catamap.calibrate.pose_search) with a bounded cost
   (:func:`coarse_search`);
2. the best few (model, pose), twins under the field's symmetry left out,
   refined by least squares on the tabled line distance (:func:`refine`);
3. each refined model judged both ways (:func:`judge`): its cost (are the
   pixels on lines?) and its recall (are the lines in view on pixels?).  The
   cost alone rewards a map shrunk until every pixel lies near some line
   (NuBot's lab frame with the surroundings' ridges in view); such a map
   predicts lines where the image shows none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from catamap.calibrate.pose_search import chamfer_scores, field_table, symmetric_poses
from catamap.calibrate.verdict import RECALL_PX
from catamap.detect.lines import LinePixels
from catamap.synth.field import Field, field_from_robot, robot_from_field

# the coarse grid: shape s = b * rho_rim and the range (mm) at half the rim radius
SHAPES = np.linspace(1.0, 1.5, 5)
HALF_RANGES_MM = np.geomspace(250.0, 3500.0, 14)
# the bounded cost's scale: a fraction of each point's mapped range (so that
# no model wins by shrinking the points into a blob), at least a floor (mm)
_COARSE_FRACTION, _FLOOR_MM = 0.12, 60.0
_STEP_MM = 500.0          # the position grid
REFINE_FRACTIONS = (0.06, 0.03)
_HEADING_OFFSETS = np.radians([0.0])
# the recall over image radii this share of the rim's (a line point counts
# as seen with a line pixel within verdict.RECALL_PX)
RECALL_RHO = (0.1, 0.85)
# line pixels mapped for the coarse recall, and the field's line centres' spacing there (mm)
RECALL_POINTS = 1500
COARSE_RECALL_STEP_MM = 100.0


@dataclass
class RadialCandidate:
    """A radial model r = a tan(b rho (1 + e (rho / rho_rim)^2)) about (cu, cv)
    and a pose, with its cost (mean bounded cost per pixel, 0..1).  The
    coarse search keeps e = 0; the refinement frees it (the tan form alone
    is some 5 % off a hyperbolic mirror's mapping)."""

    cu: float
    cv: float
    a_mm: float
    b_per_px: float
    pose: tuple
    cost: float
    e: float = 0.0
    rim_px: float = 1.0
    # share of the field's lines in view that have a line pixel near (NaN: not judged)
    recall: float = math.nan

    @property
    def score(self) -> float:
        """cost + (1 - recall): lower is better (the cost alone when not judged)."""
        return self.cost + (0.0 if math.isnan(self.recall) else 1.0 - self.recall)

    def range_mm(self, rho_px: np.ndarray) -> np.ndarray:
        """Ground range (mm) at image radii ``rho_px``."""
        return radial_range(rho_px, self.a_mm, self.b_per_px, self.e, self.rim_px)

    def pixel(self, x: np.ndarray, y: np.ndarray, flip: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image (u, v) px of robot-frame points (x, y) mm, and whether each
        lies within :data:`RECALL_RHO` of the rim radius (the inverse of
        :meth:`ground`, by a table of the monotonic range)."""
        rho_t = np.linspace(0.0, RECALL_RHO[1], 256) * self.rim_px
        r_t = self.range_mm(rho_t)
        r = np.hypot(x, y)
        ok = (r > self.range_mm(RECALL_RHO[0] * self.rim_px)) & (r < r_t[-1]) & bool(np.all(np.diff(r_t) > 0))
        s = np.where(r > 0, np.interp(r, r_t, rho_t) / np.maximum(r, 1e-9), 0.0)
        return self.cu + (-y if flip else y) * s, self.cv - x * s, ok

    def ground(self, u: np.ndarray, v: np.ndarray, flip: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame (x, y) mm of pixels (image up = front, image right =
        left unless ``flip``)."""
        return radial_ground(u, v, self.cu, self.cv, self.a_mm, self.b_per_px, flip, self.e, self.rim_px)


def radial_range(rho, a_mm, b_per_px, e=0.0, rim_px=1.0) -> np.ndarray:
    """r = a tan(b rho (1 + e (rho / rim_px)^2)) mm, the angle clipped at 1.5 rad."""
    rho = np.asarray(rho, float)
    return a_mm * np.tan(np.clip(b_per_px * rho * (1.0 + e * (rho / rim_px) ** 2), 0.0, 1.5))


def radial_ground(u, v, cu, cv, a_mm, b_per_px, flip=False, e=0.0, rim_px=1.0) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame (x, y) mm of pixels (u, v) under the radial model about
    (cu, cv) px (:func:`radial_range`); any shape."""
    du = np.asarray(u, float) - cu
    dv = np.asarray(v, float) - cv
    rho = np.hypot(du, dv)
    r = radial_range(rho, a_mm, b_per_px, e, rim_px)
    s = np.where(rho > 0, r / np.where(rho > 0, rho, 1.0), 0.0)
    return -dv * s, (-du if flip else du) * s


def _heading90(ang: np.ndarray) -> float:
    """The robot heading modulo 90 degrees (rad, [0, pi/2)) from mapped line
    directions ``ang`` (robot frame, rad): field lines are axis-parallel."""
    nb = 180
    idx = (np.floor(((4 * ang) % (2 * np.pi)) / (2 * np.pi) * nb)).astype(int) % nb
    hist = np.bincount(idx, minlength=nb).astype(float)
    k = np.exp(-0.5 * (np.arange(-8, 9) / 2.0) ** 2)
    hs = np.convolve(np.r_[hist[-8:], hist, hist[:8]], k, mode="same")[8:-8]
    a4 = (int(np.argmax(hs)) + 0.5) / nb * 2 * np.pi
    z = np.exp(4j * ang) * np.exp(-1j * a4)
    near = np.abs(np.angle(z)) < 0.5
    if near.sum() > 5:
        a4 += float(np.angle(np.mean(z[near])))
    return float((-(a4 / 4.0)) % (np.pi / 2))


def cost_scale_mm(x: np.ndarray, y: np.ndarray, fraction: float) -> np.ndarray:
    """(N,) the bounded cost's scale (mm) of points at robot-frame (x, y) mm."""
    return np.maximum(fraction * np.hypot(x, y), _FLOOR_MM)


def _score_model(u, v, tu, tv, cu, cv, a, b, flip, field, table, Xs, Ys):
    """Best (cost, pose) of one radial model over the position grid and the
    headings the lines' directions allow."""
    x, y = radial_ground(u, v, cu, cv, a, b, flip)
    x0, y0 = radial_ground(u - tu, v - tv, cu, cv, a, b, flip)
    x1, y1 = radial_ground(u + tu, v + tv, cu, cv, a, b, flip)
    near = np.hypot(x, y) < 4000.0
    h90 = _heading90(np.arctan2(y1 - y0, x1 - x0)[near] if near.sum() > 10 else np.arctan2(y1 - y0, x1 - x0))
    hs = np.array([h90 + k * np.pi / 2 + d for k in range(4) for d in _HEADING_OFFSETS])
    out = np.empty(Xs.size * Ys.size * hs.size)
    c2 = cost_scale_mm(x, y, _COARSE_FRACTION) ** 2
    chamfer_scores(x, y, np.ones_like(x), c2, Xs, Ys, hs, table.x0, table.y0, table.cell_mm, table.table, out)
    return out, hs


def coarse_search(lines: LinePixels, centre_px: tuple, rim_radius_px: float, field: Field, flip: bool = False,
                  n_points: int = 100, top: int = 4, seed: int = 0,
                  mask: np.ndarray | None = None) -> list[RadialCandidate]:
    """Grid search of the radial model and the pose (step 1 of the module
    docstring).

    Parameters
    ----------
    lines : LinePixels
        The frame's line pixels (those within 0.85 of the rim radius of
        ``centre_px`` are used, at most ``n_points`` of them).
    centre_px : (u, v) px, the lens axis's image
    rim_radius_px : the rim's image radius px (sets the grid's shapes)
    field : the field model
    flip : the camera delivers the image mirror-flipped
    top : how many candidates to return
    mask : (H, W) usable-pixel mask, optional: the lines in view for the recall

    Returns
    -------
    list of RadialCandidate, best score first (cost and coarse recall,
    :func:`coarse_recall`): distinct models or poses, the
    field's symmetric twin of a pose already kept left out.  Empty with
    fewer than 20 usable pixels.
    """
    cu, cv = float(centre_px[0]), float(centre_px[1])
    rho = np.hypot(lines.u_px - cu, lines.v_px - cv)
    ok = ok0 = np.nonzero((rho < 0.85 * rim_radius_px) & (rho > 0.05 * rim_radius_px))[0]
    if ok.size < 20:
        return []
    rng = np.random.default_rng(seed)
    if ok.size > n_points:
        ok = np.sort(rng.choice(ok, n_points, replace=False))
    u, v = lines.u_px[ok], lines.v_px[ok]
    # half a pixel along the line either side, for its mapped direction
    tu, tv = -0.75 * lines.normal[ok, 1], 0.75 * lines.normal[ok, 0]
    table = field_table(field, 40.0)
    hx, hy = 0.5 * field.length_mm, 0.5 * field.width_mm
    Xs = np.arange(-hx, hx + 1e-9, _STEP_MM)
    Ys = np.arange(-hy, hy + 1e-9, _STEP_MM)
    rec = lines.subset(np.sort(rng.choice(ok0, min(ok0.size, RECALL_POINTS), replace=False)))
    points = field.sample_centre_points(COARSE_RECALL_STEP_MM)
    found = []
    for s in SHAPES:
        b = s / rim_radius_px
        for rh in HALF_RANGES_MM:
            a = rh / math.tan(0.5 * s)
            out, hs = _score_model(u, v, tu, tv, cu, cv, a, b, flip, field, table, Xs, Ys)
            tree = None     # the model's mapped line pixels, for its poses' recalls
            for k in np.argsort(out)[:3]:
                ih, ij = k % hs.size, k // hs.size
                pose = (float(Xs[ij // Ys.size]), float(Ys[ij % Ys.size]), float(hs[ih]))
                c = RadialCandidate(cu, cv, a, b, pose, float(out[k]) / u.size, 0.0, rim_radius_px)
                if tree is None:
                    tree = cKDTree(np.column_stack(c.ground(rec.u_px, rec.v_px, flip)))
                c.recall = coarse_recall(c, points, tree, mask, flip)
                found.append(c)
    found.sort(key=lambda c: c.score)
    return distinct(found, field, top)


def _in_view(u: np.ndarray, v: np.ndarray, ok: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """``ok`` and, with a mask, the mask at the pixels (u, v) rounded."""
    if mask is None:
        return ok
    m = np.asarray(mask) > 0
    vi = np.clip(np.rint(v).astype(int), 0, m.shape[0] - 1)
    return ok & m[vi, np.clip(np.rint(u).astype(int), 0, m.shape[1] - 1)]


def coarse_recall(cand: RadialCandidate, points_mm: np.ndarray, tree: cKDTree, mask: np.ndarray | None,
                  flip: bool = False) -> float:
    """The recall at a coarse pose, on the ground: the share of the field's
    line centres ``points_mm`` (N, 2) in view (:meth:`RadialCandidate.pixel`,
    inside ``mask``) with a mapped line pixel (``tree``: a cKDTree of the
    line pixels' robot-frame (x, y) under the candidate's model) within the
    coarse cost's scale (:func:`cost_scale_mm`), which the coarse pose's
    error stays inside; 0 when none is in view."""
    x, y = robot_from_field(cand.pose, points_mm[:, 0], points_mm[:, 1])
    u, v, ok = cand.pixel(x, y, flip=flip)
    ok = _in_view(u, v, ok, mask)
    if not ok.any() or tree.n == 0:
        return 0.0
    d, _ = tree.query(np.c_[x[ok], y[ok]])
    return float(np.mean(d < cost_scale_mm(x[ok], y[ok], _COARSE_FRACTION)))


def _same(p: RadialCandidate, q: RadialCandidate, field: Field) -> bool:
    """Whether two candidates are the same model and pose (or the pose's
    symmetric twin): within 10 % in range at the rim's half, 0.6 m and 12 degrees."""
    rp, rq = p.range_mm(0.5 * p.rim_px), q.range_mm(0.5 * q.rim_px)
    if abs(math.log(max(rp, 1e-3) / max(rq, 1e-3))) > 0.1:
        return False
    for pose in [q.pose] + _twins(q.pose, field):
        if (math.hypot(p.pose[0] - pose[0], p.pose[1] - pose[1]) < 600.0 and
                abs(math.remainder(p.pose[2] - pose[2], 2 * math.pi)) < math.radians(12)):
            return True
    return False


def _twins(pose: tuple, field: Field) -> list[tuple]:
    """symmetric_poses(pose, field), the field's symmetry checked once per field object."""
    cache = field.__dict__.setdefault("_half_turn_symmetric", [])
    if not cache:
        cache.append(bool(symmetric_poses((0.0, 0.0, 0.0), field)))
    X, Y, h = pose
    return [(-X, -Y, math.remainder(h + math.pi, 2 * math.pi))] if cache[0] else []


def distinct(cands: list[RadialCandidate], field: Field, top: int) -> list[RadialCandidate]:
    """The best ``top`` of ``cands`` (sorted by cost) with no two the same
    (:func:`_same`, symmetric twins included)."""
    out: list[RadialCandidate] = []
    for c in cands:
        if not any(_same(c, q, field) for q in out):
            out.append(c)
        if len(out) >= top:
            break
    return out


def refine(cand: RadialCandidate, lines: LinePixels, rim_radius_px: float, field: Field, flip: bool = False,
           n_points: int = 600, seed: int = 1) -> RadialCandidate:
    """The radial model, its centre and the pose refined by least squares on
    the line distance (the field's 25 mm table; bounded cost at 6 % then 3 % of each point's range) of up to
    ``n_points`` pixels within 0.9 of the rim radius.  Returns a new
    candidate whose cost is the mean bounded cost at 3 % (0..1)."""
    rho = np.hypot(lines.u_px - cand.cu, lines.v_px - cand.cv)
    ok = np.nonzero((rho < 0.9 * rim_radius_px) & (rho > 0.05 * rim_radius_px))[0]
    rng = np.random.default_rng(seed)
    if ok.size > n_points:
        ok = np.sort(rng.choice(ok, n_points, replace=False))
    u, v = lines.u_px[ok], lines.v_px[ok]
    b_hi = 1.5 / (0.9 * rim_radius_px)
    table = field_table(field, 25.0)

    def unpack(z):
        return (cand.cu + z[0], cand.cv + z[1], cand.a_mm * math.exp(z[2]), min(cand.b_per_px * math.exp(z[3]), b_hi),
                (cand.pose[0] + 1000 * z[4], cand.pose[1] + 1000 * z[5], cand.pose[2] + z[6]), cand.e + z[7])

    def fun(z, frac):
        cu, cv, a, b, pose, e = unpack(z)
        x, y = radial_ground(u, v, cu, cv, a, b, flip, e, rim_radius_px)
        X, Y = field_from_robot(pose, x, y)
        fin = np.isfinite(X) & np.isfinite(Y)
        d = np.where(fin, table.distance(np.where(fin, X, 0.0), np.where(fin, Y, 0.0)), 1e5)
        c = cost_scale_mm(x, y, frac)
        return np.r_[d / np.sqrt(c * c + d * d), z[:2] / 20.0]

    z = np.zeros(8)
    lo = [-30, -30, -0.4, -0.3, -2, -2, -0.5, -0.25]
    hi = [30, 30, 0.4, 0.3, 2, 2, 0.5, 0.25]
    for frac, free_e in zip(REFINE_FRACTIONS, (False, True)):
        # the shape term only once the model is near (it trades off against a and b)
        hi[7], lo[7] = (0.25, -0.25) if free_e else (z[7] + 1e-9, z[7] - 1e-9)
        z = least_squares(fun, np.clip(z, lo, hi), args=(frac,), bounds=(lo, hi),
                          x_scale=[2, 2, 0.05, 0.05, 0.1, 0.1, 0.02, 0.02], diff_step=1e-4, max_nfev=60).x
    cu, cv, a, b, pose, e = unpack(z)
    r = fun(z, REFINE_FRACTIONS[-1])[:-2]
    return RadialCandidate(cu, cv, a, b, pose, float(np.mean(r * r)), e, rim_radius_px)


def line_recall(cand: RadialCandidate, field: Field, tree: cKDTree, mask: np.ndarray | None, flip: bool = False,
                step_mm: float = 50.0) -> tuple[float, int]:
    """The share of the field's line centres (every ``step_mm``) that the
    candidate puts in view (:data:`RECALL_RHO`, inside ``mask``) with a line
    pixel within :data:`RECALL_PX` (``tree``: a cKDTree of the line pixels'
    (u, v)), and how many were in view; (0, 0) when none is."""
    P = field.sample_centre_points(step_mm)
    u, v, ok = cand.pixel(*robot_from_field(cand.pose, P[:, 0], P[:, 1]), flip=flip)
    ok = _in_view(u, v, ok, mask)
    if not ok.any():
        return 0.0, 0
    d, _ = tree.query(np.c_[u[ok], v[ok]], distance_upper_bound=RECALL_PX + 1.0)
    return float(np.mean(d < RECALL_PX)), int(ok.sum())


def judge(cands: list[RadialCandidate], lines: LinePixels, field: Field, mask: np.ndarray | None,
          flip: bool = False) -> list[RadialCandidate]:
    """The candidates with their :attr:`RadialCandidate.recall` set (step 3
    of the module docstring), best :attr:`RadialCandidate.score` first."""
    tree = cKDTree(np.c_[lines.u_px, lines.v_px])
    for c in cands:
        c.recall = line_recall(c, field, tree, mask, flip)[0]
    return sorted(cands, key=lambda c: c.score)
