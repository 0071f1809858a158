"""Every size limit catamap enforces on its inputs, in one place (the
README's "Limits" section lists them with the message a user gets).

Why bounds rather than a memory budget: the tracer, the renderer and the
views work on whole frames; a bound checked when the input is read fails
in milliseconds with one line, where a budget would fail after minutes.
"""

from __future__ import annotations

# camera.image_size_px and every image read (by its header, before decoding).
# Why: 2^23 px covers 4K UHD (3840 x 2160) and 8 Mpx sensors; the map of such
# a frame needs about 0.5 GB and its rendering about 3 GB (measured
# 40 and 380 bytes per pixel at 1600 x 1200, docs/decisions.md).
MAX_IMAGE_SIDE_PX = 8192
MAX_IMAGE_PIXELS = 1 << 23
# samples per pixel of `render` (scene `supersample`, --supersample)
MAX_SUPERSAMPLE = 64
# grid overlays: circle radii (`grid --circles-mm`, the app's grid_circles_mm)
MAX_CIRCLES = 50
# grid lines across the extent (`grid --spacing-mm`, the app's grid_spacing_mm)
MAX_GRID_LINES = 400
# ring radii of `rings --radii-mm`
MAX_RINGS = 50
# the app's bird's-eye side in pixels (extent_mm / mm_per_px); 2048 px RGBA
# is 16 MB, and its view cache keeps 6
MAX_APP_VIEW_SIDE_PX = 2048
# rows of a floor-points CSV
MAX_POINTS = 100_000
# a map file (npz or bin) read by `info` and the readers
MAX_MAP_FILE_BYTES = 1 << 30
# a field file: items per group (rectangles, segments, arcs, circles, ...)
# and its sizes (length, width, line width, border), mm
MAX_FIELD_ITEMS = 500
MAX_FIELD_SIDE_MM = 200_000.0
# people and furniture of a scene's surroundings
MAX_SCENE_OBJECTS = 200
