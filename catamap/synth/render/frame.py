"""One rendered frame: :func:`render` samples every pixel on a k x k grid,
shades the samples (:mod:`~catamap.synth.render.shading`), averages them in
linear light, applies the camera (:mod:`~catamap.synth.render.camera`) and
gathers the truth (:mod:`~catamap.synth.render.truth`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.synth.field import load_field
from catamap.synth.render.calibrations import resolve_calibration, scene_calibration
from catamap.synth.render.camera import camera_image
from catamap.synth.render.labels import MASKED_LABELS
from catamap.synth.render.shading import shade
from catamap.synth.render.truth import frame_truth
from catamap.synth.render.world import World
from catamap.synth.scene import Scene, SceneError, load_scene


def _sample_offsets(k: int) -> np.ndarray:
    g = (np.arange(k) + 0.5) / k - 0.5
    du, dv = np.meshgrid(g, g)
    return np.c_[du.ravel(), dv.ravel()]


def render(calib: calib_mod.Calibration | str | Path | None, scene: Scene | str | Path,
           supersample: int | None = None, noise_scale: float = 1.0,
           line_step_mm: float = 50.0) -> tuple[np.ndarray, dict]:
    """Render the camera image of a scene and its ground truth.

    Parameters
    ----------
    calib : Calibration (or ``"reference"``, ``"knocked"``, a YAML path); None
        for the scene's own ``calibration`` (a path relative to the scene
        file), else the reference robot
    scene : Scene, a preset name or a scene YAML path
    supersample : samples per pixel (a square: 1, 4, 9, 16); default the scene's (4)
    noise_scale : multiplies the scene's sensor noise (2 doubles it)
    line_step_mm : spacing of the line-centre truth points along the lines

    Returns
    -------
    image : (H, W, 3) uint8 RGB
    truth : dict (see :mod:`catamap.synth.render.truth`), saved by :func:`save_truth`
    """
    scene = load_scene(scene)
    if calib is None:
        calib = scene_calibration(scene)
    calib = resolve_calibration(calib)
    k2 = scene.supersample if supersample is None else int(supersample)
    k = math.isqrt(k2)
    if k < 1 or k * k != k2:
        raise SceneError(scene.source, "supersample", f"expected a square number of samples per pixel, got {k2}")
    field = load_field(scene.field)
    world = World(calib, scene, field)
    W, H = calib.image_size
    lin, labels, dist, any_masked = _sample_pixels(world, k, W, H)
    image = camera_image(calib, scene, lin.reshape(H, W, 3), dist.reshape(H, W), noise_scale)
    truth = frame_truth(calib, scene, field, world, labels.reshape(H, W), k * k, noise_scale, line_step_mm)
    # conservative mask: 0 where any sample of the pixel (or its centre) is masked
    truth["mask_strict"] = (truth["mask"] & ~any_masked.reshape(H, W)).astype(np.uint8)
    return image, truth


def _sample_pixels(world: World, k: int, W: int, H: int):
    """Shade k x k samples of every pixel: mean linear RGB (H W, 3), the
    centre's label and mirror distance (H W,), and whether any sample is masked."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    uu, vv = uu.ravel(), vv.ravel()
    lin = np.zeros((H * W, 3))
    centre_label = centre_dist = None
    any_masked = np.zeros(H * W, bool)
    first = None
    agree = np.ones(H * W, bool)
    dist_sum = np.zeros(H * W)
    for du, dv in _sample_offsets(k):
        rgb, lab, dist = shade(world, uu + du, vv + dv)
        lin += rgb
        any_masked |= np.isin(lab, MASKED_LABELS)
        dist_sum += dist
        if first is None:
            first = lab
        else:
            agree &= lab == first
        if du == 0 and dv == 0:
            centre_label, centre_dist = lab, dist
    lin /= k * k
    if centre_label is None:
        # even k: the centre is not a sample.  Where all samples agree the
        # centre does too (every labelled region is far wider than a pixel);
        # trace the centres of the other pixels for the truth.
        centre_label = first.copy()
        centre_dist = dist_sum / (k * k)
        idx = np.nonzero(~agree)[0]
        if idx.size:
            _, lab, dist = shade(world, uu[idx], vv[idx], want_rgb=False)
            centre_label[idx] = lab
    return lin, centre_label, centre_dist, any_masked
