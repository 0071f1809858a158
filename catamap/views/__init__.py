"""Visual feedback: the bird's-eye view and the ground grid overlay.

Two pictures let a person judge a calibration at a glance (the source
chapter's figures 12 and 13): the camera image re-projected onto the ground
seen from above, in which the field's lines must come out straight and
parallel and its circles round, and a ground grid (lines of constant x and
y every 0.5 m, circles of given radii) drawn over the camera image.

Everything here calls the one tracer, :mod:`catamap.model.trace`: the remap
table is :func:`catamap.model.project.pixel_from_ground` (forward projection)
of the output pixel centres; the splat method and the test images use
:func:`catamap.model.trace.ground_from_pixel`.  Tables and projected grids
are cached per calibration (keyed on ``calib.to_yaml()``), so an
interactive tool may call :func:`birdseye` and :func:`grid_overlay` many
times a second.

Modules: :mod:`.project` (forward projection with a warm start),
:mod:`.table` (the bird's-eye remap table and its geometry),
:mod:`.overhead` (the bird's-eye view, its splat method, scale bar, flattening),
:mod:`.grid` (grid and field curves, the overlay), :mod:`.images`.
"""

from __future__ import annotations

from catamap.views.grid import GRID_COLOURS, Curve, field_curves, grid_curves, grid_overlay
from catamap.views.overhead import birdseye, draw_scale_bar_and_robot, flatten
from catamap.views.project import OUTSIDE, VALID, project_ground
from catamap.views.table import (
    NO_SOURCE,
    NODE_MM,
    BirdseyeTable,
    birdseye_table,
    ground_from_output_pixel,
    output_pixel_from_ground,
    output_size,
)

__all__ = ["birdseye", "birdseye_table", "BirdseyeTable", "draw_scale_bar_and_robot", "flatten",
           "grid_curves", "grid_overlay", "field_curves", "Curve", "GRID_COLOURS", "project_ground",
           "output_size", "ground_from_output_pixel", "output_pixel_from_ground", "NO_SOURCE", "NODE_MM",
           "VALID", "OUTSIDE"]
