"""Lens calibration from chessboard images (``catamap lens``): corner
detection (:mod:`.detect`), the fit in catamap's lens model beside OpenCV's
(:mod:`.fit`), the mirror's angle range (:mod:`.mirror_angles`) and the
comparison with the truth and the field (:mod:`.compare`).

Names load on first use: ``catamap boards`` reads its image list through
:mod:`.detect` and needs neither the fit nor scipy's optimiser.
"""

from catamap.util.lazy import lazy_attributes

# name -> the module that defines it
_WHERE = {
    "REFERENCE_LENSES": "compare",
    "compare_with_truth": "compare",
    "corner_thetas": "compare",
    "coverage": "compare",
    "MAX_EDGE_WIDTH_PX": "detect",
    "Detection": "detect",
    "detect_corners": "detect",
    "detect_images": "detect",
    "image_paths": "detect",
    "size_hint": "detect",
    "LensCalError": "fit",
    "LensFit": "fit",
    "calibrate_lens": "fit",
    "opencv_calibrate": "fit",
    "mirror_field": "mirror_angles",
    "theta_range_of_mirror": "mirror_angles",
}

__getattr__ = lazy_attributes(__name__, _WHERE)

__all__ = ["MAX_EDGE_WIDTH_PX", "REFERENCE_LENSES", "Detection", "LensCalError", "LensFit", "calibrate_lens",
           "compare_with_truth", "corner_thetas", "coverage", "detect_corners", "detect_images", "image_paths",
           "mirror_field", "opencv_calibrate", "size_hint", "theta_range_of_mirror"]
