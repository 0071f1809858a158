"""The lens centre: the camera's lens body seen at the mirror's centre
(painted white on the chapter's robot; the dark camera hole on others)."""

from __future__ import annotations

import numpy as np

from catamap.detect.errors import NoMirrorError
from catamap.detect.planes import as_planes, smooth
from catamap.detect.polar import polar, ray_edges
from catamap.util.fit2d import fit_circle_robust


def _best_circle(sm, centre, r0, r1, first_fractions):
    """The circle through each ray's edge, for each way of picking the edge
    (strongest, or first above a fraction of it): the one with the lowest
    rms over support, or None."""
    cu, cv = centre
    best = None
    for first in first_fractions:
        ang, rr, peak, ok, _ = ray_edges(sm, (cu, cv), r0, r1, n_rays=360, first_fraction=first)
        ok &= peak > 0.3 * np.median(peak[ok]) if ok.any() else ok
        if ok.sum() < 20:
            continue
        a = np.radians(ang)
        pu, pv = cu + rr * np.cos(a), cv - rr * np.sin(a)
        fit = fit_circle_robust(pu[ok], pv[ok])
        score = fit[4] / max(float(fit[3].mean()), 1e-3)   # rms over support
        if best is None or score < best[0]:
            best = (score, fit)
    return None if best is None else best[1]


def find_lens(image_or_planes: np.ndarray, rim: dict, max_fraction: float = 0.3) -> dict:
    """The lens centre.

    Radial profiles from the rim centre find, per ray, the strongest edge
    within ``max_fraction`` of the rim radius; a robust circle through them
    gives a new centre, and the search is repeated twice about it with a
    window of +-25 % of the radius.  The first pass also tries the first
    strong edge per ray and keeps the better circle: a field line running up
    to the robot's body (the robot standing on it) gives an edge as strong as
    the lens's within the window, farther out.

    Parameters
    ----------
    image_or_planes : ndarray
        uint8 image (H, W, 3) or (H, W), or float32 planes (3, H, W).
    rim : dict
        The rim (:func:`catamap.detect.rim.find_rim`): ``center_px``, ``radius_px``.
    max_fraction : float
        The first search's outer radius as a fraction of the rim radius.

    Returns
    -------
    dict
        ``center_px`` [u, v] and ``radius_px`` in pixels, ``rms_px`` and
        ``support_fraction``.

    Raises
    ------
    NoMirrorError
        When no circle is found.
    """
    sm = smooth(as_planes(image_or_planes), 1.0)
    c = tuple(rim["center_px"])
    r0, r1 = 3.0, max_fraction * rim["radius_px"]
    cu, cv, r = c[0], c[1], None
    keep = None
    for it in range(3):
        fit = _best_circle(sm, (cu, cv), r0, r1, (None, 0.5) if it == 0 else (None,))
        if fit is None:
            raise NoMirrorError("no lens found at the mirror's centre")
        cu, cv, r, keep, rms = fit
        r0, r1 = max(2.0, 0.75 * r), 1.25 * r + 2
    return {"center_px": [cu, cv], "radius_px": r, "rms_px": rms,
            "support_fraction": float(keep.mean()) if keep is not None else 0.0}


def lens_is_bright(planes_enc: np.ndarray, lens: dict) -> bool:
    """Whether the lens blob is brighter than its surroundings (the white lens
    body of the chapter's robot) rather than darker (a camera hole, or the
    robot's own dark top filling the mirror's centre).

    Parameters
    ----------
    planes_enc : ndarray, float32, (P, H, W)
        Planes in encoded values; the first (Y) is used.
    lens : dict
        ``center_px`` and ``radius_px`` in pixels.
    """
    c, r = lens["center_px"], lens["radius_px"]
    s_in, ok_in = polar(planes_enc[:1], c, np.linspace(0.1 * r, 0.6 * r, 6), np.arange(0, 360, 10.0))
    s_out, ok_out = polar(planes_enc[:1], c, np.linspace(1.2 * r, 1.6 * r, 6), np.arange(0, 360, 10.0))
    return float(np.median(s_in[0][ok_in])) > float(np.median(s_out[0][ok_out]))
