"""catamap: per-pixel ground distances for non-single-viewpoint catadioptric
robot cameras, by back-propagation ray tracing through the real geometry.

The names below load on first use (PEP 562), so that ``catamap --version``
and ``--help`` do not pay for numba, OpenCV and scipy."""

from __future__ import annotations

import importlib
import os as _os
import sys as _sys
from typing import Any

__version__ = "0.1.0"

# One BLAS thread for the whole process (catamap's matrices are small, and
# BLAS threads spinning beside numba's stall both; docs/decisions.md): the
# variable reaches BLAS copies loaded later, the run-time limit those loaded.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

if "numpy" in _sys.modules:  # a BLAS loaded before catamap: limit it now
    from threadpoolctl import threadpool_limits as _threadpool_limits

    _threadpool_limits(limits=1, user_api="blas")

# public name -> the module that defines it
_EXPORTS = {
    "Calibration": "catamap.model.calibration",
    "CalibrationError": "catamap.model.calibration",
    "load": "catamap.model.calibration",
    "reference": "catamap.model.calibration",
    "pixel_from_ground": "catamap.model.project",
    "ground_from_pixel": "catamap.model.trace",
}

__all__ = ["Calibration", "CalibrationError", "load", "reference", "ground_from_pixel", "pixel_from_ground",
           "__version__"]


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first access."""
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'catamap' has no attribute {name!r}")
