"""The packed parameter layout and the packed geometry."""

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model import layout
from catamap.model.geometry import Geometry, geometry
from catamap.model.ground import robot_frame


def test_layout_fields_are_contiguous():
    end = 0
    for start, size, _what in layout.FIELDS:
        assert start == end and size > 0
        end = start + size
    assert layout.NP == end == 75
    assert layout.LP == layout.NP - (3 + 2 * layout.LP_N)


def test_geometry_packs_the_calibration():
    reference = calib_mod.reference()
    g = Geometry(reference)
    cam = reference.camera
    assert g.P.shape == (layout.NP,)
    assert (g.P[layout.W], g.P[layout.H]) == tuple(float(s) for s in cam.image_size_px)
    assert g.P[layout.HTF] == cam.focal_mm and g.P[layout.MTF] == reference.mirror.apex_height_mm
    R, O, G0, n = robot_frame(reference)
    np.testing.assert_array_equal(g.P[layout.G0:layout.G0 + 3], G0)
    np.testing.assert_array_equal(g.P[layout.EY:layout.EY + 3], R[1])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert g.P[layout.LP] == 1.0   # the lens polynomial holds for the reference lens
    assert Geometry(reference, exact_lens=True).P[layout.LP] == 0.0


def test_geometry_is_cached_on_the_values():
    reference = calib_mod.reference()
    assert geometry(reference) is geometry(reference)
    g = geometry(reference)
    assert geometry(g) is g
