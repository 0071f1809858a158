"""Bird's-eye view and grid overlay benchmarks (see bench/run.py).

    python bench/run.py birdseye
    python bench/run.py grid

``birdseye_640x480``: one 640 x 480 frame to the 600 x 600 bird's-eye view
(10 mm/px, 6 m) once the table exists; baseline: building the table for the
frame's calibration and then sampling.
``birdseye_table_build``: the table for a calibration never seen before, one
parameter nudged from the last (the interactive tool's case: every slider
step), nodes every 80 mm, warm-started from the last table's nodes, cubic
interpolation; ``birdseye_table_build_cold``: the same without the warm
start; baseline: every output pixel through the public
``project.pixel_from_ground``.  ``table_error_px``: the largest difference
between the two tables over valid pixels (camera pixels).
``birdseye_splat_640x480``: the chapter's splat method on a cached distance
map; baseline: the same with the distance map computed too.
``grid_overlay_640x480``: the default grid (0.5 m lines over 6 m, 1 and 2 m
circles) for a new calibration, projected and drawn; baseline: the same
projection through the public ``project.pixel_from_ground``.
"""

from __future__ import annotations

import itertools

import numpy as np

from catamap import views
from catamap.maps.distance_map import compute_map
from catamap.model import presets as knock
from catamap.model import project, trace

MM, EXTENT = 10.0, 6000.0
BASE = knock.knocked_preset()
FRAME = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)

# a stream of calibrations never seen before (a parameter nudged per call),
# made and serialised beforehand: the timings are the views' own
_FRESH = [BASE.with_values({"camera.focal_mm": 4.56 + 1e-5 * i}) for i in range(1, 121)]
for _c in _FRESH:
    _c.to_yaml()
_counter = itertools.count()


def _fresh():
    return _FRESH[next(_counter) % len(_FRESH)]


def _exact_table(calib):
    n = views.output_size(MM, EXTENT)
    cols, rows = np.meshgrid(np.arange(n), np.arange(n))
    x, y = views.ground_from_output_pixel(cols, rows, n, MM)
    u, v, st = project.pixel_from_ground(calib, x, y)
    ok = st == trace.VALID
    mu = np.where(ok, np.clip(u, 0, 639), views.NO_SOURCE).astype(np.float32)
    mv = np.where(ok, np.clip(v, 0, 479), views.NO_SOURCE).astype(np.float32)
    return mu, mv, ok


_TABLE = views.birdseye_table(BASE, MM, EXTENT)


def run_frame():
    views.birdseye(FRAME, BASE, table=_TABLE)


def base_frame():
    c = _fresh()
    t = views.table._build_table(c, MM, EXTENT, max(1, int(views.NODE_MM // MM)))
    views.birdseye(FRAME, c, table=t)


def run_build():
    # warm start from the previous (nudged) calibration: the interactive case
    views.table._build_table(_fresh(), MM, EXTENT, max(1, int(views.NODE_MM // MM)))


def run_build_cold():
    views.table._LAST_NODES.clear()
    views.table._build_table(_fresh(), MM, EXTENT, max(1, int(views.NODE_MM // MM)))


def base_build():
    _exact_table(_fresh())


def table_error():
    c = BASE.with_values({"camera.focal_mm": 4.61})
    t = views.table._build_table(c, MM, EXTENT, max(1, int(views.NODE_MM // MM)))
    mu, mv, ok = _exact_table(c)
    both = ok & t.valid
    err = max(float(np.abs(mu - t.map_u)[both].max()), float(np.abs(mv - t.map_v)[both].max()))
    return {"table_error_px": round(err, 5), "valid_mismatch_px": int((ok != t.valid).sum()),
            "output_px": int(t.size), "nodes_every_px": int(t.coarse)}


views.overhead._ground_map(BASE)


def run_splat():
    views.birdseye(FRAME, BASE, MM, EXTENT, method="splat")


def base_splat():
    c = _fresh()
    compute_map(c)
    views.birdseye(FRAME, BASE, MM, EXTENT, method="splat")


def run_grid():
    views.grid_overlay(FRAME, _fresh())


def base_grid():
    saved = views.project_ground
    views.project_ground = project.pixel_from_ground
    try:
        views.grid_overlay(FRAME, _fresh())
    finally:
        views.project_ground = saved


BENCHMARKS = [
    {"name": "birdseye_640x480", "run": run_frame, "baseline": base_frame,
     "baseline_name": "table build for the frame's calibration + sampling", "target_ms": 5.0, "repeat": 31},
    {"name": "birdseye_table_build", "run": run_build, "baseline": base_build,
     "baseline_name": "every output pixel through project.pixel_from_ground", "repeat": 9,
     "baseline_repeat": 5, "extra": table_error},
    {"name": "birdseye_table_build_cold", "run": run_build_cold, "baseline": base_build,
     "baseline_name": "every output pixel through project.pixel_from_ground", "repeat": 9, "baseline_repeat": 5},
    {"name": "birdseye_splat_640x480", "run": run_splat, "baseline": base_splat,
     "baseline_name": "splat with the distance map computed", "repeat": 5},
    {"name": "grid_overlay_640x480", "run": run_grid, "baseline": base_grid,
     "baseline_name": "projection through project.pixel_from_ground", "repeat": 9, "baseline_repeat": 5},
]
