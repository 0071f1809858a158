"""The automatic mode and the field-line refinement: the orchestration above
the fits it calls.

:func:`calibrate` runs the whole chain on one frame (features -> parameters
-> optional field-line fit -> mask -> map); :func:`refine` is the field-line
fit's step of it (line pixels, pose search, the joint fit, the body again),
also usable on its own.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from catamap.calibrate.body_plane import (
    HOLD_OPTICS_TURNS,
    TOP_BELOW_PINHOLE_MM,
    TOP_DEPTH_SIGMA_MM,
    front_spin_spread,
    post_exclusion,
    spin_and_centre_from_body,
    top_from_body_radius,
    top_plane_gap_deg,
)
from catamap.calibrate.errors import StepError
from catamap.calibrate.field_choice import choose_field, screen_fields
from catamap.calibrate.field_fit import FitResult, fit_params
from catamap.calibrate.frames import calibrate_from_frames
from catamap.calibrate.from_features import (
    ParameterSet,
    derive_image_positions,
    features_dict,
    parameters_from_features,
    robot_top_record,
    top_sensitivity,
    top_source,
)
from catamap.calibrate.map_sigma import map_sigma_by_distance
from catamap.calibrate.rim_lens import tilt_vanishing_point
from catamap.calibrate.spin import SpinError, heading_from_motion, pose_in_frame, spin_from_heading
from catamap.calibrate.start import base_for_frame
from catamap.calibrate.unknown_mirror import calibrate_unknown_mirror, warm_for_field_fits
from catamap.calibrate.verdict import CONCENTRIC_MM, Verdict, centre_evidence, judge, line_recall, spin_evidence
from catamap.detect.features import Features, find_features
from catamap.detect.lines import LinePixels, detect_line_pixels
from catamap.detect.mask import mask_from_features
from catamap.maps.distance_map import DistanceMap
from catamap.maps.distance_map import compute_map as compute_distance_map
from catamap.model.calibration import Calibration
from catamap.report.field_fit import report_section
from catamap.synth.field import Field
from catamap.util import workers
from catamap.util.fit2d import wrap_deg


@dataclass
class CalibrationResult:
    """What the automatic mode found in one frame."""

    calib: Calibration
    features: Features
    parameters: ParameterSet
    mask: np.ndarray
    dmap: DistanceMap | None
    timings_ms: dict
    # extra report sections (title, html); the html may be a callable that builds it, only when a report is written
    sections: list = field(default_factory=list)
    field_fit: FitResult | None = None             # the field-line fit's numbers, when it ran
    verdict: Verdict | None = None                 # whether the evidence supports the calibration


class Refinement(NamedTuple):
    """The field-line refinement of one frame's calibration."""

    calib: Calibration
    section: tuple          # (title, html) for the automatic mode's report; the html a callable (see CalibrationResult)
    fit: FitResult          # the fit's poses, parameters and residuals
    recall: dict | None = None   # verdict.line_recall of the first frame at the fitted pose
    determinacy: dict | None = None   # unknown_mirror.determinacy: fits the lines cannot tell apart


def ground_mask(features: Features, calib: Calibration) -> np.ndarray:
    """(H, W) mask of the pixels that see the ground, from the features
    (catamap.detect.mask.mask_from_features)."""
    return mask_from_features(calib.image_size, features_dict(features))


def _frames_of(image, calib, features, extra_images):
    """Images, masks, rims and lens centres of the frame and the extra frames
    (whose features are found with ``calib``)."""
    images, masks, rims, lenses = [], [], [], []
    for img, feats in [(image, features)] + [(im, None) for im in extra_images]:
        feats = feats if feats is not None else find_features(img, calib)
        rim = feats.rim
        lens = feats.lens_seen()
        images.append(img)
        masks.append(ground_mask(feats, calib))
        rims.append((float(rim["center_px"][0]), float(rim["center_px"][1]), float(rim["radius_px"])))
        lenses.append((float(lens["center_px"][0]), float(lens["center_px"][1])) if lens else None)
    return images, masks, rims, lenses


