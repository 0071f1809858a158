"""The ground grid overlay: lines of constant x and y every 0.5 m, circles
of given radii and a field's line centres, projected into the camera image
by the forward trace (the source chapter's figure 13) and drawn over it.
Projected grids are cached per calibration (keyed on ``calib.to_yaml()``),
so an interactive tool may redraw them many times a second."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from catamap.model import calibration as calib_mod
from catamap.synth.field import Field, robot_from_field
from catamap.util.cache import LRUCache
from catamap.views.images import check_image_size
from catamap.views.project import OUTSIDE, VALID, project_ground
from catamap.views.table import _CACHE_SIZE

_GRID_CACHE = LRUCache(_CACHE_SIZE)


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

    def runs(self) -> list[np.ndarray]:
        """The unbroken pieces, each an (n, 2) array of (u, v), n >= 2."""
        ok = np.isfinite(self.u) & np.isfinite(self.v)
        if not ok.any():
            return []
        edges = np.diff(np.r_[0, ok.astype(np.int8), 0])
        starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        return [np.c_[self.u[a:b], self.v[a:b]] for a, b in zip(starts, stops) if b - a >= 2]

    def smooth_runs(self, k: int = 4) -> list[np.ndarray]:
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


def field_curves(field: Field, pose: Sequence[float], step_mm: float) -> list[tuple]:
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


def grid_curves(calib: calib_mod.Calibration, spacing_mm: float | None = 500.0,
                circles_mm: Sequence[float] = (1000.0, 2000.0), extent_mm: float = 6000.0,
                field: Field | None = None, pose: Sequence[float] | None = None,
                step_mm: float = 40.0) -> list[Curve]:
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
    curves = _project_parts(calib, parts) if parts else []
    if field is None:  # a field object may change under the same id
        _GRID_CACHE.put(key, curves)
    return curves


def _project_parts(calib, parts) -> list[Curve]:
    """Project the ground polylines and their label anchors in one call."""
    curves = []
    xs = np.concatenate([p[2] for p in parts] + [np.array([p[5][0] for p in parts if p[5] is not None])])
    ys = np.concatenate([p[3] for p in parts] + [np.array([p[5][1] for p in parts if p[5] is not None])])
    u, v, st = project_ground(calib, xs, ys)
    seen = (st == VALID) | (st == OUTSIDE)
    u = np.where(seen, u, np.nan)
    v = np.where(seen, v, np.nan)
    i = 0
    a = len(xs) - sum(1 for p in parts if p[5] is not None)  # the first anchor
    for kind, value, x, _y, label, anchor in parts:
        cu, cv = u[i:i + x.size], v[i:i + x.size]
        i += x.size
        lp = None
        if anchor is not None:
            if st[a] == VALID:
                lp = (float(u[a]), float(v[a]))
            a += 1
        curves.append(Curve(kind, float(value), cu, cv, label, lp))
    return curves


GRID_COLOURS = {"x": (255, 80, 60), "y": (60, 160, 255), "circle": (255, 230, 0), "field": (255, 0, 255)}


def grid_overlay(image: np.ndarray, calib: calib_mod.Calibration, spacing_mm: float | None = 500.0,
                 circles_mm: Sequence[float] = (1000.0, 2000.0), extent_mm: float = 6000.0,
                 field: Field | None = None, pose: Sequence[float] | None = None,
                 thickness: int = 1, labels: bool = True, colours: dict | None = None,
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
    check_image_size(image, calib)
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
