"""Calibration: from one frame's features to the calibration's values
(:mod:`.rim_lens`, :mod:`.body_plane`, :mod:`.from_features`), the
field-line fit (:mod:`.pose_search`, :mod:`.field_fit`, :mod:`.frames`),
measured floor points, ring mats, an unknown mirror from the frame alone
(:mod:`.start`, :mod:`.radial_search`, :mod:`.unknown_mirror`), drift, the radial-only baseline, the
evaluation against a true map, the lens calibration (:mod:`.lens`) and the
orchestration above them all (:mod:`.pipeline`).

Modules inside the package import from the defining modules; this list is
for users.  ``drift`` is the module (catamap.calibrate.drift.drift the
function), so that the name stays the module's.
"""

from catamap.util.lazy import lazy_attributes

# name -> the module that defines it: imported on first use, so that a command
# that needs one step (the errors, the evaluation) does not load them all
_WHERE = {
    "TOP_BELOW_PINHOLE_MM": "body_plane",
    "alpha_from_body": "body_plane",
    "body_on_plane": "body_plane",
    "StepError": "errors",
    "map_error_by_distance": "evaluate",
    "FIT_PARAMS": "field_fit",
    "LENS_KEYS": "field_fit",
    "FitResult": "field_fit",
    "Frame": "field_fit",
    "fit_field": "field_fit",
    "check_points": "floor_points",
    "fit_points": "floor_points",
    "read_points": "floor_points",
    "calibrate_from_frames": "frames",
    "prepare_frame": "frames",
    "ParameterSet": "from_features",
    "features_dict": "from_features",
    "parameters_from_features": "from_features",
    "calibrate_lens": "lens",
    "CalibrationResult": "pipeline",
    "Refinement": "pipeline",
    "calibrate": "pipeline",
    "refine": "pipeline",
    "with_provenance": "pipeline",
    "RadialModel": "radial_baseline",
    "fit_radial_model": "radial_baseline",
    "solve_rim_lens": "rim_lens",
    "thin_lens": "rim_lens",
    "calibrate_ring_mat": "rings",
    "fit_rings": "rings",
    "leave_one_ring_out": "rings",
    "rings_field": "rings",
    "base_for_frame": "start",
    "UnknownMirrorResult": "unknown_mirror",
    "calibrate_unknown_mirror": "unknown_mirror",
}


__getattr__ = lazy_attributes(__name__, _WHERE)


__all__ = ["FIT_PARAMS", "LENS_KEYS", "TOP_BELOW_PINHOLE_MM", "CalibrationResult", "StepError",
           "FitResult", "Frame", "UnknownMirrorResult", "base_for_frame", "calibrate_ring_mat",
           "ParameterSet", "RadialModel", "Refinement", "alpha_from_body", "body_on_plane", "calibrate",
           "calibrate_from_frames", "calibrate_lens", "calibrate_unknown_mirror", "check_points",
           "features_dict", "fit_field", "fit_points", "fit_radial_model", "fit_rings", "leave_one_ring_out",
           "map_error_by_distance", "parameters_from_features", "prepare_frame", "read_points", "refine",
           "rings_field", "solve_rim_lens", "thin_lens", "with_provenance"]