def _with_fit_record(calib: Calibration, res: FitResult, field_model: Field) -> Calibration:
    """``calib`` with a ``field_fit`` section: the field, the pose (in ``calib``'s robot frame), the
    residual and the parameters."""
    extra = dict(calib.extra)
    pose = pose_in_frame(calib, res.calib, res.poses[0])
    extra["field_fit"] = {
        "field": field_model.name,
        "pose_mm_deg": [round(pose[0], 1), round(pose[1], 1), round(math.degrees(pose[2]), 3)],
        "median_residual_px": round(res.cost_px["median_px"], 4),
        "parameters": {p["key"]: {"value": round(p["value"], 6), "sigma": round(p["sigma"], 6),
                                  "determined": p["determined"]} for p in res.params},
    }
    return dataclasses.replace(calib, extra=extra)


def refine(image: np.ndarray, calib: Calibration, features: Features, field: Field,
           progress: Callable[[str, float], None] | None = None,
           pose_hint: tuple | None = None, extra_images: tuple | list = (), hold_lens: bool = False,
           top_below_pinhole_mm: float | None = None, spin_from_body: bool = True,
           front_deg: float | None = None, hold_optics: bool = False, valley: bool = True) -> Refinement:
    """Refine an automatic-mode calibration by the field-line fit.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB frame
    calib : the automatic mode's calibration (features -> parameters)
    features : catamap.detect.features.Features of the frame
    field : catamap.synth.field.Field
    progress : callable(step, fraction), optional
    pose_hint : (x_mm, y_mm, heading_rad), optional: the frame's start pose
    extra_images : more frames of the same robot (other poses), fitted
        jointly: their features are found with ``calib``, each gets its pose
    hold_lens : the focal length and radial correction in ``calib`` come
        from a lens calibration: hold them (field_fit.LENS_KEYS)
    top_below_pinhole_mm : the robot top's plane for the body (default
        body_plane.TOP_BELOW_PINHOLE_MM), as the automatic mode used it
    spin_from_body : take the sensor spin from the body's front again after
        the fit (False: the spin came from elsewhere and is kept)
    front_deg : the user's front in the image (image degrees), which the
        spin follows instead of the body's
    hold_optics : the optics in ``calib`` come from a calibration (boards
        seen through the mirror): fit only the ground (field_fit.MOUNTING_KEYS)
        and the poses; the rim and the lens centre, which the optics alone
        fix, are left out
    valley : when no start converges, try starts along the focal length's
        valley the rim leaves (:func:`valley_starts`; not with the lens or
        the optics held, nor after an unknown mirror's fit, which searched it)

    Returns
    -------
    Refinement
        The fitted calibration, a report section (title, html) and the fit
        result with the numbers.

    Raises
    ------
    StepError
        When the line pixels, the pose search or the fit fail on this frame.
    """
    images, masks, rims, lenses = _frames_of(image, calib, features, extra_images)
    hints = [pose_hint] + [None] * len(extra_images) if pose_hint else None
    if hold_optics:
        rims = lenses = None
    # the start's sensor tilt is the posts' (solve_rim_lens), when their vanishing point is seen
    tilt_measured = tilt_vanishing_point(features.posts, features.lens_seen()) is not None
    # a lens or optics calibrated hold the focal length: no valley to search there
    starts = (valley_starts(calib, features, top_below_pinhole_mm, front_deg)
              if valley and not (hold_lens or hold_optics) else ())
    res, lines = calibrate_from_frames(calib, images, masks, field, rims=rims, lenses=lenses,
                                       params=fit_params(hold_lens, hold_optics, tilt_measured), progress=progress,
                                       pose_hints=hints, other_starts=starts)
    out = spin_and_centre_from_body(res.calib, features, top_below_pinhole_mm, front_deg=front_deg,
                                    spin=spin_from_body, turn=HOLD_OPTICS_TURNS and hold_optics)
    out = _with_fit_record(out, res, field)
    # at the fit's own robot frame: the spin and centre read after it turn and move the frame, which
    # the fitted pose does not follow
    recall = line_recall(res.calib, res.poses[0], field, lines[0], masks[0])
    return Refinement(out, ("Field-line fit", functools.partial(report_section, res, image, calib, field)), res,
                      recall)


# the rim's image fixes the focal length against the mirror's height, not
# each: when no start converged, starts this far along that valley (a third
# of MODEL.md's focal range, 4.3 to 4.9 mm, each way)
VALLEY_FOCAL_STEPS_MM = (0.2, -0.2)


