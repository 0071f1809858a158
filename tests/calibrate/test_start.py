"""A generic start for a frame of any size, from its rim and lens centre
alone (catamap.calibrate.start)."""

import numpy as np

from catamap.calibrate.start import base_for_frame
from catamap.detect.features import Features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod


def _features(size, rim_centre, rim_radius, lens_centre):
    rim = {"center_px": list(rim_centre), "radius_px": rim_radius}
    lens = {"center_px": list(lens_centre), "radius_px": 12.0, "visible": True}
    return Features(size, rim, lens, None)


def test_base_for_a_larger_frame_puts_rim_and_lens_where_the_frame_has_them():
    """1024 x 768 with the rim 420 px wide and the lens 6 px off its centre:
    the start's traced rim and lens axis land on them, pixels stay square,
    and the pitch shrinks by the ratio of the rim radii (same optics, more
    pixels)."""
    feats = _features((1024, 768), (515.0, 380.0), 420.0, (509.0, 386.0))
    c = base_for_frame((1024, 768), feats)
    assert c.image_size == (1024, 768)
    ri = analysis.rim_in_image(c)
    assert np.hypot(ri["center_px"][0] - 515.0, ri["center_px"][1] - 380.0) < 0.3
    assert abs(ri["radius_px"] - 420.0) < 0.3
    lu, lv = analysis.lens_centre_in_image(c)
    assert np.hypot(lu - 509.0, lv - 386.0) < 0.3
    ref = calib_mod.reference()
    ref_r = analysis.rim_in_image(ref)["radius_px"]
    p = c.camera.pixel_pitch_mm
    assert p[0] == p[1]
    assert abs(p[0] / ref.camera.pixel_pitch_mm[0] - ref_r / 420.0) < 0.01
    # what the image cannot tell stays the reference's
    assert c.mirror.profile == ref.mirror.profile and c.ground.mirror_height_mm == ref.ground.mirror_height_mm


def test_base_for_the_reference_frame_is_the_reference():
    """The reference robot's own rim and lens centre give back its optics."""
    ref = calib_mod.reference()
    ri = analysis.rim_in_image(ref)
    feats = _features(ref.image_size, ri["center_px"], ri["radius_px"], analysis.lens_centre_in_image(ref))
    c = base_for_frame(ref.image_size, feats)
    assert abs(c.camera.pixel_pitch_mm[0] - ref.camera.pixel_pitch_mm[0]) < 1e-7
    assert np.allclose(c.camera.ccd_offset_mm, 0.0, atol=1e-4)
    assert np.allclose(c.mirror.axis_offset_mm, 0.0, atol=1e-3)
