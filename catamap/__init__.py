"""catamap: per-pixel ground distances for non-single-viewpoint catadioptric
robot cameras, by back-propagation ray tracing through the real geometry."""

__version__ = "0.1.0"

# catamap's matrices are small (Jacobians of a few thousand rows); OpenBLAS's
# threads gain nothing on them and, spinning beside numba's threads on a busy
# 2-core machine, made a 1900 x 16 SVD take 0.5 s instead of 0.5 ms
# (measured).  One BLAS thread for the whole process: the environment
# variable reaches the BLAS copies loaded later (scipy's, OpenCV's), the
# run-time limit those already loaded (numpy's, when numpy came first).
import os as _os

_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from threadpoolctl import threadpool_limits as _threadpool_limits  # noqa: E402

_threadpool_limits(limits=1, user_api="blas")

from catamap.model.calibration import Calibration, CalibrationError, load, reference  # noqa: F401
from catamap.model.project import pixel_from_ground  # noqa: F401
from catamap.model.trace import ground_from_pixel  # noqa: F401
