"""A generic starting calibration for a frame of any size, from the frame
alone (no base file).

The reference robot's optics (MODEL.md) are re-scaled so that its mirror
rim lands where the frame shows it: the pixel pitch sets the rim's image
radius (a camera with more or fewer pixels over the same optics), the CCD
offset puts the lens axis's image at the lens centre found, and the mirror's
axis offset moves the rim's centre onto the rim found.  Everything else (the
mirror's shape and height, the focal length) stays the reference's: what the
image cannot pin down is left to the field-line fit or to the unknown-mirror
search (catamap.calibrate.unknown_mirror).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from catamap.detect.features import Features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model.geometry import Geometry

_KEYS = ("camera.pixel_pitch_mm[0]", "camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]",
         "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]")


def frame_circles(features: Features) -> tuple[tuple[float, float, float], tuple[float, float]]:
    """The rim (u, v, radius) px and the lens centre (u, v) px of the features."""
    rim = features.rim
    lens = features.lens or {}
    r = (float(rim["center_px"][0]), float(rim["center_px"][1]), float(rim["radius_px"]))
    lc = lens.get("center_px", rim["center_px"])
    return r, (float(lc[0]), float(lc[1]))


def base_for_frame(image_size_px: tuple[int, int], features: Features,
                   template: calib_mod.Calibration | None = None) -> calib_mod.Calibration:
    """A starting calibration for a frame of size ``image_size_px`` = (W, H)
    px whose rim and lens centre are the ones in ``features``.

    Parameters
    ----------
    image_size_px : (W, H) int
    features : catamap.detect.features.Features
        The frame's rim (centre, radius px) and lens centre (px).
    template : Calibration, optional
        The optics to re-scale (default the reference robot's).

    Returns
    -------
    Calibration
        ``template`` with the frame's image size, the pixel pitch scaled
        (square pixels) so that the rim's image radius matches, the CCD
        offset placing the lens axis at the lens centre and the mirror's
        axis offset placing the rim's centre (both within a small fraction of
        a pixel when the target is reachable).  Source ``<start for WxH>``.
    """
    W, H = int(image_size_px[0]), int(image_size_px[1])
    rim, lens = frame_circles(features)
    tpl = template or calib_mod.reference()
    doc = tpl.to_dict()
    ref_rim = analysis.rim_in_image(Geometry(tpl, exact_lens=True))["radius_px"]
    # the pitch scales the whole image about the lens axis's image
    pitch = [float(p) * ref_rim / rim[2] for p in doc["camera"]["pixel_pitch_mm"]]
    sign = 1.0 if doc["camera"]["flip_horizontal"] else -1.0
    doc["camera"]["image_size_px"] = [W, H]
    doc["camera"]["pixel_pitch_mm"] = pitch
    doc["camera"]["ccd_offset_mm"] = [-sign * (lens[0] - (W - 1) / 2) * pitch[0], -(lens[1] - (H - 1) / 2) * pitch[1]]
    doc["mirror"]["axis_offset_mm"] = [0.0, 0.0]
    doc.pop("field_fit", None)
    doc.pop("autocal", None)
    source = f"<start for {W}x{H}>"
    c0 = calib_mod.from_dict(doc, source)

    def fun(x):
        vals = dict(zip(_KEYS, x))
        vals["camera.pixel_pitch_mm[1]"] = vals["camera.pixel_pitch_mm[0]"] * pitch[1] / pitch[0]
        g = Geometry(c0.with_values(vals, validate=False), exact_lens=True)
        ri = analysis.rim_in_image(g, n=96)
        lu, lv = analysis.lens_centre_in_image(g)
        return np.array([ri["center_px"][0] - rim[0], ri["center_px"][1] - rim[1], ri["radius_px"] - rim[2],
                         lu - lens[0], lv - lens[1]])

    x0 = np.array([c0.get(k) for k in _KEYS])
    sol = least_squares(fun, x0, x_scale=[pitch[0] * 0.01, 0.01, 0.01, 0.5, 0.5],
                        diff_step=1e-6, max_nfev=60)
    vals = {k: float(v) for k, v in zip(_KEYS, sol.x)}
    vals["camera.pixel_pitch_mm[1]"] = vals["camera.pixel_pitch_mm[0]"] * pitch[1] / pitch[0]
    return c0.with_values(vals)
