"""Lens calibration from chessboard images (``catamap lens``): corner
detection (:mod:`.detect`), the fit in catamap's lens model beside OpenCV's
(:mod:`.fit`), the mirror's angle range (:mod:`.mirror_angles`) and the
comparison with the truth and the field (:mod:`.compare`)."""

from catamap.calibrate.lens.compare import REFERENCE_LENSES, compare_with_truth, corner_thetas, coverage
from catamap.calibrate.lens.detect import (
                                           MAX_EDGE_WIDTH_PX,
                                           Detection,
                                           detect_corners,
                                           detect_images,
                                           image_paths,
                                           size_hint,
)
from catamap.calibrate.lens.fit import LensCalError, LensFit, calibrate_lens, opencv_calibrate
from catamap.calibrate.lens.mirror_angles import mirror_field, theta_range_of_mirror

__all__ = ["MAX_EDGE_WIDTH_PX", "REFERENCE_LENSES", "Detection", "LensCalError", "LensFit", "calibrate_lens",
           "compare_with_truth", "corner_thetas", "coverage", "detect_corners", "detect_images", "image_paths",
           "mirror_field", "opencv_calibrate", "size_hint", "theta_range_of_mirror"]
