"""Calibration values from one frame's features: the chapter's base
application, which reads the calibration's starting point from the image.

Order (:func:`parameters_from_features`): the thin lens (reported, and the
start of mtf), the exact rim + lens (+ posts' vanishing point) solve
(catamap.calibrate.rim_lens), the sensor spin alpha from the user's front,
else from the body's front on the robot-top plane when one is found
(catamap.calibrate.body_plane), else held at 0 (MODEL.md: the top of the
image is the front), the solve again (alpha moves the offsets' image), the
robot centre from the body.

Heading -> alpha: the image angle of the robot's front predicted by the
calibration is matched to the measured front; body -> robot centre: the
centre of the circle through the outline on the robot-top plane, in the
robot frame under the current calibration, is the correction to (ox, oy).

The result is a :class:`ParameterSet`: dotted calibration keys -> value,
with the feature that determined each, the formula and, where known, the
residual.  A later field-line fit takes the set, keeps the rim and lens
observations as constraints (``constraints``), and refines the values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from catamap.calibrate.body_plane import (
    HOLD_OPTICS_TURNS,
    TOP_BELOW_PINHOLE_MM,
    alpha_from_body,
    alpha_from_image_heading,
    body_on_plane,
    post_exclusion,
    robot_in_image,
    top_from_body_radius,
    with_spin,
)
from catamap.calibrate.rim_lens import (
    MOUNTING_SPIN_DEG,
    SOLVED_KEYS,
    TILT_KEYS,
    predict_rim_lens,
    solve_rim_lens,
    thin_lens,
    tilt_vanishing_point,
    vanishing_azimuths,
)
from catamap.detect.features import Features, jsonable
from catamap.detect.posts import post_angles_about, posts_seen
from catamap.maps import analysis
from catamap.model.calibration import Calibration
from catamap.util.fit2d import wrap_deg

# which feature determines each solved key
_SOURCES = {"mirror.apex_height_mm": "rim radius", "camera.ccd_offset_mm[0]": "rim centre",
            "camera.ccd_offset_mm[1]": "rim centre", "mirror.axis_offset_mm[0]": "lens centre - rim centre",
            "mirror.axis_offset_mm[1]": "lens centre - rim centre",
            "camera.ccd_rotation_deg[1]": "posts' vanishing point",
            "camera.ccd_rotation_deg[2]": "posts' vanishing point"}
_OBSERVATION_NAMES = ["rim u", "rim v", "rim radius", "lens u", "lens v", "posts vanishing u", "posts vanishing v"]


@dataclass
class Parameter:
    """One calibration value found from the image."""

    key: str
    value: float
    source: str       # which feature determined it
    formula: str
    initial: float | None = None


@dataclass
class ParameterSet:
    """Calibration values found from the image, for a later fit to refine.

    ``values``: dotted key -> Parameter; ``constraints``: the observations
    the values reproduce (name -> measured, predicted, unit) that a fit
    should keep; ``derived``: the chapter's thin-lens figures and the image
    positions the calibration implies."""

    values: dict = field(default_factory=dict)
    constraints: dict = field(default_factory=dict)
    derived: dict = field(default_factory=dict)

    def set(self, key: str, value: float, source: str, formula: str, initial: float | None = None) -> None:
        """Record ``key`` = ``value``, found from ``source`` by ``formula``."""
        self.values[key] = Parameter(key, float(value), source, formula,
                                     None if initial is None else float(initial))

    def as_changes(self) -> dict:
        """Dotted key -> value, for Calibration.with_values."""
        return {k: p.value for k, p in self.values.items()}

    def to_dict(self) -> dict:
        """The set as plain data (values, constraints, derived)."""
        return {"values": {k: {"value": p.value, "initial": p.initial, "from": p.source, "formula": p.formula}
                           for k, p in self.values.items()},
                "constraints": self.constraints, "derived": self.derived}


def _spin_from_front(base, c, feats, ps, jac, top_below_pinhole_mm, front_deg=None, hold_optics=False):
    """Alpha from the user's front, else the body's front, else held at 0
    (MODEL.md: the top of the image is the front), and the rim + lens solve
    again under it (not with ``hold_optics``: the optics stay the base's)."""
    rim, lens, body, posts = feats.rim, feats.lens_seen(), feats.body, feats.posts
    ex = post_exclusion(feats)
    source, formula = "", ""
    turn = HOLD_OPTICS_TURNS and hold_optics

    def read(c):
        if front_deg is not None:
            guess = tuple(body["center_px"]) if body else tuple(feats.lens["center_px"])
            return alpha_from_image_heading(c, float(front_deg), guess, top_below_pinhole_mm, turn=turn)
        if body is not None and body.get("outline_px") and body.get("front_found", True):
            return alpha_from_body(c, body["outline_px"], top_below_pinhole_mm=top_below_pinhole_mm, exclude=ex,
                                   turn=turn)
        return None

    if front_deg is not None:
        source, formula = "user's front", f"alpha putting the robot's +x axis at image angle {float(front_deg):g} deg"
    elif body is not None and body.get("outline_px") and body.get("front_found", True):
        source = "body front"
        formula = "alpha putting the body's front feature on the robot's +x axis (robot-top plane)"
    al = read(c)
    if al is not None and not hold_optics and abs(wrap_deg(al[0] - c.camera.ccd_rotation_deg[0])) > MOUNTING_SPIN_DEG:
        # far from the base's spin: the rim + lens solve in the sensor's turned axes, then the front again
        c, _, _ = solve_rim_lens(with_spin(c, al[0], validate=True), rim, lens, posts=posts, jacobian=jac)
        al = read(c)
    if al is not None and math.isfinite(al[1]) and abs(al[1]) < 1.0:
        value = al[0]
        ps.constraints["front angle"] = {"measured_deg": 0.0, "residual_deg": float(al[1])}
    elif hold_optics:   # the calibrated optics' own spin stands
        value = c.camera.ccd_rotation_deg[0]
        source = "no front found" if front_deg is None else "user's front not reachable"
        formula = "held at the base's: the optics were calibrated apart"
    else:
        value = 0.0
        source = "no front found" if front_deg is None else "user's front not reachable"
        formula = "held at 0: the top of the image is the robot's front (MODEL.md)"
    # with calibrated optics the spin turns the camera and mirror together (body_plane.with_spin)
    c = with_spin(c, value, turn=turn, validate=True)
    if not hold_optics:
        c, _, _ = solve_rim_lens(c, rim, lens, posts=posts, jacobian=jac)
    ps.set("camera.ccd_rotation_deg[0]", value, source, formula, base.camera.ccd_rotation_deg[0])
    ps.derived["front"] = {"source": source, "front_found": bool(body and body.get("front_found", False)),
                           "front_kind": (body or {}).get("front_kind", "none"),
                           "front_strength": (body or {}).get("front_strength"), "spin_sd_deg": None}
    return c


def top_sensitivity(c, feats, top_below_pinhole_mm: float) -> dict | None:
    """How the body read on the robot-top plane moves with that plane's
    depth below the pinhole: ``radius_mm_per_100mm``, ``centre_mm_per_100mm``
    (how far the circle's centre moves) and, with a front on both sides,
    ``front_deg_per_100mm``; None when the outline does not reach the plane
    50 mm either side."""
    ex = post_exclusion(feats)
    lo, hi = (body_on_plane(c, feats.body["outline_px"], top_below_pinhole_mm + d, ex, refine=False)
              for d in (-50.0, 50.0))
    if lo is None or hi is None:
        return None
    out = {"radius_mm_per_100mm": float(hi["radius_mm"] - lo["radius_mm"]),
           "centre_mm_per_100mm": float(math.hypot(hi["cx"] - lo["cx"], hi["cy"] - lo["cy"]))}
    if hi["front_found"] and lo["front_found"]:
        out["front_deg_per_100mm"] = float((hi["front_deg"] - lo["front_deg"] + 180.0) % 360.0 - 180.0)
    return out


def top_source(assumed: bool, from_radius_mm: float | None = None) -> str:
    """Where the robot top's depth came from, for ``robot_top['source']``:
    assumed, given, or found from the body radius ``from_radius_mm``."""
    if from_radius_mm is not None:
        return f"from the body radius {float(from_radius_mm):g} mm"
    return "assumed (catamap's default)" if assumed else "given"


def robot_top_record(c, feats, top_below_pinhole_mm: float, assumed: bool, source: str, mid=None) -> dict:
    """``ps.derived["robot_top"]``: the depth used, whether assumed and where
    it came from, the body's radius it implies (``mid``, the body on the
    plane at that depth; read here when None) and :func:`top_sensitivity`."""
    out = {"top_below_pinhole_mm": float(top_below_pinhole_mm), "assumed": bool(assumed), "source": source}
    if mid is None:
        mid = body_on_plane(c, feats.body["outline_px"], top_below_pinhole_mm, post_exclusion(feats), refine=False)
    sens = top_sensitivity(c, feats, top_below_pinhole_mm)
    if sens is None or mid is None:
        return out
    out["implied_radius_mm"] = float(mid["radius_mm"])
    if not mid["front_found"]:
        sens.pop("front_deg_per_100mm", None)
    return {**out, **sens}


def _record_solved(base, c, feats, ps, vp) -> None:
    """The solved keys and the observations they reproduce, into ``ps``."""
    rim, lens = feats.rim, feats.lens_seen()
    for key in SOLVED_KEYS + (TILT_KEYS if vp is not None else ()):
        if lens is None and key.startswith("mirror.axis_offset"):
            continue
        start = "thin lens start mtf = f (1 + G/B) - depth, then " if key == "mirror.apex_height_mm" else ""
        seen = {"mirror": ", the meeting point of the posts seen in the mirror",
                "direct": ", posts' vanishing point"}.get(posts_seen(feats.posts), "") if vp else ""
        formula = start + "Gauss-Newton: predicted rim circle, lens centre" + seen + " = measured"
        ps.set(key, c.get(key), _SOURCES[key], formula, base.get(key))
    pred = predict_rim_lens(c, with_vanishing=vp is not None, lens_guess=tuple(lens["center_px"]) if lens else None,
                            mirror_posts_deg=vanishing_azimuths(c, feats.posts) if vp is not None else None)
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]] + (list(lens["center_px"]) if lens else [])
    if vp is not None and lens is not None:
        obs += list(vp)
    for i, o in enumerate(obs):
        ps.constraints[_OBSERVATION_NAMES[i]] = {"measured_px": float(o), "predicted_px": float(pred[i])}


