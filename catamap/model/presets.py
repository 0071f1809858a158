"""Robots knocked out of alignment: MODEL.md's "How far real robots are
knocked" ranges, a random draw within them, and the shipped preset."""

from __future__ import annotations

import numpy as np

from catamap.model import calibration as calib_mod

# MODEL.md, "How far real robots are knocked out of alignment": key -> (low,
# high) for every component, in the file's units (mm, degrees).
KNOCK_RANGES = {
    "camera.focal_mm": (4.3, 4.9),
    "camera.ccd_offset_mm[0]": (-0.15, 0.15),
    "camera.ccd_offset_mm[1]": (-0.15, 0.15),
    "camera.ccd_rotation_deg[0]": (-5.0, 5.0),
    "camera.ccd_rotation_deg[1]": (-2.0, 2.0),
    "camera.ccd_rotation_deg[2]": (-2.0, 2.0),
    "lens.radial_correction[2]": (0.0, 0.002),
    "lens.radial_correction[3]": (0.0, 0.006),
    "mirror.apex_height_mm": (95.0, 125.0),
    "mirror.axis_offset_mm[0]": (-2.0, 2.0),
    "mirror.axis_offset_mm[1]": (-2.0, 2.0),
    "ground.mirror_height_mm": (600.0, 760.0),
    "ground.tilt_deg[0]": (-1.5, 1.5),
    "ground.tilt_deg[1]": (-1.5, 1.5),
    "robot.center_offset_mm[0]": (-20.0, 20.0),
    "robot.center_offset_mm[1]": (-20.0, 20.0),
}


def random_knock(base_calib: calib_mod.Calibration, rng: np.random.Generator) -> calib_mod.Calibration:
    """A copy of ``base_calib`` with every parameter of :data:`KNOCK_RANGES`
    drawn uniformly and independently within its range (the base's own
    values are replaced, not offset).  ``rng``: a numpy Generator (or a seed)."""
    rng = np.random.default_rng(rng)
    values = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in KNOCK_RANGES.items()}
    return base_calib.with_values(values)


def knocked_preset() -> calib_mod.Calibration:
    """The shipped knocked robot (``catamap/data/knocked.yaml``)."""
    return calib_mod.builtin("knocked")


def in_knock_ranges(calib: calib_mod.Calibration) -> dict[str, bool]:
    """For each knocked parameter, whether ``calib``'s value is in its range."""
    return {k: lo <= float(calib.get(k)) <= hi for k, (lo, hi) in KNOCK_RANGES.items()}
