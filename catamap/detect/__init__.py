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

from catamap.util.lazy import lazy_attributes

# name -> the module that defines it: imported on first use, so that a command
# that needs one detector (the rim, the errors) does not load them all
_WHERE = {
    "find_body": "body",
    "NoMirrorError": "errors",
    "Features": "features",
    "find_features": "features",
    "jsonable": "features",
    "find_lens": "lens_centre",
    "lens_is_bright": "lens_centre",
    "LinePixels": "lines",
    "detect_line_pixels": "lines",
    "ridge_offsets_mm": "lines",
    "mask_from_features": "mask",
    "planes": "planes",
    "smooth": "planes",
    "find_posts": "posts",
    "post_angles_about": "posts",
    "refine_post": "posts",
    "find_rim": "rim",
    "guess_rim": "rim",
    "rim_guess_from_calib": "rim",
}


__getattr__ = lazy_attributes(__name__, _WHERE)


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
