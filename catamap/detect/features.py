"""Features of an omnidirectional frame, all together: the mirror rim, the
lens centre, the robot body and its heading, and the mirror's support posts,
in the FEATURES.json layout.

Every feature is found on radial profiles (:mod:`catamap.detect.polar`).
Angles are image angles (degrees counter-clockwise from the image's +u axis
as displayed with v down: ``atan2(-(v - vc), u - uc)``, in [0, 360)); pixels
are (u, v) = (column, row), centres at whole numbers.

A frame that shows no mirror raises
:class:`~catamap.detect.errors.NoMirrorError` (an InputError).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from catamap.detect.body import find_body, front_of_outline, hidden_angles_deg
from catamap.detect.errors import NoMirrorError
from catamap.detect.lens_centre import find_lens, lens_is_bright
from catamap.detect.planes import GAMMA, planes, smooth
from catamap.detect.posts import find_posts, posts_seen, refine_post
from catamap.detect.rim import rim_from_either_guess, rim_guess_from_calib
from catamap.model.calibration import Calibration

RIM_KEYS = ("center_px", "radius_px", "visible_fraction", "support_fraction", "rms_px", "ellipse", "sectors")
# a white lens body's reflection is a few percent of the rim's radius (4.4 % on the reference
# robot); a bright blob much larger is a light robot top around it
LENS_MAX_FRACTION = 0.15
ANGLE_CONVENTION = "image degrees counter-clockwise from +u as displayed (v down), [0, 360)"


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars and arrays as Python ones, floats rounded to
    4 decimals, tuples as lists (nested dicts and lists converted)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(round(float(x), 4))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


@dataclass
class Features:
    """Everything found in one frame.

    Attributes
    ----------
    image_size_px : (W, H)
    rim : dict
        :func:`catamap.detect.rim.find_rim` (with its edge points ``u``, ``v``).
    lens : dict
        :func:`catamap.detect.lens_centre.find_lens`, with ``visible``.
    body : dict or None
        :func:`catamap.detect.body.find_body`.
    posts : list of dict
        :func:`catamap.detect.posts.refine_post` (or coarse posts).
    notes : list of str
    """

    image_size_px: tuple[int, int]
    rim: dict
    lens: dict
    body: dict | None
    posts: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def lens_seen(self) -> dict | None:
        """The lens as an observation of the lens axis's image: None when the
        mirror's centre shows a dark blob (``visible`` false), whose centre is
        the camera hole's or the robot top's, not the lens's."""
        return self.lens if self.lens and self.lens.get("visible", True) else None

    def to_dict(self) -> dict:
        """The FEATURES.json layout (the rim without its edge points)."""
        rim = {k: self.rim[k] for k in RIM_KEYS}
        out = {"image_size_px": [int(self.image_size_px[0]), int(self.image_size_px[1])],
               "angle_convention": ANGLE_CONVENTION,
               "rim": rim, "lens": dict(self.lens)}
        out["body"] = dict(self.body) if self.body else None
        out["posts"] = [dict(p) for p in self.posts]
        out["posts_seen"] = posts_seen(self.posts)
        out["notes"] = list(self.notes)
        return jsonable(out)


def _body_and_lens(pe, rim, lens, notes):
    """The body, found in encoded values (a dark body against the carpet is a
    weak edge in linear light beside the white lines) and located in linear
    light, and the lens marked visible or not; None and a note when no body
    is found."""
    try:
        small = lens["radius_px"] <= LENS_MAX_FRACTION * rim["radius_px"]
        if small and lens_is_bright(pe, lens):
            return find_body(pe, rim, lens, edge_gamma=GAMMA), dict(lens, visible=True)
        # no white lens: the blob at the centre is the robot's own top (dark, or a light top
        # around a white lens, too large for a lens) or the camera hole; its outline is the body's
        bd = find_body(pe, rim, lens, radius_range_px=(3.0, 1.6 * lens["radius_px"]), edge_gamma=GAMMA)
        notes.append("no white lens body at the mirror's centre: the central blob is taken "
                     "as the robot's outline; the lens centre is that blob's centre")
        return bd, dict(lens, visible=False)
    except NoMirrorError as exc:
        notes.append(str(exc))
        return None, lens


def _posts(pl, pe, rim, lens, bd):
    """Coarse posts outside the body, each refined where it can be."""
    inner = bd["radius_px"] * 1.1 if bd else lens["radius_px"] * 2
    coarse = find_posts(pe, rim, inner)
    Ys = smooth(pl[:1], 0.7)[0]
    inner_refine = max(inner, 0.25 * rim["radius_px"])  # clear of the centre's clutter
    out = []
    for p in coarse:
        q = refine_post(Ys, rim, p, inner_refine, lens["center_px"])
        out.append(q if q is not None else p)
    return out


def find_features(image: np.ndarray, calib: Calibration | None = None, posts: bool = True,
                  body: bool = True) -> Features:
    """Rim, lens, body, heading and posts of one frame.

    Parameters
    ----------
    image : ndarray, uint8, (H, W, 3) RGB or (H, W) grey
    calib : Calibration, optional
        Gives the first rim circle; without it the rim is guessed from the
        image.
    posts, body : bool
        Whether to look for them.

    Returns
    -------
    Features

    Raises
    ------
    NoMirrorError
        If there is no mirror.
    """
    H, W = image.shape[:2]
    pl = planes(image)
    pe = planes(image, gamma=1.0)
    rim = rim_from_either_guess(pl, pe, rim_guess_from_calib(calib, (W, H)))
    lens = find_lens(pl, rim)
    notes = []
    bd = None
    if body:
        bd, lens = _body_and_lens(pe, rim, lens, notes)
    pts = _posts(pl, pe, rim, lens, bd) if posts else []
    if bd is not None and pts:
        # the posts cross the outline (one may stand in front of the front): their angles are left out
        bd.update(front_of_outline(bd["outline_px"], bd["center_px"],
                                   [p["angle_deg"] for p in pts if "angle_deg" in p]
                                   + hidden_angles_deg(bd, bd["center_px"])))
    if bd is not None and not all(bd.get("outline_seen", [True])):
        hidden = 360.0 * (1.0 - float(np.mean(bd["outline_seen"])))
        notes.append(f"{hidden:.0f} degrees of the body's outline show no edge (another robot against it?): "
                     "left out of the front's and the body's fits")
    if bd is not None and not bd["front_found"]:
        notes.append("no front found on the body's outline: the heading is the top of the image (MODEL.md)")
    return Features((W, H), rim, lens, bd, pts, notes)