def valley_starts(calib: Calibration, features: Features, top_below_pinhole_mm: float | None = None,
                  front_deg: float | None = None) -> Iterator[Calibration]:
    """The automatic mode's calibration again (:func:`parameters_from_features`,
    the mirror's height from the rim, the CCD offset and tilt from the rim
    and the lens) with the focal length moved by VALLEY_FOCAL_STEPS_MM;
    made one at a time, as the fit asks."""
    for step in VALLEY_FOCAL_STEPS_MM:
        yield parameters_from_features(calib.with_values({"camera.focal_mm": calib.camera.focal_mm + step}),
                                       features, top_below_pinhole_mm=top_below_pinhole_mm, front_deg=front_deg)[1]


@dataclass
class Options:
    """What the user tells the automatic mode beyond the frame.

    fields : field models for the field-line fit: none (features only), one,
        or several to choose from (``--field auto``)
    top_below_pinhole_mm : the robot top's plane below the pinhole, mm (None:
        assumed, body_plane.TOP_BELOW_PINHOLE_MM; the report says how much it matters)
    front_deg : the robot's front in the image (image degrees), given
    heading_deg : the robot's heading on the field (degrees), given
    motion_image : a second frame after the robot drove straight forward
    extra_images : more frames from other poses, fitted jointly
    hold_lens : the base's lens comes from a lens calibration
    hold_optics : the base's optics (htf, CCD offset, sensor tilts, C(theta),
        mtf, mirror-axis offset, profile) come from boards seen through the
        mirror: only the ground, the spin, the robot centre and the pose are found
    mirror_unknown : the mirror's shape is unknown: no base, the profile is
        fitted from the frame (catamap.calibrate.unknown_mirror)
    center_offset_mm : the robot centre's offset from the mirror axis's foot
        (mm), measured by the user: taken instead of the body's
    body_radius_mm : the robot top's measured radius (its round part, mm):
        without ``top_below_pinhole_mm``, the top's depth is found as the
        plane on which the body's circle has this radius
    """

    fields: tuple = ()
    top_below_pinhole_mm: float | None = None
    front_deg: float | None = None
    heading_deg: float | None = None
    motion_image: np.ndarray | None = None
    extra_images: tuple = ()
    hold_lens: bool = False
    hold_optics: bool = False
    mirror_unknown: bool = False
    center_offset_mm: tuple | None = None
    body_radius_mm: float | None = None

    def spin_source(self, features: Features) -> str:
        """Where the sensor spin comes from: the user's front, the heading,
        the motion, the body's front, or the image's top (no front)."""
        if self.front_deg is not None:
            return "user"
        if self.heading_deg is not None:
            return "heading"
        if self.motion_image is not None:
            return "motion"
        body = features.body or {}
        return "front" if body.get("front_found", False) else "image-top"


def field_refinement(image, calib, feats, f: Field, opts: Options, spin_from_body: bool, prog=None):
    """The field-line fit on field ``f``: (Refinement, its FitResult)."""
    prog = prog or _no_progress
    if opts.mirror_unknown:
        r = _refine_unknown(image, calib, feats, f, opts, prog, spin_from_body)
    else:
        extra = list(opts.extra_images) + ([opts.motion_image] if opts.motion_image is not None else [])
        r = refine(image, calib, feats, f, prog, extra_images=extra, hold_lens=opts.hold_lens,
                   top_below_pinhole_mm=opts.top_below_pinhole_mm, spin_from_body=spin_from_body,
                   front_deg=opts.front_deg, hold_optics=opts.hold_optics)
    return r, r.fit


def _no_progress(step: str, fraction: float) -> None:
    pass


def _fit_fields(image, calib, feats, opts: Options, prog, spin_from_body: bool):
    """The field-line fit on the user's field, or on the best of several
    (field_choice, their fits shared with the worker process); returns
    (Refinement, field, choice record or None)."""

    def fit_one(f):
        return field_refinement(image, calib, feats, f, opts, spin_from_body, prog)

    def fit_all(fields):
        prog(f"field-line fits on {', '.join(f.name for f in fields)}", 0.5)
        batch = workers.Batch()
        for f in fields:
            batch.add(workers.value_or_message, field_refinement, image, calib, feats, f, opts, spin_from_body)
        return batch.gather()

    if len(opts.fields) == 1:
        r, _ = fit_one(opts.fields[0])
        return r, opts.fields[0], None
    screen = None
    if not opts.mirror_unknown:     # the pose search needs a mapping; an unknown mirror has none yet
        lines = detect_line_pixels(image, ground_mask(feats, calib))

        def screen(fields):
            return screen_fields(calib, lines, fields)

    try:
        f, r, record = choose_field(opts.fields, fit_one, screen, fit_all=fit_all)
    except ValueError as exc:
        raise StepError("field choice", str(exc)) from None
    return r, f, record


