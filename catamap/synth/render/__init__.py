"""Synthetic camera images with complete ground truth.

:func:`render` produces the image a robot's omnidirectional camera would
deliver for a calibration and a :class:`~catamap.synth.scene.Scene`, and the
truth that goes with it.  Every part of the picture is placed in 3-D and
reached through the one tracer (:mod:`catamap.model.trace`): for each sample
of a pixel, ``mirror_rays_from_pixel`` gives the mirror hit point H and the
reflected unit direction D (camera frame); the renderer intersects that ray
with the scene, nearest first:

* camera side (pinhole -> H, the lens ray): the three vertical posts that
  hold the mirror (cylinders along the camera's +Y) -> dark radial sectors;
  pixels whose lens ray misses the mirror see only the dark mount ring;
* the camera's lens body: a white cylinder about the lens axis, top just
  above the pinhole (seen in the mirror's centre);
* the robot's own top: the plane z = top height (robot frame) inside the
  outline (a circle with a flat front or a notch);
* the goals as 3-D objects (posts, crossbar, net strands), in the field frame;
* the surroundings: walls (people and furniture as seeded noisy texture), the
  floor beyond the carpet's border, the ceiling;
* the ground plane z = 0: the green carpet with slow texture and the white
  lines (:meth:`Field.distance_to_lines`, exact) and marks.

Samples are averaged (``supersample`` per pixel on a k x k grid) in linear
light, then the camera acts: vignetting, exposure and white balance, defocus
blur (a blur disc that grows with |1/g - 1/focus|, g the pinhole-to-mirror
distance), sensor noise (read + shot), sRGB encoding and optional JPEG.
Everything random comes from the scene's seed: the same seed gives the same
image bit for bit.

Modules: :mod:`.world` (the scene in 3-D), :mod:`.kernels` (compiled ray
intersections), :mod:`.noise` (value noise), :mod:`.shading` (colours and
labels of samples), :mod:`.camera` (camera effects), :mod:`.truth` (the
truth and its file), :mod:`.calibrations`, :mod:`.labels`, :mod:`.frame`
(:func:`render`).
"""

from __future__ import annotations

from catamap.synth.render.calibrations import plate_calibration, resolve_calibration, scene_calibration
from catamap.synth.render.frame import render
from catamap.synth.render.labels import (
    BODY,
    GOAL,
    GROUND,
    LABELS,
    LENS,
    MASKED_LABELS,
    MOUNT,
    OBSTACLE,
    POST,
    SURROUNDINGS,
)
from catamap.synth.render.truth import load_truth, save_truth

__all__ = ["render", "save_truth", "load_truth", "resolve_calibration", "scene_calibration", "plate_calibration",
           "LABELS", "MASKED_LABELS", "GROUND", "MOUNT", "LENS", "BODY", "POST", "GOAL", "SURROUNDINGS", "OBSTACLE"]
