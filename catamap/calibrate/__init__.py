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

from catamap.calibrate.body_plane import TOP_BELOW_PINHOLE_MM, alpha_from_body, body_on_plane
from catamap.calibrate.errors import StepError
from catamap.calibrate.evaluate import map_error_by_distance
from catamap.calibrate.field_fit import FIT_PARAMS, LENS_KEYS, FitResult, Frame, fit_field
from catamap.calibrate.floor_points import check_points, fit_points, read_points
from catamap.calibrate.frames import calibrate_from_frames, prepare_frame
from catamap.calibrate.from_features import ParameterSet, features_dict, parameters_from_features
from catamap.calibrate.lens import calibrate_lens
from catamap.calibrate.pipeline import CalibrationResult, Refinement, calibrate, refine, with_provenance
from catamap.calibrate.radial_baseline import RadialModel, fit_radial_model
from catamap.calibrate.rim_lens import solve_rim_lens, thin_lens
from catamap.calibrate.rings import calibrate_ring_mat, fit_rings, leave_one_ring_out, rings_field
from catamap.calibrate.start import base_for_frame
from catamap.calibrate.unknown_mirror import UnknownMirrorResult, calibrate_unknown_mirror

__all__ = ["FIT_PARAMS", "LENS_KEYS", "TOP_BELOW_PINHOLE_MM", "CalibrationResult", "StepError",
           "FitResult", "Frame", "UnknownMirrorResult", "base_for_frame", "calibrate_ring_mat",
           "ParameterSet", "RadialModel", "Refinement", "alpha_from_body", "body_on_plane", "calibrate",
           "calibrate_from_frames", "calibrate_lens", "calibrate_unknown_mirror", "check_points",
           "features_dict", "fit_field", "fit_points", "fit_radial_model", "fit_rings", "leave_one_ring_out",
           "map_error_by_distance", "parameters_from_features", "prepare_frame", "read_points", "refine",
           "rings_field", "solve_rim_lens", "thin_lens", "with_provenance"]