def _centre_from_body(base, c, feats, ps, top_below_pinhole_mm):
    """The robot centre offset from the circle through the body outline;
    returns (calibration, the body on the plane or None)."""
    bp = body_on_plane(c, feats.body["outline_px"], top_below_pinhole_mm, post_exclusion(feats))
    if bp is not None and "front" in ps.derived and ps.derived["front"]["source"] == "body front":
        # two models of the same front that disagree: the outline is not the shape
        # either assumes, and the heading is uncertain by about their gap
        ps.derived["front"]["spin_sd_deg"] = math.hypot(bp["heading_sd_deg"] or 0.0, bp["model_gap_deg"] or 0.0)
    if bp is not None and abs(bp["cx"]) < 1000 and abs(bp["cy"]) < 1000:
        ox0, oy0 = c.robot.center_offset_mm
        ox, oy = ox0 + bp["cx"], oy0 + bp["cy"]
        c = c.with_values({"robot.center_offset_mm": [ox, oy]})
        for i, val in enumerate((ox, oy)):
            ps.set(f"robot.center_offset_mm[{i}]", val, "body outline",
                   "centre of the circle through the outline on the robot-top plane (front modelled)",
                   base.robot.center_offset_mm[i])
    return c, bp


def parameters_from_features(base: Calibration, feats: Features, solve_alpha: bool = True,
                             top_below_pinhole_mm: float | None = None,
                             front_deg: float | None = None,
                             body_radius_mm: float | None = None,
                             hold_optics: bool = False) -> tuple[ParameterSet, Calibration]:
    """The ParameterSet and the calibration the features give.

    Parameters
    ----------
    base : Calibration
        The start; the keys the image cannot give are kept.
    feats : Features
        The frame's rim, lens, body and posts.
    solve_alpha : bool
        Find the sensor spin: from ``front_deg`` if given, else from the
        body's front when one is found, else held at 0 (the top of the image
        is the front, MODEL.md); False keeps the base's spin.
    top_below_pinhole_mm : float, optional
        The robot top's plane below the pinhole, mm; None assumes
        TOP_BELOW_PINHOLE_MM (250).  ``ps.derived["robot_top"]`` says which,
        the body radius it implies and the centre's and the front's shift
        per 100 mm of it.
    front_deg : float, optional
        The robot's front as an image angle (README's image degrees), given
        by the user: it overrides the body's front.
    body_radius_mm : float, optional
        The robot top's measured radius (its round part), mm: without
        ``top_below_pinhole_mm``, the top's height is then estimated as the
        plane on which the outline's circle has that radius
        (:func:`catamap.calibrate.body_plane.top_from_body_radius`).
    hold_optics : bool
        The base's optics come from a calibration (boards seen through the
        mirror): no thin lens, no rim + lens solve; only the spin and the
        robot centre from the image.

    Returns
    -------
    (ParameterSet, Calibration)
        ``ps.derived`` also holds the image positions the calibration
        implies (:func:`derive_image_positions`).
    """
    ps = ParameterSet()
    assumed = top_below_pinhole_mm is None
    top = TOP_BELOW_PINHOLE_MM if assumed else float(top_below_pinhole_mm)
    rim, lens, body, posts = feats.rim, feats.lens_seen(), feats.body, feats.posts
    tl = thin_lens(rim["radius_px"], base)
    ps.derived["thin_lens"] = tl
    c = base
    jac: dict = {}
    if not hold_optics:
        c = base.with_values({"mirror.apex_height_mm": float(np.clip(tl["mtf_mm"], 20.0, 1000.0))})
        c, _, _ = solve_rim_lens(c, rim, lens, posts=posts, jacobian=jac)
    has_body = bool(body is not None and body.get("outline_px"))
    if solve_alpha:
        c = _spin_from_front(base, c, feats, ps, jac, top, front_deg, hold_optics)
    if not hold_optics:
        _record_solved(base, c, feats, ps, tilt_vanishing_point(posts, lens))
    from_radius = None
    if has_body and assumed and body_radius_mm is not None:
        est = top_from_body_radius(c, body["outline_px"], float(body_radius_mm), post_exclusion(feats))
        if est is not None:
            top, assumed, from_radius = est, False, float(body_radius_mm)
    if has_body:
        c, bp = _centre_from_body(base, c, feats, ps, top)
        ps.derived["robot_top"] = robot_top_record(c, feats, top, assumed, top_source(assumed, from_radius), bp)
    derive_image_positions(c, feats, ps, top)
    return ps, c


