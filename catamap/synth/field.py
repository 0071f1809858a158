"""Field models: the lines, marks and goals of a soccer field, as data.

A field is read from a small YAML file (built-ins in ``catamap/data/fields``:
``msl2023``, ``msl2008``, ``lab6x4``, ``cambada-lab``).  Everything is kept as
line CENTRE-lines in the field frame: origin at the field centre, x along the
length, y to the left, z up, mm.  FIELD.md gives dimensions to the OUTER edge
of the lines, so rectangles and circles given by their outer edge are inset
by half a line width when loaded.

File format (``field: 1``; every key is checked, errors name file and key)::

    field: 1                       # format version
    name: msl2023
    length_mm: 22000               # outer edge to outer edge, lines included
    width_mm: 14000
    line_width_mm: 125
    border_mm: 1500                # green carpet outside the outer line edge
    rectangles:                    # closed outlines, OUTER edge of the line
      - {center_mm: [0, 0], outer_size_mm: [22000, 14000]}
    segments:                      # straight centre-lines
      - {from_mm: [0, -6937.5], to_mm: [0, 6937.5]}
    circles:                       # full circles, OUTER edge radius
      - {center_mm: [0, 0], outer_radius_mm: 2000}
    arcs:                          # centre-line radius, counter-clockwise
      - {center_mm: [-10937.5, -6937.5], radius_mm: 750, from_deg: 0, to_deg: 90}
    marks:                         # filled discs (not lines)
      - {center_mm: [0, 0], diameter_mm: 150}
    goals:
      - {x_mm: 10937.5, y_mm: 0, width_mm: 2400, height_mm: 1000,
         depth_mm: 600, direction: 1, post_mm: 125}

Every list is optional.  Goals: ``x_mm`` is the goal line's centre x,
``width_mm`` the inner width between the posts, ``direction`` +1 when the goal
extends to +x (behind the +x goal line), ``post_mm`` the post thickness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from catamap.synth.documents import parse_yaml
from catamap.util.fileio import InputError, read_builtin_or_path
from catamap.util.jit import jit, pjit, prange
from catamap.util.limits import MAX_FIELD_ITEMS, MAX_FIELD_SIDE_MM
from catamap.util.validate import Spec, check_value

FORMAT_VERSION = 1
BUILTIN_FIELDS = ("msl2023", "msl2008", "lab6x4", "cambada-lab")


class FieldError(InputError):
    """A field file is invalid; the message names the file and key."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key = source, key
        super().__init__(f"{source}: {key}: {message}")


