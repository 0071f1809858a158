"""The bird's-eye (overhead) view: the camera image re-projected onto the ground seen
from above (the source chapter's figure 12), in which the field's lines must
come out straight and parallel and its circles round; its scale bar and
robot outline, and compositing over a neutral background.

The inverse method samples the image through the cached remap table
(:mod:`catamap.views.table`); the splat method places every camera pixel at
its ground point (the distance map, cached per calibration).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from catamap.maps.distance_map import DistanceMap, compute_map
from catamap.model import calibration as calib_mod
from catamap.util.cache import LRUCache
from catamap.views.images import as_rgba, check_image_size
from catamap.views.table import _CACHE_SIZE, BirdseyeTable, birdseye_table, output_pixel_from_ground, output_size

_MAP_CACHE = LRUCache(_CACHE_SIZE)


def birdseye(image: np.ndarray, calib: calib_mod.Calibration, mm_per_px: float = 10.0, extent_mm: float = 6000.0,
             method: str = "inverse", table: BirdseyeTable | None = None, mask: np.ndarray | None = None,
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
    check_image_size(image, calib)
    if method == "splat":
        return _splat(image, calib, mm_per_px, extent_mm, mask)
    if method != "inverse":
        raise ValueError(f"method must be 'inverse' or 'splat', got {method!r}")
    if table is None:
        table = birdseye_table(calib, mm_per_px, extent_mm)
    elif table.calibration_yaml != calib.to_yaml():
        raise ValueError("the table was built for another calibration")
    src = as_rgba(image)
    # the float maps: OpenCV's remap samples them faster than their fixed-point form, and finer
    res = cv2.remap(src, table.map_u, table.map_v, cv2.INTER_LINEAR, dst=out if mask is None else None,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != src.shape[:2]:
            raise ValueError(f"mask is {m.shape[1]} x {m.shape[0]} px, expected {src.shape[1]} x {src.shape[0]}")
        keep = cv2.remap((m > 0).astype(np.uint8), table.map_u, table.map_v, cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        res[keep == 0] = 0
    return res


def _ground_map(calib) -> DistanceMap:
    return _MAP_CACHE.get_or(calib.to_yaml(), lambda: compute_map(calib))


def _splat(image, calib, mm_per_px, extent_mm, mask):
    n = output_size(mm_per_px, extent_mm)
    dm = _ground_map(calib)
    src = as_rgba(image).reshape(-1, 4)[:, :3].astype(np.float64)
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


def draw_scale_bar_and_robot(view: np.ndarray, mm_per_px: float, robot_radius_mm: float = 250.0,
                             bar_mm: float | None = None, colour: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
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


def flatten(view_rgba: np.ndarray, background: tuple[int, int, int] = (96, 96, 96)) -> np.ndarray:
    """An RGBA view composited over a neutral colour.

    Parameters
    ----------
    view_rgba : (N, M, 4) uint8
    background : (3,) RGB 0-255

    Returns
    -------
    (N, M, 3) uint8 RGB
    """
    a = view_rgba[..., 3:4].astype(np.uint16)
    bg = np.asarray(background, dtype=np.uint16)
    return ((view_rgba[..., :3] * a + bg * (255 - a) + 127) // 255).astype(np.uint8)