def derive_image_positions(calib: Calibration, feats: Features, ps: ParameterSet,
                           top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> None:
    """Fill ``ps.derived`` with the image positions a calibration implies:
    the lens centre (the apex's image, px), the robot centre (px) and
    heading (degrees) on the robot-top plane (from the body outline), and
    the posts' angles about that lens centre.  Called again after a
    field-line fit."""
    body, posts = feats.body, feats.posts
    if body is not None and body.get("outline_px"):
        bp = body_on_plane(calib, body["outline_px"], top_below_pinhole_mm, post_exclusion(feats))
        if bp is not None:
            ps.derived["body_on_top_plane"] = bp
            try:
                rc, hd = robot_in_image(calib, bp, body["center_px"], top_below_pinhole_mm)
                ps.derived["robot_center_px"] = rc
                ps.derived["heading_deg"] = hd
            except Exception:  # noqa: BLE001 - a report figure, not a result
                pass
    ps.derived["lens_center_px"] = list(analysis.lens_centre_in_image(calib))
    if posts:
        ps.derived["posts"] = post_angles_about(posts, ps.derived["lens_center_px"])


def features_dict(feats: Features, ps: ParameterSet | None = None) -> dict:
    """The FEATURES.json document.  With a ParameterSet (from a calibration),
    ``lens.center_px`` is the mirror apex's image the calibration implies
    (the measured reflection centre kept as ``lens.reflection_center_px``),
    ``body.center_px`` and ``body.heading_deg`` are the robot centre's image
    and heading on the robot-top plane (the outline-only values kept as
    ``body.outline_center_px`` and ``body.outline_heading_deg``),
    ``body.spin_source`` says where the spin came from, and the posts'
    angles are about that lens centre.  ``body.front_found`` is always there
    (False: no front, the heading is the top of the image)."""
    d = feats.to_dict()
    if ps is None:
        d["derived_through_calibration"] = False
        return d
    dv = ps.derived
    if d.get("lens") and "lens_center_px" in dv:
        d["lens"]["reflection_center_px"] = d["lens"]["center_px"]
        d["lens"]["center_px"] = [round(float(x), 4) for x in dv["lens_center_px"]]
    if d.get("body") and "robot_center_px" in dv:
        d["body"]["outline_center_px"] = d["body"]["center_px"]
        d["body"]["outline_heading_deg"] = d["body"]["heading_deg"]
        d["body"]["center_px"] = [round(float(x), 4) for x in dv["robot_center_px"]]
        d["body"]["heading_deg"] = round(float(dv["heading_deg"]) % 360.0, 4)
    if d.get("body") and "front" in dv:
        d["body"]["spin_source"] = dv["front"]["source"]     # body front, user's front or held at 0
    if d.get("body") and "robot_top" in dv:
        d["body"]["robot_top"] = jsonable(dv["robot_top"])    # the plane it was read on, and what that does
    if dv.get("posts"):
        d["posts"] = jsonable(dv["posts"])
    d["derived_through_calibration"] = True
    return d