@dataclass
class Field:
    """A field as centre-lines, marks and goals (field frame, mm).

    Attributes
    ----------
    segments : (N, 4) float64, [x0, y0, x1, y1] line centre-lines
    arcs : (M, 5) float64, [cx, cy, radius, a0_rad, a1_rad] centre-lines,
        counter-clockwise from a0 to a1 (a full circle is 0 .. 2 pi)
    marks : (K, 3) float64, [cx, cy, radius] filled discs
    goals : list of dict, keys x_mm, y_mm, width_mm, height_mm, depth_mm,
        direction, post_mm
    """

    name: str
    length_mm: float
    width_mm: float
    line_width_mm: float
    border_mm: float
    segments: np.ndarray = dc_field(default_factory=lambda: np.zeros((0, 4)))
    arcs: np.ndarray = dc_field(default_factory=lambda: np.zeros((0, 5)))
    marks: np.ndarray = dc_field(default_factory=lambda: np.zeros((0, 3)))
    goals: list = dc_field(default_factory=list)
    source: str = "<memory>"

    # -- geometry ------------------------------------------------------
    def sample_centre_points(self, step_mm: float = 50.0) -> np.ndarray:
        """Points along every line centre-line, about ``step_mm`` apart
        (ends included).  Marks are not lines and are left out.

        Returns
        -------
        (N, 2) float64, field frame mm.
        """
        out = []
        for x0, y0, x1, y1 in self.segments:
            n = max(1, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / step_mm)))
            t = np.linspace(0.0, 1.0, n + 1)
            out.append(np.c_[x0 + t * (x1 - x0), y0 + t * (y1 - y0)])
        for cx, cy, r, a0, a1 in self.arcs:
            span = a1 - a0
            n = max(1, int(math.ceil(abs(span) * r / step_mm)))
            full = abs(abs(span) - 2 * math.pi) < 1e-9
            a = np.linspace(a0, a1, n + 1)[:-1] if full else np.linspace(a0, a1, n + 1)
            out.append(np.c_[cx + r * np.cos(a), cy + r * np.sin(a)])
        return np.concatenate(out) if out else np.zeros((0, 2))

    def distance_to_lines(self, x_mm: ArrayLike, y_mm: ArrayLike) -> np.ndarray:
        """Exact distance (mm) from points to the nearest line centre-line.

        Parameters
        ----------
        x_mm, y_mm : array_like, field frame, broadcast together (any shape)

        Returns
        -------
        ndarray of float64, the broadcast shape (inf for a field without lines).
        """
        x, y = np.broadcast_arrays(np.asarray(x_mm, np.float64), np.asarray(y_mm, np.float64))
        shape = x.shape
        xf = np.ascontiguousarray(x).ravel()
        yf = np.ascontiguousarray(y).ravel()
        out = np.empty(xf.size)
        seg = np.ascontiguousarray(self.segments, np.float64)
        arcs = np.ascontiguousarray(self.arcs, np.float64)
        x0, y0, cell, cand = self._candidates()
        _distance_cand_kernel(xf, yf, seg, arcs, x0, y0, cell, cand, out)
        return out.reshape(shape)

    def _candidates(self, cell_mm: float = 250.0, margin_mm: float = 3000.0):
        """Per cell of a grid over the field (plus ``margin_mm``), the lines
        that can be nearest to some point of the cell: those whose distance
        from the cell's centre minus its half diagonal is at most the least
        distance plus the half diagonal.  Built once per field; points off
        the grid are compared with every line."""
        cache = self.__dict__.get("_candidate_grid")
        if cache is not None:
            return cache
        hx = 0.5 * self.length_mm + margin_mm
        hy = 0.5 * self.width_mm + margin_mm
        nx, ny = int(math.ceil(2 * hx / cell_mm)), int(math.ceil(2 * hy / cell_mm))
        xc = -hx + (np.arange(nx) + 0.5) * cell_mm
        yc = -hy + (np.arange(ny) + 0.5) * cell_mm
        X, Y = np.meshgrid(xc, yc)
        seg = np.ascontiguousarray(self.segments, np.float64)
        arcs = np.ascontiguousarray(self.arcs, np.float64)
        n = seg.shape[0] + arcs.shape[0]
        d = np.empty((n, X.size))
        _element_distances(X.ravel(), Y.ravel(), seg, arcs, d)
        half = cell_mm * math.sqrt(0.5)
        keep = d - half <= d.min(axis=0, initial=np.inf)[None, :] + half
        k = max(1, int(keep.sum(axis=0).max()))
        cand = np.full((X.size, k), -1, np.int64)
        for j in range(X.size):
            idx = np.flatnonzero(keep[:, j])
            cand[j, :idx.size] = idx
        cache = (-hx, -hy, float(cell_mm), cand.reshape(ny, nx, k))
        self.__dict__["_candidate_grid"] = cache
        return cache

    def covered(self, x_mm: ArrayLike, y_mm: ArrayLike) -> np.ndarray:
        """Whether field points lie on paint: within half a line width of a
        line centre-line, or inside a mark (bool, the broadcast shape).
        Same geometry as :meth:`distance_to_lines`, with bounding-box culling
        (for rendering millions of samples)."""
        x, y = np.broadcast_arrays(np.asarray(x_mm, np.float64), np.asarray(y_mm, np.float64))
        out = np.empty(x.size, np.bool_)
        _covered_kernel(np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(),
                        np.ascontiguousarray(self.segments, np.float64),
                        np.ascontiguousarray(self.arcs, np.float64),
                        np.ascontiguousarray(self.marks, np.float64), 0.5 * self.line_width_mm, out)
        return out.reshape(x.shape)

    def distance_to_marks(self, x_mm: ArrayLike, y_mm: ArrayLike) -> np.ndarray:
        """Signed distance (mm) to the nearest mark's edge (negative inside)."""
        x = np.asarray(x_mm, np.float64)
        y = np.asarray(y_mm, np.float64)
        d = np.full(np.broadcast(x, y).shape, np.inf)
        for cx, cy, r in self.marks:
            d = np.minimum(d, np.hypot(x - cx, y - cy) - r)
        return d

    def distance_table(self, cell_mm: float = 20.0, margin_mm: float = 2000.0) -> DistanceTable:
        """A precomputed grid of :meth:`distance_to_lines` over the field plus
        ``margin_mm`` on every side, for fast bilinear look-ups in fits."""
        hx = 0.5 * self.length_mm + margin_mm
        hy = 0.5 * self.width_mm + margin_mm
        xs = np.arange(-hx, hx + cell_mm, cell_mm)
        ys = np.arange(-hy, hy + cell_mm, cell_mm)
        X, Y = np.meshgrid(xs, ys)
        return DistanceTable(x0=float(xs[0]), y0=float(ys[0]), cell_mm=float(cell_mm),
                             table=self.distance_to_lines(X, Y))

    def outer_half_extent(self) -> tuple[float, float]:
        """Half length and half width of the carpet (field plus border), mm."""
        return 0.5 * self.length_mm + self.border_mm, 0.5 * self.width_mm + self.border_mm


