"""Features of an omnidirectional frame, found on radial profiles.

Modules, in the order of a frame's analysis::

    planes       colour planes (linear Y, Cb, Cr) and their smoothing
    polar        polar sampling and the 1-D edge tools on radial profiles
    rim          the mirror's outer rim (find_rim, guess_rim)
    lens_centre  the lens at the mirror's centre (find_lens, lens_is_bright)
    body         the robot body's outline, centre and heading (find_body)
    posts        the mirror's support posts (find_posts, refine_post)
    mask         the usable-pixel mask from the features
    features     all of them together, in the FEATURES.json layout
    lines        white field-line pixels (Steger's ridges)
    errors       NoMirrorError

The 2-D fits they share are in :mod:`catamap.util.fit2d`; the overlay
drawing in :mod:`catamap.report.overlay`.
"""

from catamap.detect.body import find_body
from catamap.detect.errors import NoMirrorError
from catamap.detect.features import Features, find_features, jsonable
from catamap.detect.lens_centre import find_lens, lens_is_bright
from catamap.detect.lines import LinePixels, detect_line_pixels, ridge_offsets_mm
from catamap.detect.mask import mask_from_features
from catamap.detect.planes import planes, smooth
from catamap.detect.posts import find_posts, post_angles_about, refine_post
from catamap.detect.rim import find_rim, guess_rim, rim_guess_from_calib

__all__ = [
    "Features",
    "LinePixels",
    "NoMirrorError",
    "detect_line_pixels",
    "find_body",
    "find_features",
    "find_lens",
    "find_posts",
    "find_rim",
    "guess_rim",
    "jsonable",
    "lens_is_bright",
    "mask_from_features",
    "planes",
    "post_angles_about",
    "refine_post",
    "ridge_offsets_mm",
    "rim_guess_from_calib",
    "smooth",
]
