"""The part of the image that sees the mirror, and the range of sensor-side
angles theta it uses: the range over which C(theta) matters."""

from __future__ import annotations

import cv2
import numpy as np

from catamap.maps.analysis import rim_in_image
from catamap.model import lens as lens_mod
from catamap.model import trace
from catamap.model.calibration import Calibration


def mirror_field(calib: Calibration, step: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (u, v) inside the image that see the mirror (inside the rim's
    image, catamap.maps.analysis.rim_in_image), on a grid of ``step`` px:
    two (N,) int arrays."""
    W, H = calib.image_size
    rim = rim_in_image(calib)
    mask = np.zeros((H, W), np.uint8)
    poly = np.round(np.c_[rim["u"], rim["v"]] * 16).astype(np.int32)
    cv2.fillPoly(mask, [poly], 1, lineType=cv2.LINE_8, shift=4)
    vv, uu = np.nonzero(mask[::step, ::step])
    return uu * step, vv * step


def theta_range_of_mirror(calib: Calibration) -> float:
    """Largest sensor-side angle theta (radians) over the image pixels that
    see the mirror: the range of C(theta) the mirror uses (the image
    corners' when the rim encloses no pixel of the frame)."""
    u, v = mirror_field(calib)
    if u.size == 0:  # no mirror in the frame (a bare camera): the whole image
        W, H = calib.image_size
        u, v = np.array([0, W - 1, 0, W - 1]), np.array([0, 0, H - 1, H - 1])
    d = trace.camera_rays_from_pixel(calib, u, v)
    th_out = float(np.arccos(np.clip(d[:, 1], -1, 1)).max())
    k0, k1, k2, k3 = calib.lens.radial_correction
    return float(lens_mod.theta_in_from_out(th_out, k0, k1, k2, k3))

