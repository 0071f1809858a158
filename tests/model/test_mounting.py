"""The camera-and-mirror assembly turned about the mirror axis: the same
image of a scene turned with it, and the Euler angles written back."""

import math

import numpy as np

from catamap.model import presets, project_scene
from catamap.model.geometry import Geometry
from catamap.model.mounting import ccd_angles, turned_about_axis
from catamap.model.sensor import ccd_rotation, rot_y


def test_ccd_angles_invert_the_rotation():
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.uniform(-0.5, 0.5, 3)
        np.testing.assert_allclose(ccd_angles(ccd_rotation(*a)), a, atol=1e-12)


def test_a_turned_scene_images_at_the_same_pixels():
    calib = presets.knocked_preset()
    rng = np.random.default_rng(4)
    az = rng.uniform(0, 2 * np.pi, 300)
    X = np.stack([450 * np.cos(az), rng.uniform(-300, 0, 300), 450 * np.sin(az)], axis=-1)
    u0, v0, s0 = project_scene.pixel_from_scene_point(Geometry(calib, exact_lens=True), X)
    for phi in (3.0, -7.5, 20.0):
        turned = turned_about_axis(calib, phi)
        Xt = X @ rot_y(math.radians(phi)).T
        u1, v1, s1 = project_scene.pixel_from_scene_point(Geometry(turned, exact_lens=True), Xt)
        ok = (s0 == 0) & (s1 == 0)
        assert ok.sum() > 200
        assert np.hypot(u1 - u0, v1 - v0)[ok].max() < 1e-7
        # the robot's side is untouched
        assert turned.ground == calib.ground and turned.robot == calib.robot


def test_no_turn_is_the_identity():
    calib = presets.knocked_preset()
    t = turned_about_axis(calib, 0.0)
    np.testing.assert_allclose(t.camera.ccd_rotation_deg, calib.camera.ccd_rotation_deg, atol=1e-12)
    np.testing.assert_allclose(t.mirror.axis_offset_mm, calib.mirror.axis_offset_mm, atol=1e-12)
