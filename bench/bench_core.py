"""Core benchmarks: the distance map and the forward projection."""

import numpy as np
from baseline_numpy import map_numpy, pixel_from_ground_numpy

from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import project, trace

REF = calib_mod.reference()
BIG = REF.with_values({"camera.image_size_px": [2048, 1536],
                       "camera.pixel_pitch_mm": [0.00465 * 640 / 2048, 0.00465 * 480 / 1536]})

_rng = np.random.default_rng(0)
_r = _rng.uniform(200, 6000, 100_000)
_a = _rng.uniform(-np.pi, np.pi, 100_000)
PX, PY = _r * np.cos(_a), _r * np.sin(_a)


def _project():
    u, v, st = project.pixel_from_ground(REF, PX, PY)
    return u


def _project_baseline():
    g0 = project.inverse_table(REF).guess(PX, PY)
    pixel_from_ground_numpy(REF, PX, PY, *g0)


def _project_accuracy():
    u, v, st = project.pixel_from_ground(REF, PX, PY)
    ok = st == 0
    x, y, _ = trace.ground_from_pixel(REF, u[ok], v[ok])
    return {"solved_fraction": round(float((st != trace.MISS).mean()), 5),
            "max_ground_error_mm": float(np.hypot(x - PX[ok], y - PY[ok]).max())}


BENCHMARKS = [
    {"name": "map_640x480", "run": lambda: compute_map(REF), "target_ms": 15.0, "repeat": 15,
     "baseline": lambda: map_numpy(REF), "baseline_name": "float64 numpy trace + np.gradient"},
    {"name": "map_2048x1536", "run": lambda: compute_map(BIG), "target_ms": 150.0, "repeat": 7,
     "baseline": lambda: map_numpy(BIG), "baseline_name": "float64 numpy trace + np.gradient",
     "baseline_repeat": 5},
    {"name": "project_100k", "run": _project, "target_ms": 100.0, "repeat": 9,
     "baseline": _project_baseline, "baseline_name": "vectorised numpy Newton, 8 iterations",
     "baseline_repeat": 5, "extra": _project_accuracy},
]