@dataclass
class DistanceTable:
    """Distances to the lines on a regular grid: ``table[j, i]`` at
    (x0 + i cell, y0 + j cell), mm."""

    x0: float
    y0: float
    cell_mm: float
    table: np.ndarray

    def lookup(self, x_mm: ArrayLike, y_mm: ArrayLike) -> np.ndarray:
        """Bilinear distance and its gradient at field points.

        Points outside the grid are clamped to its edge (the gradient there
        is that of the edge cell).

        Returns
        -------
        d, dd_dx, dd_dy : ndarrays of the broadcast shape (mm, mm/mm)
        """
        x = np.asarray(x_mm, np.float64)
        y = np.asarray(y_mm, np.float64)
        ny, nx = self.table.shape
        fx = np.clip((x - self.x0) / self.cell_mm, 0.0, nx - 1.0)
        fy = np.clip((y - self.y0) / self.cell_mm, 0.0, ny - 1.0)
        i = np.minimum(fx.astype(np.int64), nx - 2)
        j = np.minimum(fy.astype(np.int64), ny - 2)
        tx = fx - i
        ty = fy - j
        t = self.table
        d00, d10, d01, d11 = t[j, i], t[j, i + 1], t[j + 1, i], t[j + 1, i + 1]
        a = d00 + (d10 - d00) * tx
        b = d01 + (d11 - d01) * tx
        d = a + (b - a) * ty
        ddx = ((d10 - d00) * (1 - ty) + (d11 - d01) * ty) / self.cell_mm
        ddy = (b - a) / self.cell_mm
        return d, ddx, ddy

    def distance(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """The bilinear distance of :meth:`lookup` alone, for finite (N,)
        float64 points (a compiled loop: the fits look up thousands of points
        per evaluation)."""
        x = np.ascontiguousarray(x_mm, np.float64)
        y = np.ascontiguousarray(y_mm, np.float64)
        out = np.empty(x.shape)
        _table_distance_kernel(x.ravel(), y.ravel(), self.table, self.x0, self.y0, self.cell_mm, out.ravel())
        return out


@jit
def _table_distance_kernel(x, y, t, x0, y0, cell, out):
    """out[k]: DistanceTable.lookup's bilinear distance at (x[k], y[k])."""
    ny, nx = t.shape
    for k in range(x.size):
        fx = min(max((x[k] - x0) / cell, 0.0), nx - 1.0)
        fy = min(max((y[k] - y0) / cell, 0.0), ny - 1.0)
        i = min(int(fx), nx - 2)
        j = min(int(fy), ny - 2)
        tx, ty = fx - i, fy - j
        d00, d10, d01, d11 = t[j, i], t[j, i + 1], t[j + 1, i], t[j + 1, i + 1]
        a = d00 + (d10 - d00) * tx
        b = d01 + (d11 - d01) * tx
        out[k] = a + (b - a) * ty


@jit(inline="always", fastmath=False)
def _element_distance(px, py, seg, arcs, k):
    """Distance from (px, py) to line k: a segment for k < len(seg), else arc
    k - len(seg)."""
    if k < seg.shape[0]:
        ax, ay, bx, by = seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3]
        ex, ey = bx - ax, by - ay
        l2 = ex * ex + ey * ey
        t = 0.0
        if l2 > 0.0:
            t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / l2))
        dx, dy = px - ax - t * ex, py - ay - t * ey
        return math.sqrt(dx * dx + dy * dy)
    k -= seg.shape[0]
    two_pi = 2.0 * math.pi
    cx, cy, r, a0, a1 = arcs[k, 0], arcs[k, 1], arcs[k, 2], arcs[k, 3], arcs[k, 4]
    dx, dy = px - cx, py - cy
    span = a1 - a0
    if span >= two_pi - 1e-12 or (math.atan2(dy, dx) - a0) % two_pi <= span:
        return abs(math.sqrt(dx * dx + dy * dy) - r)
    e0x, e0y = cx + r * math.cos(a0) - px, cy + r * math.sin(a0) - py
    e1x, e1y = cx + r * math.cos(a1) - px, cy + r * math.sin(a1) - py
    return min(math.sqrt(e0x * e0x + e0y * e0y), math.sqrt(e1x * e1x + e1y * e1y))


