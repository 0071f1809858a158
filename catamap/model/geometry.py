"""A calibration packed for the compiled kernels: the parameter vector P
(layout in :mod:`catamap.model.layout`), the mirror's kind and coefficients,
and the robot frame, built once per calibration and cached on its values."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np

from catamap.model import layout as L
from catamap.model.calibration import Calibration
from catamap.model.ground import robot_frame
from catamap.model.lens import lens_poly_cached
from catamap.model.sensor import ccd_rotation
from catamap.util.cache import LRUCache


class Geometry:
    """A calibration packed for the compiled kernels.

    Every public function of the trace and the projection accepts a Geometry
    wherever it takes a calibration.  Fitting loops build one per evaluation
    with ``exact_lens=True``, which skips the lens polynomial fit and uses
    the exact trigonometric correction instead.

    Attributes
    ----------
    calib : Calibration
    P : (layout.NP,) float64 ndarray
    profile : the mirror's Profile; ``kind``, ``coef`` its kernel arguments
    robot_R : (3, 3), robot_O : (3,)
        p_robot = robot_R (p_cam - robot_O), mm.
    image_size : (W, H) px
    """

    def __init__(self, calib: Calibration, exact_lens: bool = False):
        self.calib = calib
        cam, mir = calib.camera, calib.mirror
        P = np.zeros(L.NP)
        P[L.W], P[L.H] = cam.image_size_px
        P[L.SU], P[L.SV] = cam.pixel_pitch_mm
        P[L.HTF] = cam.focal_mm
        P[L.SIGN] = 1.0 if cam.flip_horizontal else -1.0
        P[L.DX], P[L.DZ] = cam.ccd_offset_mm
        self.R_ccd = ccd_rotation(*np.radians(cam.ccd_rotation_deg))
        P[L.RCCD:L.RCCD + 9] = self.R_ccd.ravel()
        P[L.K:L.K + 4] = calib.lens.radial_correction
        P[L.MTF] = mir.apex_height_mm
        P[L.MCX], P[L.MCZ] = mir.axis_offset_mm
        P[L.RIM] = mir.rim_radius_mm
        R, O, G0, n = robot_frame(calib)  # noqa: E741
        P[L.G0:L.G0 + 3] = G0
        P[L.GN:L.GN + 3] = n
        P[L.O:L.O + 3] = O
        P[L.EX:L.EX + 3] = R[0]
        P[L.EY:L.EY + 3] = R[1]
        if not exact_lens:
            P[L.LP:] = lens_poly_cached(cam, calib.lens)
        self.P = P
        self.profile = calib.profile()
        self.kind, self.coef = self.profile.kernel()
        self.robot_R, self.robot_O = R, O
        self.image_size = tuple(int(s) for s in cam.image_size_px)


# what the trace, the projection and the maps take: a calibration or its packing
CalibrationLike: TypeAlias = "Calibration | Geometry"

_GEOMETRIES = LRUCache(64)


def geometry(calib: CalibrationLike) -> Geometry:
    """The packed geometry of a calibration (cached on its YAML text); a
    Geometry is returned as it is."""
    if isinstance(calib, Geometry):
        return calib
    return _GEOMETRIES.get_or(calib.to_yaml(), lambda: Geometry(calib))
