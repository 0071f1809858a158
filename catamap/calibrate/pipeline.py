"""The automatic mode and the field-line refinement: the orchestration above
the fits it calls.

:func:`calibrate` runs the whole chain on one frame (features -> parameters
-> optional field-line fit -> mask -> map); :func:`refine` is the field-line
fit's step of it (line pixels, pose search, the joint fit, the body again),
also usable on its own.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from catamap.calibrate.body_plane import TOP_BELOW_PINHOLE_MM, spin_and_centre_from_body
from catamap.calibrate.field_fit import FitResult, fit_params
from catamap.calibrate.frames import calibrate_from_frames
from catamap.calibrate.from_features import (
    ParameterSet,
    derive_image_positions,
    features_dict,
    parameters_from_features,
)
from catamap.detect.features import Features, find_features
from catamap.detect.mask import mask_from_features
from catamap.maps.distance_map import DistanceMap
from catamap.maps.distance_map import compute_map as compute_distance_map
from catamap.model.calibration import Calibration
from catamap.report.field_fit import report_section
from catamap.synth.field import Field


@dataclass
class CalibrationResult:
    """What the automatic mode found in one frame."""

    calib: Calibration
    features: Features
    parameters: ParameterSet
    mask: np.ndarray
    dmap: DistanceMap | None
    timings_ms: dict
    sections: list = field(default_factory=list)   # extra report sections (title, html)
    field_fit: FitResult | None = None             # the field-line fit's numbers, when it ran


class Refinement(NamedTuple):
    """The field-line refinement of one frame's calibration."""

    calib: Calibration
    section: tuple          # (title, html) for the automatic mode's report
    fit: FitResult          # the fit's poses, parameters and residuals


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
        lens = feats.lens
        images.append(img)
        masks.append(ground_mask(feats, calib))
        rims.append((float(rim["center_px"][0]), float(rim["center_px"][1]), float(rim["radius_px"])))
        lenses.append((float(lens["center_px"][0]), float(lens["center_px"][1])) if lens else None)
    return images, masks, rims, lenses


def _with_fit_record(calib: Calibration, res: FitResult, field_model: Field) -> Calibration:
    """``calib`` with a ``field_fit`` section: the field, the pose, the residual and the parameters."""
    extra = dict(calib.extra)
    extra["field_fit"] = {
        "field": field_model.name,
        "pose_mm_deg": [round(res.poses[0][0], 1), round(res.poses[0][1], 1), round(math.degrees(res.poses[0][2]), 3)],
        "median_residual_px": round(res.cost_px["median_px"], 4),
        "parameters": {p["key"]: {"value": round(p["value"], 6), "sigma": round(p["sigma"], 6),
                                  "determined": p["determined"]} for p in res.params},
    }
    return dataclasses.replace(calib, extra=extra)


def refine(image: np.ndarray, calib: Calibration, features: Features, field: Field,
           progress: Callable[[str, float], None] | None = None,
           pose_hint: tuple | None = None, extra_images: tuple | list = (), hold_lens: bool = False,
           top_below_pinhole_mm: float | None = None) -> Refinement:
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

    Returns
    -------
    Refinement
        The fitted calibration, a report section (title, html) and the fit
        result with the numbers.
    """
    images, masks, rims, lenses = _frames_of(image, calib, features, extra_images)
    hints = [pose_hint] + [None] * len(extra_images) if pose_hint else None
    res, _ = calibrate_from_frames(calib, images, masks, field, rims=rims, lenses=lenses, params=fit_params(hold_lens),
                                   progress=progress, pose_hints=hints)
    out = spin_and_centre_from_body(res.calib, features, top_below_pinhole_mm)
    out = _with_fit_record(out, res, field)
    return Refinement(out, ("Field-line fit", report_section(res, image, calib, field)), res)


def calibrate(image: np.ndarray, base: Calibration, progress: Callable[[str, float], None] | None = None,
              compute_map: bool = True,
              field_model: Field | None = None, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
              extra_images: tuple | list = (), hold_lens: bool = False) -> CalibrationResult:
    """Features, parameters, mask and map from one frame (the chapter's full
    automatic mode).

    ``progress(step, fraction)`` is called between steps.  With
    ``field_model``, :func:`refine` refines the result, jointly over
    ``extra_images`` (frames of the same robot from other poses) if given,
    holding the base's focal length and radial correction with
    ``hold_lens`` (the base comes from a lens calibration).
    """
    prog = progress or (lambda step, frac: None)
    t = {}
    t0 = time.perf_counter()
    prog("features", 0.0)
    feats = find_features(image, base)
    t["features"] = (time.perf_counter() - t0) * 1000
    prog("parameters", 0.35)
    t1 = time.perf_counter()
    ps, calib = parameters_from_features(base, feats, top_below_pinhole_mm=top_below_pinhole_mm)
    t["parameters"] = (time.perf_counter() - t1) * 1000
    mask = mask_from_features(calib.image_size, features_dict(feats, ps))
    sections = []
    fit = None
    if field_model is not None:
        prog("field-line fit", 0.6)
        t2 = time.perf_counter()
        calib, section, fit = refine(image, calib, feats, field_model, prog, extra_images=extra_images,
                                     hold_lens=hold_lens, top_below_pinhole_mm=top_below_pinhole_mm)
        sections.append(section)
        # the image positions through the refined calibration
        derive_image_positions(calib, feats, ps, top_below_pinhole_mm)
        t["field_fit"] = (time.perf_counter() - t2) * 1000
    dmap = None
    if compute_map:
        prog("map", 0.8)
        t3 = time.perf_counter()
        dmap = compute_distance_map(calib, mask=mask)
        t["map"] = (time.perf_counter() - t3) * 1000
    t["total"] = (time.perf_counter() - t0) * 1000
    prog("done", 1.0)
    return CalibrationResult(calib, feats, ps, mask, dmap, t, sections, fit)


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