@pjit
def _element_distances(x, y, seg, arcs, out):
    for i in prange(x.size):
        for k in range(out.shape[0]):
            out[k, i] = _element_distance(x[i], y[i], seg, arcs, k)


@pjit
def _distance_cand_kernel(x, y, seg, arcs, x0, y0, cell, cand, out):
    ny, nx, kmax = cand.shape
    n = seg.shape[0] + arcs.shape[0]
    for i in prange(x.size):
        px, py = x[i], y[i]
        best = np.inf
        if not (math.isfinite(px) and math.isfinite(py)):
            out[i] = np.inf   # as the plain search gives
            continue
        fi = (px - x0) / cell
        fj = (py - y0) / cell
        if 0.0 <= fi < nx and 0.0 <= fj < ny:
            ci, cj = int(fi), int(fj)
            for m in range(kmax):
                k = cand[cj, ci, m]
                if k < 0:
                    break
                d = _element_distance(px, py, seg, arcs, k)
                if d < best:
                    best = d
        else:
            for k in range(n):
                d = _element_distance(px, py, seg, arcs, k)
                if d < best:
                    best = d
        out[i] = best


@pjit
def _distance_kernel(x, y, seg, arcs, out):
    """The plain search over every line (the candidate grid's reference)."""
    n = seg.shape[0] + arcs.shape[0]
    for i in prange(x.size):
        best = np.inf
        for k in range(n):
            d = _element_distance(x[i], y[i], seg, arcs, k)
            if d < best:
                best = d
        out[i] = best


@pjit
def _covered_kernel(x, y, seg, arcs, marks, hw, out):
    nseg = seg.shape[0]
    for i in prange(x.size):
        px, py = x[i], y[i]
        hit = False
        for k in range(nseg):
            ax, ay, bx, by = seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3]
            if px < min(ax, bx) - hw or px > max(ax, bx) + hw or py < min(ay, by) - hw or py > max(ay, by) + hw:
                continue
            if _element_distance(px, py, seg, arcs, k) <= hw:
                hit = True
                break
        if not hit:
            for k in range(arcs.shape[0]):
                r = arcs[k, 2]
                if abs(px - arcs[k, 0]) > r + hw or abs(py - arcs[k, 1]) > r + hw:
                    continue
                if _element_distance(px, py, seg, arcs, nseg + k) <= hw:
                    hit = True
                    break
        if not hit:
            for k in range(marks.shape[0]):
                dx, dy = px - marks[k, 0], py - marks[k, 1]
                if dx * dx + dy * dy <= marks[k, 2] * marks[k, 2]:
                    hit = True
                    break
        out[i] = hit


# ---------------------------------------------------------------------------
# Poses
# ---------------------------------------------------------------------------