def _refine_unknown(image, start: Calibration, feats, field: Field, opts: Options, prog,
                    spin_from_body: bool) -> Refinement:
    """The unknown-mirror fit on one field, as a Refinement (``start``: the
    generic start made from the frame, for the report): the profile and
    everything else from the frame, then the spin and the centre from the
    body (or kept for the user's), and a joint fit with the motion frame
    when there is one."""
    # the fit holds the spin it is given: the front read through the generic start, so
    # that a camera mounted at a turn is fitted turned (the read after the fit then trims it)
    # (turning camera and mirror together: the start's image, rim and lens, stays where it is)
    spin0 = spin_and_centre_from_body(start, feats, opts.top_below_pinhole_mm, front_deg=opts.front_deg,
                                      spin=spin_from_body, turn=True).camera.ccd_rotation_deg[0]
    um = calibrate_unknown_mirror(image, field, features=feats, progress=prog, spin_deg=spin0)
    calib, fit = um.calib, um.fit
    W, H = calib.image_size
    mask = mask_from_features((W, H), features_dict(feats))
    extra = list(opts.extra_images) + ([opts.motion_image] if opts.motion_image is not None else [])
    if extra:
        r = refine(image, calib, feats, field, prog, pose_hint=um.pose, extra_images=extra,
                   top_below_pinhole_mm=opts.top_below_pinhole_mm, spin_from_body=spin_from_body,
                   front_deg=opts.front_deg, valley=False)
        return r
    calib = spin_and_centre_from_body(calib, feats, opts.top_below_pinhole_mm, front_deg=opts.front_deg,
                                      spin=spin_from_body)
    calib = _with_fit_record(calib, fit, field)
    calib = dataclasses.replace(calib, extra={**calib.extra, "unknown_mirror": {
        "profile": um.profile, "search_margin": round(float(um.search["margin"]), 4),
        "scale_vs_search": round(float(um.search["scale_vs_search"]), 4)}})
    n = len(um.lines_uv)
    lines = LinePixels(um.lines_uv[:, 0], um.lines_uv[:, 1], np.ones(n), np.ones(n), np.zeros((n, 2)), np.ones(n))
    recall = line_recall(fit.calib, fit.poses[0], field, lines, mask)     # the fit's frame, as in refine
    return Refinement(calib, ("Field-line fit (unknown mirror)", functools.partial(report_section, fit, image, start,
                                                                                   field)),
                      fit, recall, um.search["determinacy"])


def _spin_from_user(calib: Calibration, fit: FitResult, opts: Options) -> tuple[Calibration, float | None]:
    """The sensor spin from the user's heading or the motion; (calib, sigma_deg)."""
    try:
        if opts.heading_deg is not None:
            calib, _ = spin_from_heading(calib, fit.poses[0][2], math.radians(opts.heading_deg))
            sig = fit.pose_sigma[0][2] if fit.pose_sigma else None
            return calib, None if sig is None else math.degrees(sig)
        if opts.motion_image is not None:
            k = len(fit.poses) - 1     # the motion frame is the last one fitted
            sig = fit.pose_sigma or [None] * len(fit.poses)
            travel, sigma = heading_from_motion(fit.poses[0], fit.poses[k], sig[0], sig[k],
                                                symmetric=bool(fit.ambiguous_poses and fit.ambiguous_poses[0]))
            calib, _ = spin_from_heading(calib, fit.poses[0][2], travel, period_rad=2 * math.pi)
            return calib, sigma
    except SpinError as exc:
        raise StepError("sensor spin", str(exc)) from None
    return calib, None


