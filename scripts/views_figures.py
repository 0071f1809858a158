"""Figures for docs/views.md: the rendered knocked robot seen through the
default (reference, uncorrected) calibration and through the true one.

    python scripts/views_figures.py            # writes docs/views_*.png
    python scripts/views_figures.py --measure  # prints the accuracy figures of docs/views.md

* ``docs/views_birdseye_knocked.png``: bird's-eye views side by side
  (the source chapter's figure 12): straight, parallel lines and a round
  centre circle only with the true calibration;
* ``docs/views_grid_knocked.png``: the 0.5 m grid with the 1 and 2 m circles
  and the field's lines for the robot's true pose (magenta) over the camera
  image, shown in grey (figure 13): the magenta lines sit on the white ones
  only with the true calibration;
The rendered camera image is smoothed with a 3 x 3 median first (the
sensor noise would make the PNGs several times larger).

* ``docs/views_methods.png``: inverse sampling against the chapter's splat
  method, same frame and calibration, far field enlarged.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from catamap import views
from catamap.model import calibration as calib_mod  # noqa: E402
from catamap.model import presets as knock  # noqa: E402
from catamap.synth import render
from catamap.synth.field import load_field  # noqa: E402
from catamap.util.fileio import write_bytes_atomic  # noqa: E402

DOCS = ROOT / "docs"


def caption(img, text):
    """A dark caption strip above an RGB image."""
    strip = np.full((22, img.shape[1], 3), 24, np.uint8)
    cv2.putText(strip, text, (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
    return np.vstack([strip, img])


def side_by_side(*panels, gap=6):
    h = max(p.shape[0] for p in panels)
    out = []
    for i, p in enumerate(panels):
        if p.shape[0] < h:
            p = np.vstack([p, np.full((h - p.shape[0], p.shape[1], 3), 24, np.uint8)])
        out.append(p)
        if i < len(panels) - 1:
            out.append(np.full((h, gap, 3), 255, np.uint8))
    return np.hstack(out)


def small_png(path, img, max_kb=290):
    """Write a PNG under ~max_kb: fewer grey levels (the sensor noise costs
    the bytes), then a smaller picture, until it fits."""
    for scale in (1.0, 0.8):
        im = img if scale == 1.0 else cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        for levels in (256, 128, 64, 32):
            q = im if levels == 256 else (np.round(im / 255.0 * (levels - 1)) * (255.0 / (levels - 1))).astype(np.uint8)
            ok, buf = cv2.imencode(".png", cv2.cvtColor(q, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
            if len(buf) <= max_kb * 1024:
                write_bytes_atomic(path, buf.tobytes())
                return len(buf) // 1024, levels, scale
    write_bytes_atomic(path, buf.tobytes())
    return len(buf) // 1024, levels, scale


def main():
    image, truth = render.render("knocked", "knocked")
    # a 3 x 3 median takes the rendered sensor noise out (it is what costs
    # the PNG bytes); lines and edges stay where they are
    image = cv2.medianBlur(image, 3)
    true_calib = knock.knocked_preset()
    default = calib_mod.reference()
    mask = truth["mask"]
    mm, extent = 12.0, 6000.0

    panels = []
    for name, c in (("default (reference) calibration", default), ("true calibration", true_calib)):
        v = views.birdseye(image, c, mm, extent, mask=mask)
        views.draw_scale_bar_and_robot(v, mm)
        panels.append(caption(views.flatten(v), f"bird's-eye, {name}"))
    size = small_png(DOCS / "views_birdseye_knocked.png", side_by_side(*panels))
    print("views_birdseye_knocked.png", size)

    # the grid in colour over the image in grey: clearer, and a smaller file
    grey = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    field = load_field(str(truth["field_name"]))
    pose = tuple(float(p) for p in truth["pose"])
    panels = []
    for name, c in (("default (reference) calibration", default), ("true calibration", true_calib)):
        g = views.grid_overlay(grey, c, field=field, pose=pose)
        panels.append(caption(g, f"0.5 m grid + field lines, {name}"))
    size = small_png(DOCS / "views_grid_knocked.png", side_by_side(*panels))
    print("views_grid_knocked.png", size)

    # inverse against splat, the front-left quarter enlarged 2x
    panels = []
    for method in ("inverse", "splat"):
        v = views.flatten(views.birdseye(image, true_calib, 10.0, 6000.0, method=method, mask=mask))
        crop = v[0:300, 0:300]
        panels.append(caption(cv2.resize(crop, (450, 450), interpolation=cv2.INTER_NEAREST),
                              f"{method}, 10 mm/px, front-left 3 x 3 m"))
    size = small_png(DOCS / "views_methods.png", side_by_side(*panels))
    print("views_methods.png", size)


def line_offsets_px(view, mm, points, r_max):
    """Across-line offset (output px) of the brightness centroid from each
    truth line-centre point on a straight, fully visible piece of line (the
    method of tests/views/test_views.py)."""
    from scipy.spatial import cKDTree

    lum = view[..., :3].astype(np.float32).mean(axis=2)
    alpha = view[..., 3]
    tree = cKDTree(points)
    s = np.arange(-20, 20.5, 0.5)
    offs, radii = [], []
    for p in points:
        r = float(np.hypot(*p))
        if r > r_max:
            continue
        nb = points[tree.query_ball_point(p, 150.0)]
        if len(nb) < 5:
            continue
        q = nb - nb.mean(axis=0)
        ev, evec = np.linalg.eigh(q.T @ q)
        if ev[0] > 0.02 * ev[1]:
            continue
        n = np.array([-evec[1, 1], evec[0, 1]])
        g = p[None] + (s * mm)[:, None] * n[None]
        col, row = views.output_pixel_from_ground(g[:, 0], g[:, 1], view.shape[0], mm)
        col, row = col.astype(np.float32)[None], row.astype(np.float32)[None]
        if (cv2.remap(alpha, col, row, cv2.INTER_NEAREST, borderValue=0)[0] < 255).any():
            continue
        w = cv2.remap(lum, col, row, cv2.INTER_LINEAR)[0]
        wt = np.clip(w - np.median(np.r_[w[:10], w[-10:]]), 0, None)
        wt[np.abs(s) > 14] = 0
        if wt.sum() > 0:
            offs.append((wt * s).sum() / wt.sum())
            radii.append(r)
    return np.array(offs), np.array(radii)


def measure():
    """Line-centre offsets of the rendered knocked robot's bird's-eye view
    against the renderer's truth, per method and calibration, by range."""
    image, truth = render.render("knocked", "knocked")
    pts = np.asarray(truth["line_points_robot_mm"], float)
    mm = 10.0
    print("bird's-eye line-centre offset from truth, output px (10 mm/px), rendered knocked robot")
    print("calibration  method   range_m   points  median  p95    max")
    for cname, c in (("true", knock.knocked_preset()), ("default", calib_mod.reference())):
        for method in ("inverse", "splat"):
            v = views.birdseye(image, c, mm, 6000.0, method=method, mask=truth["mask"])
            offs, radii = line_offsets_px(v, mm, pts, 3000.0)
            for lo, hi in ((0, 1500), (1500, 2500), (2500, 3000)):
                sel = (radii >= lo) & (radii < hi)
                if sel.any():
                    a = np.abs(offs[sel])
                    print(f"{cname:12s} {method:8s} {lo / 1000:.1f}-{hi / 1000:.1f}   {sel.sum():6d}  "
                          f"{np.median(a):.2f}    {np.percentile(a, 95):.2f}   {a.max():.2f}")


if __name__ == "__main__":
    if "--measure" in sys.argv[1:]:
        measure()
    else:
        main()