def field_from_robot(pose: tuple[float, float, float], x_mm: ArrayLike,
                     y_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame points -> field frame.

    Parameters
    ----------
    pose : (x_mm, y_mm, heading_rad), the robot in the field frame
        (heading 0 faces +x, counter-clockwise positive)
    x_mm, y_mm : array_like, robot frame

    Returns
    -------
    X_mm, Y_mm : ndarrays, field frame
    """
    px, py, h = (float(p) for p in pose)
    return field_from_robot_placed(px, py, math.cos(h), math.sin(h), np.asarray(x_mm, np.float64),
                                   np.asarray(y_mm, np.float64))


def field_from_robot_placed(px: ArrayLike, py: ArrayLike, cos_h: ArrayLike, sin_h: ArrayLike,
                            x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`field_from_robot` with the pose given as its position and its
    heading's cosine and sine, each a float or an array that broadcasts
    against the points (several poses at once, one per row)."""
    return px + cos_h * x_mm - sin_h * y_mm, py + sin_h * x_mm + cos_h * y_mm


def robot_from_field(pose: tuple[float, float, float], X_mm: ArrayLike,
                     Y_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Field-frame points -> robot frame (the inverse of :func:`field_from_robot`)."""
    px, py, h = (float(p) for p in pose)
    c, s = math.cos(h), math.sin(h)
    dx = np.asarray(X_mm, np.float64) - px
    dy = np.asarray(Y_mm, np.float64) - py
    return c * dx + s * dy, -s * dx + c * dy


# ---------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------

_TOP_KEYS = {"field", "name", "length_mm", "width_mm", "line_width_mm", "border_mm",
             "rectangles", "segments", "circles", "arcs", "marks", "goals"}
_ITEM_KEYS = {
    "rectangles": {"center_mm": "pair", "outer_size_mm": "pair"},
    "segments": {"from_mm": "pair", "to_mm": "pair"},
    "circles": {"center_mm": "pair", "outer_radius_mm": "pos"},
    "arcs": {"center_mm": "pair", "radius_mm": "pos", "from_deg": "num", "to_deg": "num"},
    "marks": {"center_mm": "pair", "diameter_mm": "pos"},
    "goals": {"x_mm": "num", "y_mm": "num", "width_mm": "pos", "height_mm": "pos",
              "depth_mm": "pos", "direction": "dir", "post_mm": "pos"},
}


_NUMBER = Spec("finite")
_POSITIVE = Spec("finite", lo=0, lo_inclusive=False)


def _num(source, key, v, positive=False):
    return check_value(source, key, v, _POSITIVE if positive else _NUMBER, FieldError)


def _value(source, key, v, kind):
    if kind == "pair":
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise FieldError(source, key, f"expected a list of 2 numbers [x, y] in mm, got {v!r}")
        return tuple(_num(source, f"{key}[{i}]", a) for i, a in enumerate(v))
    if kind == "dir":
        if v not in (1, -1) or isinstance(v, bool):
            raise FieldError(source, key, f"expected +1 (goal extends to +x) or -1, got {v!r}")
        return int(v)
    return _num(source, key, v, positive=(kind == "pos"))


def field_from_dict(doc: dict, source: str = "<memory>") -> Field:
    """Validate a parsed field document and build a :class:`Field`."""
    if not isinstance(doc, dict):
        raise FieldError(source, "<document>", "expected a YAML mapping at the top level")
    if doc.get("field") != FORMAT_VERSION or isinstance(doc.get("field"), bool):
        raise FieldError(source, "field", f"expected 'field: {FORMAT_VERSION}' (the format version), "
                                          f"got {doc.get('field')!r}")
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise FieldError(source, unknown[0], f"unknown key; expected one of {', '.join(sorted(_TOP_KEYS))}")
    for k in ("length_mm", "width_mm", "line_width_mm"):
        if k not in doc:
            raise FieldError(source, k, "missing key")
    L = _num(source, "length_mm", doc["length_mm"], True)
    Wd = _num(source, "width_mm", doc["width_mm"], True)
    lw = _num(source, "line_width_mm", doc["line_width_mm"], True)
    border = _num(source, "border_mm", doc.get("border_mm", 1000.0))
    if border < 0:
        raise FieldError(source, "border_mm", f"expected a value >= 0, got {border!r}")
    for k, v in (("length_mm", L), ("width_mm", Wd), ("line_width_mm", lw), ("border_mm", border)):
        if v > MAX_FIELD_SIDE_MM:
            raise FieldError(source, k, f"expected a value <= {MAX_FIELD_SIDE_MM}, got {doc[k]!r}")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise FieldError(source, "name", f"expected a string, got {name!r}")
    items = {}
    for group, spec in _ITEM_KEYS.items():
        lst = doc.get(group, []) or []
        if not isinstance(lst, list):
            raise FieldError(source, group, f"expected a list of mappings, got {lst!r}")
        if len(lst) > MAX_FIELD_ITEMS:
            raise FieldError(source, group, f"expected at most {MAX_FIELD_ITEMS} items, got {len(lst)}")
        parsed = []
        for n, it in enumerate(lst):
            key = f"{group}[{n}]"
            if not isinstance(it, dict):
                raise FieldError(source, key, f"expected a mapping with keys {', '.join(spec)}, got {it!r}")
            bad = sorted(set(it) - set(spec))
            if bad:
                raise FieldError(source, f"{key}.{bad[0]}", f"unknown key; expected one of {', '.join(spec)}")
            miss = [k for k in spec if k not in it]
            if miss:
                raise FieldError(source, f"{key}.{miss[0]}", "missing key")
            parsed.append({k: _value(source, f"{key}.{k}", it[k], kind) for k, kind in spec.items()})
        items[group] = parsed
    h = 0.5 * lw
    segs, arcs = [], []
    for n, r in enumerate(items["rectangles"]):
        (cx, cy), (sx, sy) = r["center_mm"], r["outer_size_mm"]
        if sx <= lw or sy <= lw:
            raise FieldError(source, f"rectangles[{n}].outer_size_mm",
                             f"expected both sides > the line width {lw} mm, got {[sx, sy]}")
        ax, ay = 0.5 * sx - h, 0.5 * sy - h
        c = [(cx - ax, cy - ay), (cx + ax, cy - ay), (cx + ax, cy + ay), (cx - ax, cy + ay)]
        for k in range(4):
            segs.append([*c[k], *c[(k + 1) % 4]])
    for s in items["segments"]:
        segs.append([*s["from_mm"], *s["to_mm"]])
    for n, c in enumerate(items["circles"]):
        if c["outer_radius_mm"] <= h:
            raise FieldError(source, f"circles[{n}].outer_radius_mm",
                             f"expected a radius > half the line width ({h} mm), got {c['outer_radius_mm']}")
        arcs.append([*c["center_mm"], c["outer_radius_mm"] - h, 0.0, 2 * math.pi])
    for n, a in enumerate(items["arcs"]):
        a0, a1 = math.radians(a["from_deg"]), math.radians(a["to_deg"])
        if not 0 < a1 - a0 <= 2 * math.pi + 1e-12:
            raise FieldError(source, f"arcs[{n}].to_deg",
                             f"expected from_deg < to_deg <= from_deg + 360, got {a['from_deg']} .. {a['to_deg']}")
        arcs.append([*a["center_mm"], a["radius_mm"], a0, a1])
    marks = [[*m["center_mm"], 0.5 * m["diameter_mm"]] for m in items["marks"]]
    goals = [dict(g) for g in items["goals"]]
    return Field(name=name, length_mm=L, width_mm=Wd, line_width_mm=lw, border_mm=border,
                 segments=np.array(segs, np.float64).reshape(-1, 4),
                 arcs=np.array(arcs, np.float64).reshape(-1, 5),
                 marks=np.array(marks, np.float64).reshape(-1, 3), goals=goals, source=source)


def loads_field(text: str, source: str = "<string>") -> Field:
    """A field from YAML text (FieldError naming ``source`` if invalid)."""
    return field_from_dict(parse_yaml(text, source, FieldError), source)


def load_field(name_or_path: Field | str | Path) -> Field:
    """A built-in field by name (``msl2023``, ``msl2008``, ``lab6x4``,
    ``cambada-lab``) or a field YAML file by path."""
    if isinstance(name_or_path, Field):
        return name_or_path
    return loads_field(*read_builtin_or_path(name_or_path, BUILTIN_FIELDS, "fields", FieldError, "field"))
