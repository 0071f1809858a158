"""catamap: per-pixel ground distances for non-single-viewpoint catadioptric
robot cameras, by back-propagation ray tracing through the real geometry."""

__version__ = "0.1.0"

# One BLAS thread for the whole process (catamap's matrices are small, and
# BLAS threads spinning beside numba's stall both; docs/decisions.md): the
# variable reaches BLAS copies loaded later, the run-time limit those loaded.
import os as _os

_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from threadpoolctl import threadpool_limits as _threadpool_limits  # noqa: E402

_threadpool_limits(limits=1, user_api="blas")

from catamap.model.calibration import Calibration, CalibrationError, load, reference  # noqa: E402
from catamap.model.project import pixel_from_ground  # noqa: E402
from catamap.model.trace import ground_from_pixel  # noqa: E402

__all__ = ["Calibration", "CalibrationError", "load", "reference", "ground_from_pixel", "pixel_from_ground",
           "__version__"]
