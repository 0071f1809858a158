"""The verdict on a calibration: is the evidence the tool has enough to trust it?

A field-line fit always returns numbers; this module says whether they can
be believed, from what the fit itself shows (no truth needed):

- the residuals: the median distance of the line pixels to the field's
  lines, in image pixels, and the share of them that lies within 1 px of a
  line (the share the model *explains*; a wrong field or a wrong pose leaves
  most of them far from every line even when the median is small);
- the parameters: how far the fit moved each one from its start, in units
  of its prior spread (half MODEL.md's knock range); a fit that needs a
  knock of several ranges to explain the lines has explained something
  else (a wrong field scale is absorbed by the mirror height);
- the recall: the share of the field's lines in view that the image shows
  at the fitted pose (a model with lines where the carpet has none);
- the coverage: the azimuth sectors and the range the explained pixels
  reach; the map beyond the last explained range is an extrapolation, and
  with the mirror unknown so is the map inside the nearest (the mirror's
  inner zone, which maps the ground near the robot, is then fitted by no
  line: only the conic's shape carries it there);
- the robot frame: where the sensor spin came from (the body's front, the
  user, the motion, or the convention of the image's top), and its
  uncertainty turned into a map error at 1 m, against the resolution there,
  alone and together with the map error the fit's covariance leaves there.

The thresholds are set from the meaning of the quantities (one pixel, the
prior's spread, the resolution), not from any frame; their measured
separation of good from bad fits is in ``bench/selfcal_stress.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from catamap.calibrate.body_plane import TOP_DEPTH_SIGMA_MM
from catamap.calibrate.field_fit import FitResult
from catamap.detect.lines import LinePixels
from catamap.maps import analysis
from catamap.model import project
from catamap.model.geometry import CalibrationLike
from catamap.model.presets import KNOCK_RANGES
from catamap.synth.field import Field, robot_from_field

# the limits, in their own units
MAX_MEDIAN_PX = 1.0            # the line pixels' median distance to the lines
MIN_EXPLAINED = 0.5            # share of the line pixels within EXPLAINED_PX of a line
EXPLAINED_PX = 1.0
MAX_PRIOR_SIGMAS = 4.0         # a parameter's move from its start, in prior spreads
MIN_SECTORS = 8                # of 12 azimuth sectors of 30 degrees with explained pixels
MIN_SECTOR_POINTS = 5
MIN_RANGE_MM = 2000.0          # the explained pixels must reach at least this far
MAX_NEAR_MM = 2000.0           # ... and, the mirror unknown, come at least this near (the 1 and 2 m rows)
MIN_RECALL = 0.7               # share of the field's lines in view (0.5 to 5 m) that were seen
RECALL_PX = 2.0                # "seen": a line pixel within this distance of the line's image
NO_FRONT_SPIN_DEG = KNOCK_RANGES["camera.ccd_rotation_deg[0]"][1]   # a spin nothing measured is off by up to this
# a centre nothing measured is off by up to this each way (MODEL.md's knock range)
CENTRE_KNOCK_MM = KNOCK_RANGES["robot.center_offset_mm[0]"][1]
# a body read this near the mirror axis's foot (mm) is concentric with the mirror: a knock leaves a top on
# the chassis up to CENTRE_KNOCK_MM off it each way; the outline's centre is read to about a millimetre
CONCENTRIC_MM = 1.5
MAX_RIM_ANGLE_DEG = 45.0       # a pinhole lens that sees the rim wider than this is a fisheye (MODEL.md's is not)


@dataclass
class Verdict:
    """The verdict: ``ok`` (the evidence supports the calibration) or not,
    the reasons when not, notes that do not make it doubtful, and the
    evidence itself (numbers, JSON-ready)."""

    ok: bool
    reasons: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    evidence: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        """``"good"`` or ``"doubtful"``."""
        return "good" if self.ok else "doubtful"

    def summary(self) -> str:
        """One line: the status and, when doubtful, why."""
        if self.ok:
            return "verdict: good (" + _evidence_line(self.evidence) + ")"
        return "verdict: doubtful: " + "; ".join(self.reasons)

    def to_dict(self) -> dict:
        """The verdict as a document (for the calibration file and the report)."""
        return {"status": self.status, "reasons": list(self.reasons), "notes": list(self.notes),
                "evidence": self.evidence}


def _evidence_line(ev: dict) -> str:
    parts = []
    if "median_residual_px" in ev:
        parts.append(f"median residual {ev['median_residual_px']:.2f} px")
    if "explained_share" in ev:
        parts.append(f"{100 * ev['explained_share']:.0f} % of {ev['line_pixels']} line pixels on the lines")
    if "explained_range_mm" in ev:
        parts.append(f"lines seen to {ev['explained_range_mm'] / 1000:.1f} m")
    return ", ".join(parts)


def robust_residual(fit: FitResult) -> float:
    """Mean bounded cost e^2 / (1 + e^2) of the fit's line pixels (e in px):
    0 when every pixel lies on a line, 1 when none does."""
    e = np.concatenate([np.asarray(r, float) for r in fit.residuals_px]) if fit.residuals_px else np.zeros(0)
    e = np.where(np.isfinite(e), e, 1e6)
    return float(np.mean(e * e / (1.0 + e * e))) if e.size else 1.0


def residual_evidence(fit: FitResult) -> dict:
    """Residual, coverage and parameter evidence of a field fit.

    Returns
    -------
    dict
        ``line_pixels``, ``median_residual_px``, ``p90_residual_px``,
        ``explained_share`` (within EXPLAINED_PX), ``sectors_covered`` (of
        12), ``explained_range_mm`` (95th percentile of the explained
        pixels' range), ``explained_near_mm`` (their 5th percentile; None
        when none is explained),
        ``largest_move`` ({key, prior_sigmas}) and
        ``determined`` (the keys the data determined).
    """
    e = np.concatenate([np.asarray(r, float) for r in fit.residuals_px]) if fit.residuals_px else np.zeros(0)
    rng = np.concatenate([np.asarray(r, float) for r in fit.ranges_mm]) if fit.ranges_mm else np.zeros(0)
    az = np.concatenate([np.asarray(a, float) for a in fit.azimuth_rad]) if fit.azimuth_rad else np.zeros(0)
    e = np.where(np.isfinite(e), e, np.inf)
    near = e < EXPLAINED_PX
    ok_az = near & np.isfinite(az)
    sector = np.floor((az[ok_az] % (2 * math.pi)) / (math.pi / 6)).astype(int) % 12
    counts = np.bincount(sector, minlength=12)
    moves = [(p["key"], (p["value"] - p["start"]) / p["prior_sigma"]) for p in fit.params if p["prior_sigma"] > 0]
    worst = max(moves, key=lambda kv: abs(kv[1])) if moves else ("", 0.0)
    finite = e[np.isfinite(e)]
    return {
        "line_pixels": int(e.size),
        "median_residual_px": round(float(np.median(e)), 4) if e.size else math.inf,
        "p90_residual_px": round(float(np.percentile(finite, 90)), 4) if finite.size else math.inf,
        "explained_share": round(float(near.mean()), 4) if e.size else 0.0,
        "sectors_covered": int((counts >= MIN_SECTOR_POINTS).sum()),
        "explained_range_mm": round(float(np.percentile(rng[near & np.isfinite(rng)], 95)), 1)
        if (near & np.isfinite(rng)).any() else 0.0,
        "explained_near_mm": round(float(np.percentile(rng[near & np.isfinite(rng)], 5)), 1)
        if (near & np.isfinite(rng)).any() else None,
        "largest_move": {"key": worst[0], "prior_sigmas": round(float(worst[1]), 3)},
        "determined": [p["key"] for p in fit.params if p["determined"]],
    }


def line_recall(calib: CalibrationLike, pose: tuple, field: Field, lines: LinePixels, mask: np.ndarray,
                range_mm: tuple = (500.0, 5000.0), step_mm: float = 50.0) -> dict:
    """How much of the field's lines in view the image shows at the fitted pose.

    The field's line centres every ``step_mm``, within ``range_mm`` of the
    robot, are projected into the image (catamap.model.project); of those
    that land in the mask, the share with a detected line pixel within
    RECALL_PX.  The converse of the explained share: a field model with
    lines that are not on the carpet (a wrong size, a wrong pose) predicts
    lines where the image has none.

    Returns
    -------
    dict
        ``recall`` (0..1, None with no line in view) and ``predicted`` (how
        many line points were in view).
    """
    P = field.sample_centre_points(step_mm)
    x, y = robot_from_field(pose, P[:, 0], P[:, 1])
    r = np.hypot(x, y)
    sel = (r > range_mm[0]) & (r < range_mm[1])
    u, v, st = project.pixel_from_ground(calib, x[sel], y[sel])
    m = np.asarray(mask) > 0
    ok = (st == 0) & np.isfinite(u) & np.isfinite(v)
    ui = np.clip(np.rint(np.where(ok, u, 0)).astype(int), 0, m.shape[1] - 1)
    vi = np.clip(np.rint(np.where(ok, v, 0)).astype(int), 0, m.shape[0] - 1)
    ok &= m[vi, ui]
    if not ok.any() or len(lines) == 0:
        return {"recall": None, "predicted": int(ok.sum())}
    d, _ = cKDTree(np.c_[lines.u_px, lines.v_px]).query(np.c_[u[ok], v[ok]])
    return {"recall": round(float(np.mean(d < RECALL_PX)), 4), "predicted": int(ok.sum())}


def spin_evidence(source: str, sigma_deg: float | None, resolution_1m_mm: float | None,
                  top_gap_deg: float | None = None) -> dict:
    """Where the sensor spin came from and what its uncertainty does to the
    map: ``source`` (``"front"``, ``"user"``, ``"heading"``, ``"motion"``,
    ``"image-top"``: no front found; ``"front-unread"``: a front in the
    image that no spin search could place on the robot-top plane),
    ``sigma_deg`` and ``error_at_1m_mm`` = 1000 mm x
    sigma (rad), beside the resolution at 1 m; ``top_gap_deg``: how far the
    front turns between the robot top's two builds (square to the mirror
    axis, as read, or level with the ground), a part of sigma."""
    out = {"source": source, "sigma_deg": None if sigma_deg is None else round(float(sigma_deg), 4)}
    if top_gap_deg is not None:
        out["top_plane_gap_deg"] = round(float(top_gap_deg), 4)
    if sigma_deg is not None:
        out["error_at_1m_mm"] = round(1000.0 * math.radians(float(sigma_deg)), 2)
    if resolution_1m_mm is not None:
        out["resolution_1m_mm"] = round(float(resolution_1m_mm), 2)
    return out


def centre_evidence(source: str, offset_mm, resolution_1m_mm: float | None,
                    top_sigma_mm: float | None = None) -> dict:
    """Where the robot centre came from: ``"body"`` (the circle through the
    body's outline on the robot-top plane), ``"concentric"`` (that circle on
    the mirror axis, within CONCENTRIC_MM: what a top carried by the
    mirror's mount shows whatever the robot's centre), ``"none"`` (no body
    outline: the base's centre) or ``"user"``; ``offset_mm`` the centre's
    offset from the mirror axis's foot, beside the resolution at 1 m;
    ``top_sigma_mm``, the centre's one-sigma error from the robot top's
    assumed depth (the circle moves with the plane it is read on; None when
    the depth was given or the centre not read from the body)."""
    out = {"source": source, "offset_mm": [round(float(x), 2) for x in offset_mm]}
    if resolution_1m_mm is not None:
        out["resolution_1m_mm"] = round(float(resolution_1m_mm), 2)
    if top_sigma_mm is not None and math.isfinite(top_sigma_mm):
        out["top_sigma_mm"] = round(float(top_sigma_mm), 2)
    return out


def judge(fit: FitResult | None, spin: dict | None = None, field_name: str | None = None,
          field_choice: dict | None = None, recall: dict | None = None,
          determinacy: dict | None = None, map_sigma: list | None = None,
          mirror_unknown: bool = False, centre: dict | None = None) -> Verdict:
    """The verdict on a calibration from its field fit's evidence.

    Parameters
    ----------
    fit : the field fit (None when no field was given: the calibration rests
        on the features alone, which is recorded as a note)
    spin : :func:`spin_evidence` of the sensor spin, optional
    field_name : the field model fitted, for the messages
    field_choice : ``--field auto``'s record (fields tried, best, runner-up)
    recall : :func:`line_recall` at the fitted pose, optional
    determinacy : catamap.calibrate.unknown_mirror.determinacy, optional:
        other fits that explain the lines as well, and how far their maps
        lie from the kept one at 1 m; with an asphere kept, its
        ``profile_spread`` (unknown_mirror.profile_spread): how far the
        conic's map lies from it at 1, 2 and 3 m
    map_sigma : catamap.calibrate.map_sigma.map_sigma_by_distance, optional:
        the map's one-sigma error that the fit's covariance leaves, by distance
    mirror_unknown : the fit fitted the mirror's profile (the map inside the
        nearest explained lines is then an extrapolation)
    centre : :func:`centre_evidence` of the robot centre, optional

    Returns
    -------
    Verdict
    """
    v = Verdict(ok=True)
    if fit is None:
        v.notes.append("no field given: the mirror height, the ground tilt and the optics are the base's")
    else:
        ev = residual_evidence(fit)
        v.evidence.update(ev)
        _judge_residuals(v, ev, field_name or "the field")
        # (no pixel explained at all is the explained share's reason already)
        if mirror_unknown and fit.calib is not None:
            _note_lens_width(v, fit.calib)
        if mirror_unknown and ev["explained_near_mm"] is not None and ev["explained_near_mm"] > MAX_NEAR_MM:
            v.reasons.append(f"with the mirror unknown, the explained lines come no nearer than "
                             f"{ev['explained_near_mm'] / 1000:.1f} m: no line fits the mirror's inner zone, so the "
                             "map nearer the robot is an extrapolation (add a frame with lines near the robot)")
    if recall is not None:
        v.evidence["line_recall"] = recall
        if recall["recall"] is not None and recall["recall"] < MIN_RECALL:
            v.reasons.append(f"only {100 * recall['recall']:.0f} % of {field_name or 'the field'}'s lines in view "
                             "were found in the image: the model has lines where the carpet shows none (a wrong "
                             "field, a wrong pose, or robots or people standing on the lines)")
    if spin is not None:
        v.evidence["spin"] = spin
        _judge_spin(v, spin)
    if centre is not None:
        v.evidence["centre"] = centre
        _judge_centre(v, centre)
    if determinacy is not None:
        v.evidence["determinacy"] = determinacy
        spread, res = determinacy.get("spread_1m_mm"), determinacy.get("resolution_1m_mm")
        if spread is not None and res is not None and spread > res:
            v.reasons.append(f"another fit explains the lines as well but its map lies {spread:.0f} mm from this "
                             f"one at 1 m, more than the resolution there ({res:.0f} mm): one frame does not pin "
                             "this mirror down (add a frame from another pose, boards or a ring mat)")
        _judge_profile_spread(v, determinacy.get("profile_spread") or [])
    if map_sigma is not None:
        v.evidence["map_sigma"] = [{k: _rounded(x) for k, x in row.items()} for row in map_sigma]
        _judge_map_sigma(v, map_sigma)
        _judge_sum_at_1m(v, spin, centre, map_sigma)
    if field_choice is not None:
        v.evidence["field_choice"] = field_choice
        if field_choice.get("ambiguous"):
            v.notes.append(f"field {field_choice['best']} chosen over {field_choice['runner_up']} by a small "
                           f"margin ({field_choice['margin']:.3f})")
    v.ok = not v.reasons
    return v


def _note_lens_width(v: Verdict, calib) -> None:
    # one frame's lines draw the same radial curve with a 0.4 mm lens a few mm from a flatter mirror:
    # the map stands, the optics in the file are not a lens one mounts (docs/decisions.md)
    try:
        rim_px = analysis.rim_in_image(calib, n=48)["radius_px"]
    except (ValueError, ArithmeticError):
        return
    angle = math.degrees(math.atan(rim_px * calib.camera.pixel_pitch_mm[0] / calib.camera.focal_mm))
    v.evidence["rim_angle_deg"] = round(angle, 1)
    if angle > MAX_RIM_ANGLE_DEG:
        v.notes.append(f"the fitted lens sees the mirror's rim {angle:.0f} deg from its axis (focal length "
                       f"{calib.camera.focal_mm:.2f} mm, the mirror's apex {calib.mirror.apex_height_mm:.1f} mm "
                       "from the pinhole): no pinhole lens is that wide. The lines draw the same map with this "
                       "set-up as with a plausible one, so the map is what they give, but the optics in the file "
                       "are not the robot's (calibrate them with catamap boards, then --hold-optics)")


def _judge_residuals(v: Verdict, ev: dict, field_name: str) -> None:
    if ev["line_pixels"] == 0:
        v.reasons.append("no line pixels were fitted")
        return
    if ev["explained_share"] < MIN_EXPLAINED:
        v.reasons.append(f"only {100 * ev['explained_share']:.0f} % of the line pixels lie within "
                         f"{EXPLAINED_PX:g} px of {field_name}'s lines: the field model does not fit them "
                         "(wrong field, or a wrong pose)")
    if ev["median_residual_px"] > MAX_MEDIAN_PX:
        v.reasons.append(f"the line pixels' median distance to the lines is {ev['median_residual_px']:.2f} px "
                         f"(more than {MAX_MEDIAN_PX:g} px)")
    move = ev["largest_move"]
    if abs(move["prior_sigmas"]) > MAX_PRIOR_SIGMAS:
        v.reasons.append(f"the fit moved {move['key']} by {move['prior_sigmas']:+.1f} times its prior spread "
                         "to explain the lines (wrong field scale, or a wrong start)")
    if ev["sectors_covered"] < MIN_SECTORS:
        v.reasons.append(f"lines explained in only {ev['sectors_covered']} of 12 directions around the robot")
    if ev["explained_range_mm"] < MIN_RANGE_MM:
        v.reasons.append(f"the explained lines reach only {ev['explained_range_mm'] / 1000:.1f} m: the map "
                         "beyond is an extrapolation")


def _judge_spin(v: Verdict, spin: dict) -> None:
    if spin["source"] in ("image-top", "front-unread"):
        # nothing measured the spin: it is off by whatever the sensor was knocked
        reach = 1000.0 * math.radians(NO_FRONT_SPIN_DEG)
        res = spin.get("resolution_1m_mm")
        what = ("no front found on the robot's body" if spin["source"] == "image-top" else
                "the body's front, seen in the image, could not be read on the robot-top plane (its heading "
                "there did not settle as the spin changed)")
        say = (f"{what}, so nothing measures the sensor spin: it is held at the "
               f"base's (0 puts the robot's front at the top of the image), and a knock turns the sensor by up to "
               f"{NO_FRONT_SPIN_DEG:g} deg, {reach:.0f} mm at 1 m")
        hint = "give --front-deg (90: the top of the image), --heading-deg or --front-from-motion"
        if res is not None and reach > res:
            v.reasons.append(f"{say}, more than the resolution there ({res:.0f} mm): {hint}")
        else:
            v.notes.append(f"{say}: {hint}")
        return
    err, res = spin.get("error_at_1m_mm"), spin.get("resolution_1m_mm")
    if err is not None and res is not None and err > res:
        why = ""
        gap = spin.get("top_plane_gap_deg")
        if gap is not None and abs(gap) >= 0.5 * spin["sigma_deg"]:
            why = (f" ({abs(gap):.2f} deg of it the robot's top: read square to the mirror axis, its front turns "
                   f"by that much read level with the ground at this ground tilt, and one frame cannot tell "
                   f"the two builds apart; --heading-deg or --front-from-motion, which take the spin from the "
                   f"field, settle it)")
        v.reasons.append(f"the sensor spin from the {spin['source']} is uncertain by {spin['sigma_deg']:.2f} deg, "
                         f"{err:.0f} mm at 1 m, more than the resolution there ({res:.0f} mm){why}")


def _judge_centre(v: Verdict, centre: dict) -> None:
    given = "--center-offset-mm DX DY, measured on the robot (0 0 if its centre is on the mirror axis)"
    res = centre.get("resolution_1m_mm")
    if centre["source"] == "body":
        # the body's circle, read on a plane at an assumed depth, moves with it
        top = centre.get("top_sigma_mm")
        if top is not None and res is not None and top > res:
            v.reasons.append(f"the robot top's depth below the pinhole was assumed, and the body's centre read on it "
                             f"is uncertain by {top:.1f} mm for {TOP_DEPTH_SIGMA_MM:g} mm of depth, more than the "
                             f"resolution at 1 m ({res:.0f} mm): give --body-radius-mm (the top's measured radius) or "
                             f"--top-below-pinhole-mm, or {given}")
        return
    if centre["source"] not in ("concentric", "none"):
        return
    # the spin's rule when nothing measured it: the knock's reach against the resolution
    reach = math.hypot(CENTRE_KNOCK_MM, CENTRE_KNOCK_MM)
    if centre["source"] == "concentric":
        what = (f"the body's outline is centred on the mirror axis ({math.hypot(*centre['offset_mm']):.1f} mm off "
                "it), as a robot top carried by the mirror's mount is whatever the robot's centre, so the body does "
                "not measure the robot centre")
    else:
        what = "no body outline was found, so nothing measures the robot centre: it is the base's"
    say = (f"{what}; a knock moves the centre by up to {CENTRE_KNOCK_MM:g} mm each way, {reach:.0f} mm at every "
           "distance")
    if res is not None and reach > res:
        v.reasons.append(f"{say}, more than the resolution at 1 m ({res:.0f} mm): give {given}")
    else:
        v.notes.append(f"{say}: give {given}")


def _worst_beyond_resolution(rows: list, key: str) -> dict | None:
    """Of the rows (by distance) whose ``key`` (mm) exceeds their resolution, the one that does most, or None."""
    over = [w for w in rows if w[key] > w["resolution_mm_per_px"]]
    return max(over, key=lambda w: w[key] / w["resolution_mm_per_px"]) if over else None


def _judge_profile_spread(v: Verdict, rows: list) -> None:
    # the determinacy's rule for the profile: the asphere kept, the conic beaten on the same lines
    w = _worst_beyond_resolution(rows, "spread_mm")
    if w is not None:
        v.reasons.append(f"the even asphere kept and the conic fitted to the same lines map "
                         f"{w['spread_mm']:.0f} mm apart at {w['r_mm'] / 1000:.0f} m, more than the resolution "
                         f"there ({w['resolution_mm_per_px']:.0f} mm): one frame does not pin this mirror's shape "
                         "(add a frame from another pose, boards or a ring mat)")


def _judge_map_sigma(v: Verdict, rows: list) -> None:
    # the same rule as the spin's: one sigma beyond the resolution is doubtful
    w = _worst_beyond_resolution(rows, "sigma_mm")
    if w is not None:
        v.reasons.append(f"the lines in view pin the map only to {w['sigma_mm']:.1f} mm at {w['r_mm'] / 1000:.0f} m "
                         f"(one sigma), more than the resolution there ({w['resolution_mm_per_px']:.1f} mm): "
                         "too few directions or distances with lines (add a frame from another pose)")


def _judge_sum_at_1m(v: Verdict, spin: dict | None, centre: dict | None, rows: list) -> None:
    # the spin is read from the body after the fit, which holds it, and the centre from the body on a
    # plane of assumed depth: independent errors, which add in quadrature at 1 m; each within the
    # resolution can still leave the map beyond it
    at_1m = [w for w in rows if w["r_mm"] == 1000.0]
    if not at_1m or not math.isfinite(at_1m[0]["sigma_mm"]):
        return
    res = at_1m[0]["resolution_mm_per_px"]
    parts = []
    if spin is not None and spin.get("error_at_1m_mm") is not None:
        parts.append((f"the sensor spin from the {spin['source']}", spin["error_at_1m_mm"]))
    parts.append(("the fit's parameters", at_1m[0]["sigma_mm"]))
    if centre is not None and centre.get("top_sigma_mm") is not None:
        parts.append(("the robot centre on the top's assumed depth", centre["top_sigma_mm"]))
    total = math.hypot(*(x for _, x in parts))
    if len(parts) > 1 and all(x <= res for _, x in parts) and total > res:
        named = [f"{what} ({x:.1f} mm{' at 1 m' if k == 0 else ''})" for k, (what, x) in enumerate(parts)]
        v.reasons.append(f"{', '.join(named[:-1])} and {named[-1]} together leave the map {total:.1f} mm uncertain "
                         f"at 1 m (one sigma), more than the resolution there ({res:.1f} mm)")


def _rounded(x):
    """A number for the evidence document: floats to 0.01, NaN as None."""
    if isinstance(x, float):
        return round(x, 2) if math.isfinite(x) else None
    return x
