"""The sensor step: R_ccd = Rz(gamma) Rx(beta) Ry(alpha), and the image
centre on an aligned sensor at (dx, -htf, dz)."""

import math

import numpy as np

from catamap.model.geometry import Geometry
from catamap.model.sensor import ccd_rotation, rot_x, rot_y, rot_z, sensor_point


def test_rotations_are_right_handed_and_composed_in_models_order():
    # right-handed: +90 deg about Z takes +X to +Y, about X takes +Y to +Z, about Y takes +Z to +X
    assert np.allclose(rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_x(math.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rot_y(math.pi / 2) @ [0, 0, 1], [1, 0, 0])
    a, b, g = 0.1, -0.2, 0.3
    R = ccd_rotation(a, b, g)
    assert np.allclose(R, rot_z(g) @ rot_x(b) @ rot_y(a))
    assert np.allclose(R @ R.T, np.eye(3))


def test_centre_pixel_lies_at_the_ccd_offset(ref):
    c = ref.with_values({"camera.ccd_offset_mm": [0.05, -0.03]})
    g = Geometry(c)
    W, H = c.image_size
    px, py, pz = sensor_point((W - 1) / 2, (H - 1) / 2, g.P)
    assert np.allclose([px, py, pz], [0.05, -c.camera.focal_mm, -0.03])
    # one column to the right moves the point by -su in X (the mirror reversal)
    qx, _, _ = sensor_point((W - 1) / 2 + 1, (H - 1) / 2, g.P)
    assert math.isclose(qx - px, -c.camera.pixel_pitch_mm[0], rel_tol=1e-12)
