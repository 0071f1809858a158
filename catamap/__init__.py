"""catamap: per-pixel ground distances for non-single-viewpoint catadioptric
robot cameras, by back-propagation ray tracing through the real geometry."""

__version__ = "0.1.0"

from .calib import Calibration, CalibrationError, load, reference  # noqa: F401
from .trace import ground_from_pixel, pixel_from_ground  # noqa: F401