def _spin_after_fit(start: Calibration, calib: Calibration, fit: FitResult, feats, opts: Options, source: str,
                    sigma: float | None) -> tuple[Calibration, float | None, float | None]:
    """The spin after the field fit (``calib``, from ``start``), its
    uncertainty (deg; ``sigma``: the front's own spread, when known) and the
    part of it from the top's two builds (body_plane.top_plane_gap_deg;
    None unless the spin is the front's)."""
    gap = top_plane_gap_deg(calib, feats, opts.top_below_pinhole_mm) if source == "front" else None
    if source == "front" and opts.mirror_unknown:
        # the front read through the generic start and through the fit: with the mirror
        # unknown, the fit's optics are what the spin's error comes from
        sigma = front_spin_spread([start, calib], feats, opts.top_below_pinhole_mm, gap_deg=gap)
    alpha_features = fit.calib.camera.ccd_rotation_deg[0]     # held through the fit
    calib, user_sigma = _spin_from_user(calib, fit, opts)
    if source == "front" and not opts.mirror_unknown:
        # the front seen through two calibrations (the features' and the fit's):
        # their disagreement is the spin's error that the front's own spread misses
        # and the top's two builds, square to the mirror axis (the one read) or level with the ground:
        # the widest disagreement of the three readings (a level top's spin is the fit's less the gap)
        d, g = wrap_deg(calib.camera.ccd_rotation_deg[0] - alpha_features), gap or 0.0
        sigma = math.hypot(sigma or 0.0, max(abs(d), abs(d - g), abs(g)))
    if source in ("heading", "motion"):
        sigma = user_sigma
        calib = spin_and_centre_from_body(calib, feats, opts.top_below_pinhole_mm, spin=False)
    return calib, sigma, gap


def _resolution_at_1m(calib: Calibration, dmap: DistanceMap | None) -> float | None:
    """The map's median resolution (mm/px) at 0.9 to 1.1 m from the robot."""
    dmap = dmap if dmap is not None else compute_distance_map(calib)
    r = np.hypot(dmap.x_mm, dmap.y_mm)
    ring = (dmap.status == 0) & (r > 900) & (r < 1100) & np.isfinite(dmap.resolution_mm_per_px)
    return float(np.median(dmap.resolution_mm_per_px[ring])) if ring.any() else None


def _check_base_size(image: np.ndarray, base: Calibration) -> None:
    """Raise StepError unless the frame has the base calibration's size:
    the trace's pixel offsets are about the base's image centre, so another
    size would map every pixel through the wrong ray."""
    if np.ndim(image) < 2:
        return
    size = (int(np.shape(image)[1]), int(np.shape(image)[0]))
    if size != tuple(base.image_size):
        raise StepError("base calibration", f"the frame is {size[0]} x {size[1]} px but {base.source or 'the base'} "
                        f"is for {base.image_size[0]} x {base.image_size[1]} px: give a base of the frame's size, "
                        "or none (catamap.calibrate.base_for_frame makes a start for any size)")


def _map_sigma(calib: Calibration, fit: FitResult | None) -> list | None:
    """The map's spread that the fit's covariance leaves (map_sigma_by_distance), None without a fit."""
    if fit is None or fit.param_cov is None:
        return None
    return map_sigma_by_distance(calib, [p["key"] for p in fit.params], fit.param_cov)


def _front_unread(source: str, ps: ParameterSet, alpha_held: float, calib: Calibration) -> bool:
    """Whether the body shows a front in the image that no spin search could
    place on the robot-top plane (the features' nor the fit's): the spin is
    then still the value held (``alpha_held``), and nothing measured it."""
    return (source == "front" and ps.derived.get("front", {}).get("source") == "no front found"
            and calib.camera.ccd_rotation_deg[0] == alpha_held)


def _spin_sigma(ps: ParameterSet) -> float | None:
    """The spin's uncertainty (deg) from the body's front, as the parameters found it."""
    s = ps.derived.get("front", {}).get("spin_sd_deg")
    return None if s is None else float(s)


