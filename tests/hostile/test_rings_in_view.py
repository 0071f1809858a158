"""`rings` on a frame with no ring mat: the fitted rings must be seen in
the image (bright against the floor beside them) before a result is written."""

import numpy as np

from catamap.commands.selfcal import MIN_RING_COVERAGE, rings_in_view
from catamap.model import calibration as calib_mod
from catamap.model import trace

RADII = [1000.0, 1500.0, 2000.0, 2500.0, 3000.0]


def _painted(kind):
    """A grey frame of the reference robot with white paint where the ground
    point of the pixel is on a ring (kind 'mat') or on straight field lines."""
    calib = calib_mod.reference()
    W, H = calib.image_size
    V, U = np.mgrid[0:H, 0:W].astype(float)
    x, y, st = trace.ground_from_pixel(calib, U.ravel(), V.ravel())
    x, y, ok = x.reshape(H, W), y.reshape(H, W), st.reshape(H, W) == 0
    if kind == "mat":
        r = np.hypot(x, y)
        paint = np.min([np.abs(r - R) for R in RADII], axis=0) < 62.5
    else:  # lines every 2 m, 1 m off the robot
        paint = (np.abs((x - 1000) % 2000 - 1000) < 62.5) | (np.abs((y - 1000) % 2000 - 1000) < 62.5)
    img = np.full((H, W), 70, np.uint8)
    img[ok & paint] = 230
    return calib, img


def test_a_ring_mat_is_seen_and_field_lines_are_not():
    calib, mat = _painted("mat")
    seen = rings_in_view(mat, calib, (0.0, 0.0, 0.0), RADII, None)
    assert sum(c >= MIN_RING_COVERAGE for c in seen) >= 4
    _, lines = _painted("lines")
    seen = rings_in_view(lines, calib, (0.0, 0.0, 0.0), RADII, None)
    assert sum(c >= MIN_RING_COVERAGE for c in seen) < 2
