"""The packed parameter vector P (float64) that the compiled kernels read: a
calibration flattened once, each field's offset derived from the list below
(name, size and meaning written once, in order).

The kernels index P with these module constants (``P[layout.HTF]``); numba
freezes them as compile-time integers.
"""

from __future__ import annotations

FIELDS: list[tuple[int, int, str]] = []   # (offset, size, what), in order


def _field(size: int, what: str) -> int:
    """Append a field of ``size`` entries; return its offset."""
    start = FIELDS[-1][0] + FIELDS[-1][1] if FIELDS else 0
    FIELDS.append((start, size, what))
    return start


LP_N = 16   # terms of each lens polynomial (see lens.lens_poly)

W = _field(1, "camera.image_size_px[0], px")
H = _field(1, "camera.image_size_px[1], px")
SU = _field(1, "camera.pixel_pitch_mm[0]")
SV = _field(1, "camera.pixel_pitch_mm[1]")
HTF = _field(1, "camera.focal_mm, pinhole to sensor")
SIGN = _field(1, "+1 for flipped frames, -1 otherwise")
DX = _field(1, "camera.ccd_offset_mm[0]")
DZ = _field(1, "camera.ccd_offset_mm[1]")
RCCD = _field(9, "R_ccd, row-major")
K = _field(4, "lens.radial_correction k0..k3")
MTF = _field(1, "mirror.apex_height_mm")
MCX = _field(1, "mirror.axis_offset_mm[0]")
MCZ = _field(1, "mirror.axis_offset_mm[1]")
RIM = _field(1, "mirror.rim_radius_mm")
G0 = _field(3, "ground point on the mirror axis, camera frame")
GN = _field(3, "ground unit normal, camera frame")
O = _field(3, "robot origin, camera frame")  # noqa: E741
EX = _field(3, "robot x axis, camera frame")
EY = _field(3, "robot y axis, camera frame")
LP = _field(3 + 2 * LP_N, "lens polynomial: flag, w_max, n, sc[n], cs[n]")

NP = FIELDS[-1][0] + FIELDS[-1][1]