def calibrate(image: np.ndarray, base: Calibration, progress: Callable[[str, float], None] | None = None,
              compute_map: bool = True,
              field_model: Field | Sequence[Field] | None = None, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
              extra_images: tuple | list = (), hold_lens: bool = False,
              options: Options | None = None, features_uncalibrated: Features | None = None) -> CalibrationResult:
    """Features, parameters, mask and map from one frame (the chapter's full
    automatic mode), and the verdict on them.

    ``progress(step, fraction)`` is called between steps.  With
    ``field_model`` (one Field, or several to choose from), :func:`refine`
    refines the result, jointly over ``extra_images`` (frames of the same
    robot from other poses) if given, holding the base's focal length and
    radial correction with ``hold_lens`` (the base comes from a lens
    calibration).  ``options`` (:class:`Options`) carries everything at
    once and wins over the separate keywords.  ``features_uncalibrated``:
    the frame's ``find_features(image, None)``, if the caller has them (an
    unknown mirror's features are those).
    """
    if options is None:
        fields = () if field_model is None else (
            (field_model,) if isinstance(field_model, Field) else tuple(field_model))
        options = Options(fields=fields, top_below_pinhole_mm=top_below_pinhole_mm,
                          extra_images=tuple(extra_images), hold_lens=hold_lens)
    opts = options
    if not opts.mirror_unknown:
        _check_base_size(image, base)
    prog = progress or (lambda step, frac: None)
    t = {}
    t0 = time.perf_counter()
    prog("features", 0.0)
    if len(opts.fields) > 1:
        workers.warm(warm_for_field_fits)      # the fields' fits are shared with it: its start-up beside the features
    if opts.mirror_unknown and not opts.fields:
        raise StepError("unknown mirror", "the mirror's shape comes from the field's lines: give a field")
    # the features of an unknown mirror are found with no calibration: the caller's, if it has them
    feats = (features_uncalibrated if opts.mirror_unknown and features_uncalibrated is not None
             else find_features(image, None if opts.mirror_unknown else base))
    t["features"] = (time.perf_counter() - t0) * 1000
    prog("parameters", 0.35)
    t1 = time.perf_counter()
    source = opts.spin_source(feats)
    if opts.mirror_unknown:
        ps, calib = ParameterSet(), base_for_frame((image.shape[1], image.shape[0]), feats)
    else:
        ps, calib = parameters_from_features(base, feats, top_below_pinhole_mm=opts.top_below_pinhole_mm,
                                             front_deg=opts.front_deg, body_radius_mm=opts.body_radius_mm,
                                             hold_optics=opts.hold_optics)
    # the top's height used from here on: the user's, or the one assumed
    top = ps.derived.get("robot_top", {}).get("top_below_pinhole_mm", opts.top_below_pinhole_mm)
    opts = dataclasses.replace(opts, top_below_pinhole_mm=TOP_BELOW_PINHOLE_MM if top is None else float(top))
    t["parameters"] = (time.perf_counter() - t1) * 1000
    mask = mask_from_features(calib.image_size, features_dict(feats, ps))
    sections = []
    fit = recall = determinacy = choice = field_used = None
    spin_sigma, top_gap = (_spin_sigma(ps) if source == "front" else None), None
    alpha_held = calib.camera.ccd_rotation_deg[0]
    if opts.fields:
        prog("field-line fit", 0.6)
        t2 = time.perf_counter()
        ref, field_used, choice = _fit_fields(image, calib, feats, opts, prog, source == "front")
        calib, spin_sigma, top_gap = _spin_after_fit(calib, ref.calib, ref.fit, feats, opts, source, spin_sigma)
        _, section, fit, recall, determinacy = ref
        sections.append(section)
        derive_image_positions(calib, feats, ps, opts.top_below_pinhole_mm)   # through the refined calibration
        t["field_fit"] = (time.perf_counter() - t2) * 1000
    if _front_unread(source, ps, alpha_held, calib):
        source, spin_sigma, top_gap = "front-unread", None, None
    calib, centre = _centre_source(calib, feats, opts, ps, options.top_below_pinhole_mm is None)
    dmap = None
    if compute_map:
        prog("map", 0.8)
        t3 = time.perf_counter()
        dmap = compute_distance_map(calib, mask=mask)
        t["map"] = (time.perf_counter() - t3) * 1000
    verdict = _verdict(calib, dmap, fit, (source, spin_sigma, top_gap), centre, field_used, choice, recall,
                       determinacy, opts)
    calib = dataclasses.replace(calib, extra={**calib.extra, "verdict": verdict.to_dict()})
    t["total"] = (time.perf_counter() - t0) * 1000
    prog("done", 1.0)
    return CalibrationResult(calib, feats, ps, mask, dmap, t, sections, fit, verdict=verdict)


