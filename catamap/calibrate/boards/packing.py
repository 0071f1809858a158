"""The fit's fast path from fitted values to the compiled kernels' packing.

A board fit evaluates the model tens of thousands of times; building a
Calibration and its Geometry each time costs more than the projection.
:class:`Packer` writes the fitted values straight into a copy of the
base's parameter vector, and rebuilds the mirror's kernel coefficients only
when a profile key is fitted.  Only the optics are packed: the ground and
the robot frame, which the boards do not see, keep the base's values.
"""

from __future__ import annotations

import copy
import re

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model import layout as L
from catamap.model import mirror as mirror_mod
from catamap.model.geometry import Geometry
from catamap.model.sensor import ccd_rotation

_SCALARS = {
    "camera.pixel_pitch_mm[0]": L.SU, "camera.pixel_pitch_mm[1]": L.SV,
    "camera.focal_mm": L.HTF,
    "camera.ccd_offset_mm[0]": L.DX, "camera.ccd_offset_mm[1]": L.DZ,
    **{f"lens.radial_correction[{k}]": L.K + k for k in range(4)},
    "mirror.apex_height_mm": L.MTF,
    "mirror.axis_offset_mm[0]": L.MCX, "mirror.axis_offset_mm[1]": L.MCZ,
    "mirror.rim_radius_mm": L.RIM,
}
_ROTATION = re.compile(r"camera\.ccd_rotation_deg\[([012])\]$")
_SHAPE = re.compile(r"mirror\.(\w+)(?:\[(\d+)\])?$")


class Packer:
    """Fitted values -> a Geometry of ``base`` with them (exact lens).

    Parameters
    ----------
    base : Calibration
    names : list of str
        The fitted keys, in the order the values come.
    """

    def __init__(self, base: calib_mod.Calibration, names: list[str]):
        self.g0 = Geometry(base, exact_lens=True)
        self.names = list(names)
        self.angles = np.array(base.camera.ccd_rotation_deg, dtype=np.float64)
        self.shape = dict(base.mirror.shape)
        self.profile_name, self.rim = base.mirror.profile, base.mirror.rim_radius_mm
        self.slots = []
        for n in self.names:
            if n in _SCALARS:
                self.slots.append(("p", _SCALARS[n]))
            elif _ROTATION.match(n):
                self.slots.append(("rot", int(_ROTATION.match(n).group(1))))
            elif _SHAPE.match(n) and _SHAPE.match(n).group(1) in self.shape:
                key, idx = _SHAPE.match(n).groups()
                self.slots.append(("shape", (key, None if idx is None else int(idx))))
            else:
                raise ValueError(f"{n}: not a parameter the board fit can pack")
        # one-entry memos: a Jacobian's columns move one value at a time
        self._rotation_memo = (None, None)
        self._profile_memo = (None, None)

    def geometry(self, values: np.ndarray) -> Geometry:
        """A Geometry with ``values`` (the ground keeps the base's)."""
        g = copy.copy(self.g0)
        P = self.g0.P.copy()
        angles = self.angles.copy()
        shape_values = []
        for (what, where), value in zip(self.slots, values):
            if what == "p":
                P[where] = value
            elif what == "rot":
                angles[where] = value
            else:
                shape_values.append((where, float(value)))
        R = self._rotation(angles)
        P[L.RCCD:L.RCCD + 9] = R.ravel()
        g.P, g.R_ccd = P, R
        if shape_values:
            g.profile = self._profile(tuple(shape_values), float(P[L.RIM]))
            g.kind, g.coef = g.profile.kernel()
        return g

    def _rotation(self, angles: np.ndarray) -> np.ndarray:
        key = angles.tobytes()
        if self._rotation_memo[0] != key:
            self._rotation_memo = (key, ccd_rotation(*np.radians(angles)))
        return self._rotation_memo[1]

    def _profile(self, shape_values: tuple, rim_mm: float):
        key = (shape_values, rim_mm)
        if self._profile_memo[0] != key:
            shape = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in self.shape.items()}
            for (name, idx), value in shape_values:
                if idx is None:
                    shape[name] = value
                else:
                    shape[name][idx] = value
            # a profile that fails its checks is not memoised: it raises again
            self._profile_memo = (key, mirror_mod.profile_from_keys(self.profile_name, shape, "<board fit>", rim_mm))
        return self._profile_memo[1]
