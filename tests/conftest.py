import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from catamap.model import calibration as calib_mod  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def ref():
    return calib_mod.reference()


def knocked(rng: np.random.Generator, base=None):
    """A random knock in MODEL.md's ranges (test-local, so the core tests do
    not depend on the renderer's knock module)."""
    base = base or calib_mod.reference()
    U = rng.uniform
    return base.with_values({
        "camera.focal_mm": U(4.3, 4.9),
        "camera.ccd_offset_mm": [U(-0.15, 0.15), U(-0.15, 0.15)],
        "camera.ccd_rotation_deg": [U(-5, 5), U(-2, 2), U(-2, 2)],
        "lens.radial_correction": [0.0, 0.0, U(0, 0.002), U(0, 0.006)],
        "mirror.apex_height_mm": U(95, 125),
        "mirror.axis_offset_mm": [U(-2, 2), U(-2, 2)],
        "ground.mirror_height_mm": U(600, 760),
        "ground.tilt_deg": [U(-1.5, 1.5), U(-1.5, 1.5)],
        "robot.center_offset_mm": [U(-20, 20), U(-20, 20)],
    })
