"""Calibration from checkerboards seen through the mirror: the corners in
the mirror image, the joint fit of the physical model with each board's
pose, its validation, and the comparison with OpenCV's central model."""
