"""What every mirror profile shares: the validated keys, the rim checks, and
sag and slope on arrays through the compiled dispatch."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from catamap.model.errors import CalibrationError
from catamap.util.jit import jit
from catamap.util.validate import Spec, check_value

_TABLE_VALUE = Spec("float", None, -1e6, 1e6, True, True)
# a surface is checked at this many radii from the apex to the rim when it is built
RIM_CHECK_POINTS = 257


class Profile:
    """A surface of revolution y = sag(r) about the mirror axis (local frame:
    origin at the apex, +y along the axis away from the camera, mm).

    A profile subclass supplies ``KEYS`` (its keys in the calibration file's
    ``mirror`` section, in file order), ``KIND`` (its code in the compiled
    dispatch) and ``pack`` (its keys into the kernels' coefficient array).
    """

    KEYS: ClassVar[dict[str, Spec]] = {}
    KIND: ClassVar[int] = -1
    RIM_KEY: ClassVar[str] = ""   # the key a surface that fails at the rim is blamed on

    def __init__(self, keys: dict[str, Any], source: str, rim_radius_mm: float):
        self.source = source
        self.rim_radius_mm = float(rim_radius_mm)
        self.coef = self.pack(keys)
        self._check_rim(self.RIM_KEY)

    @property
    def kind(self) -> int:
        """The profile's code in the compiled dispatch."""
        return self.KIND

    def pack(self, keys: dict[str, Any]) -> np.ndarray:
        """The kernels' float64 coefficient array of the validated ``keys``."""
        raise NotImplementedError

    def kernel(self) -> tuple[int, np.ndarray]:
        """``(kind, coef)``: what the compiled trace takes for this surface."""
        return self.KIND, self.coef

    def sag(self, r: Any) -> np.ndarray:
        """Surface height above the apex (mm) at radius ``r`` (mm), any shape."""
        from catamap.model.mirror.dispatch import sag_array  # deferred: dispatch imports every profile

        r = np.asarray(r, dtype=np.float64)
        return sag_array(self.KIND, self.coef, r.ravel()).reshape(r.shape)

    def slope(self, r: Any) -> np.ndarray:
        """d sag / d r (mm/mm) at radius ``r`` (mm), any shape."""
        from catamap.model.mirror.dispatch import slope_array  # deferred: dispatch imports every profile

        r = np.asarray(r, dtype=np.float64)
        return slope_array(self.KIND, self.coef, r.ravel()).reshape(r.shape)

    @property
    def depth_mm(self) -> float:
        """Sag at the rim: the mirror's depth (mm)."""
        return float(self.sag(self.rim_radius_mm))

    def focus_height_mm(self, apex_height_mm: float) -> float | None:
        """Height above the pinhole (mm, along the axis) of the outer focus of a
        mirror whose apex is ``apex_height_mm`` above it; None without a focus."""
        return None

    def _check_rim(self, key: str) -> None:
        from catamap.model.mirror.dispatch import rim_check  # deferred: dispatch imports every profile

        code = rim_check(self.KIND, self.coef, self.rim_radius_mm, RIM_CHECK_POINTS)
        if code == 1:
            raise CalibrationError(self.source, key,
                                   f"the surface does not reach the rim radius {self.rim_radius_mm} mm")
        if code == 2:
            raise CalibrationError(self.source, key,
                                   "expected a convex mirror whose sag grows from the apex to the rim")


@jit(inline="always")
def within_rim(t, ox, oz, dx, dz, rim):
    """t where the ray o + t d is inside the rim radius there, else -1.0 (a miss)."""
    x = ox + t * dx
    z = oz + t * dz
    if x * x + z * z > rim * rim:
        return -1.0
    return t


def check_key(source: str, key: str, value: Any, spec: Spec) -> Any:
    """Validate one profile key: a number, a list of numbers (``floatlist``)
    or a table of ``[r_mm, sag_mm]`` rows (``table``)."""
    if spec.kind == "floatlist":
        if not isinstance(value, (list, tuple)):
            raise CalibrationError(source, key, f"expected a list of numbers, got {value!r}")
        item = replace(spec, kind="float")
        return tuple(check_value(source, f"{key}[{i}]", v, item, CalibrationError) for i, v in enumerate(value))
    if spec.kind == "table":
        if not isinstance(value, (list, tuple)) or not all(isinstance(row, (list, tuple)) and len(row) == 2
                                                            for row in value):
            raise CalibrationError(source, key, "expected a list of [r_mm, sag_mm] pairs")
        return tuple(tuple(check_value(source, f"{key}[{i}]", v, _TABLE_VALUE, CalibrationError) for v in row)
                     for i, row in enumerate(value))
    return check_value(source, key, value, spec, CalibrationError)