def _centre_source(calib: Calibration, feats: Features, opts: Options, ps: ParameterSet | None = None,
                   top_assumed: bool = False) -> tuple[Calibration, tuple[str, float | None]]:
    """The calibration with the user's robot centre, if given (recorded in
    ``ps``), or the body's read on the top's depth from the body radius
    (:func:`_top_from_radius`), and (where the centre came from,
    verdict.centre_evidence's sources; the centre's one-sigma error from the
    robot top's depth when ``top_assumed`` and it was read from the body,
    else None)."""
    if opts.center_offset_mm is not None:
        given = [float(x) for x in opts.center_offset_mm]
        for i, val in enumerate(given if ps is not None else ()):
            ps.set(f"robot.center_offset_mm[{i}]", val, "user", "--center-offset-mm", calib.robot.center_offset_mm[i])
        return calib.with_values({"robot.center_offset_mm": given}), ("user", None)
    if not (feats.body or {}).get("outline_px"):
        return calib, ("none", None)
    top = (ps.derived.get("robot_top") if ps is not None else None) or {}
    top_assumed = top.get("assumed", top_assumed)
    if top_assumed and opts.body_radius_mm is not None:
        calib, top_assumed = _top_from_radius(calib, feats, opts, ps)
    elif ps is not None and not top:     # the unknown mirror's parameters read no body: what its centre was read on
        ps.derived["robot_top"] = robot_top_record(calib, feats, opts.top_below_pinhole_mm, top_assumed,
                                                   top_source(top_assumed))
    if math.hypot(*calib.robot.center_offset_mm) < CONCENTRIC_MM:
        return calib, ("concentric", None)
    sens = top_sensitivity(calib, feats, opts.top_below_pinhole_mm) if top_assumed else None
    return calib, ("body", None if sens is None else sens["centre_mm_per_100mm"] * TOP_DEPTH_SIGMA_MM / 100.0)


def _top_from_radius(calib: Calibration, feats: Features, opts: Options,
                     ps: ParameterSet | None) -> tuple[Calibration, bool]:
    """The robot top's depth from the user's body radius through the final
    calibration (the unknown mirror's parameters had none to read it with),
    and the centre read again on it (recorded in ``ps``); returns the
    calibration and whether the depth is still assumed (no plane gives
    that radius)."""
    top = top_from_body_radius(calib, feats.body["outline_px"], float(opts.body_radius_mm), post_exclusion(feats),
                               start_mm=opts.top_below_pinhole_mm)
    if top is None:
        return calib, True
    before = calib.robot.center_offset_mm
    calib = spin_and_centre_from_body(calib, feats, top, spin=False)
    if ps is None:
        return calib, False
    ps.derived["robot_top"] = robot_top_record(calib, feats, top, False, top_source(False, opts.body_radius_mm))
    for i, val in enumerate(calib.robot.center_offset_mm):
        ps.set(f"robot.center_offset_mm[{i}]", float(val), "body outline",
               f"centre of the circle through the outline on the robot-top plane {top:.1f} mm below the pinhole "
               "(from the body radius)", before[i])
    return calib, False


def _verdict(calib, dmap, fit, spin, centre, field_used, choice, recall, determinacy, opts) -> Verdict:
    """verdict.judge on the chain's evidence; ``spin`` is (source, sigma_deg, top_gap_deg), ``centre``
    (source, its sigma from the top's depth)."""
    res_1m = _resolution_at_1m(calib, dmap) if fit is not None else None
    return judge(fit, spin_evidence(*spin[:2], res_1m, spin[2]), field_used.name if field_used else None,
                 choice, recall, determinacy, _map_sigma(calib, fit), opts.mirror_unknown,
                 centre=centre_evidence(centre[0], calib.robot.center_offset_mm, res_1m, centre[1]))


def with_provenance(result: CalibrationResult, image_name: str, base_name: str) -> Calibration:
    """The found calibration with an ``autocal`` section recording, for each
    key the image gave, its value and the feature it came from (kept
    verbatim by catamap.model.calibration; a later fit reads it to know
    what to refine)."""
    c = result.calib
    extra = dict(c.extra)
    extra["autocal"] = {
        "image": image_name, "base": base_name,
        "keys": {k: {"value": round(p.value, 6), "from": p.source} for k, p in result.parameters.values.items()},
    }
    return dataclasses.replace(c, extra=extra)
