"""The hyperbolic profile: y^2/A - r^2/B = 1 in its own frame.

Keys, in file order::

    A_mm2   A = a^2, a the centre-to-apex distance
    B_mm2   B

It is the conic with radius B / sqrt(A) and constant -(1 + B/A): it packs
into the conic's coefficients ``[R, k]`` and the conic's kernels trace it.
Its outer focus lies sqrt(A + B) from the centre.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from catamap.model.mirror import conic
from catamap.util.validate import Spec


class Hyperbolic(conic.Conic):
    """y^2/A - r^2/B = 1: a conic with radius B/sqrt(A), constant -(1 + B/A)."""

    KEYS = {"A_mm2": Spec("float", None, 0.0, 1e8, False, True),
            "B_mm2": Spec("float", None, 0.0, 1e8, False, True)}

    def pack(self, keys: dict[str, Any]) -> np.ndarray:
        """The coefficients (see the module docstring) of the validated keys."""
        A, B = float(keys["A_mm2"]), float(keys["B_mm2"])
        self.A_mm2, self.B_mm2 = A, B
        return super().pack({"radius_mm": B / math.sqrt(A), "conic_constant": -(1.0 + B / A)})

    @property
    def a_mm(self) -> float:
        """Centre-to-apex distance sqrt(A) (mm)."""
        return math.sqrt(self.A_mm2)

    @property
    def c_mm(self) -> float:
        """Centre-to-focus distance sqrt(A + B) (mm)."""
        return math.sqrt(self.A_mm2 + self.B_mm2)
