"""Mirror surface profiles: surfaces of revolution y = sag(r) about the axis.

Local mirror frame: origin at the apex, +y along the axis away from the
camera, r the distance from the axis (mm).  The physical sheet is the one
through the apex.

Each profile is one module with the same parts: ``KIND`` (its code in the
dispatch), a :class:`~catamap.model.mirror.base.Profile` subclass with
``KEYS`` (its keys in the calibration file's ``mirror`` section, in file
order, as :class:`~catamap.util.validate.Spec`) and ``pack`` (the keys into
the kernels' float64 coefficient array), and the compiled ``sag(coef, r)``
and ``slope(coef, r)``; a profile with a focus says where it is
(``focus_height_mm``).

Profiles and their keys, in file order::

    hyperbolic  A_mm2, B_mm2                        hyperbolic.py (packs as a conic)
    conic       radius_mm, conic_constant           conic.py
    asphere     radius_mm, conic_constant, coefficients   asphere.py
    tabulated   table_mm                            tabulated.py

To add a profile:

1. Write ``catamap/model/mirror/<name>.py`` with a new ``KIND``, the
   ``Profile`` subclass (``KEYS``, ``KIND``, ``RIM_KEY``, ``pack``) and the
   compiled ``sag(coef, r)`` and ``slope(coef, r)`` (``@jit(inline="always")``).
2. Add a branch for the kind to each verb of ``dispatch.py``: ``sag_scalar``,
   ``slope_scalar``, ``intersect_local`` (a closed form, or the safeguarded
   Newton of the sag surfaces) and ``normal_local``.  A kind without a
   branch gives NaN and misses, never another profile's surface.
3. Register the class in :data:`PROFILES` below, under the name the
   calibration file's ``mirror.profile`` uses.
4. Add an example to ``tests/model/test_profiles.py``; its contract tests
   (slope against the sag, hits on the surface, the reflection law) then
   run on it.
"""

from __future__ import annotations

from typing import Any

from catamap.model.mirror.asphere import Asphere
from catamap.model.mirror.base import Profile, check_key
from catamap.model.mirror.conic import Conic
from catamap.model.mirror.dispatch import (
    KIND_ASPHERE,
    KIND_CONIC,
    KIND_TABLE,
    intersect_local,
    normal_local,
    sag_scalar,
    slope_scalar,
)
from catamap.model.mirror.hyperbolic import Hyperbolic
from catamap.model.mirror.tabulated import Tabulated
from catamap.util.cache import LRUCache

__all__ = ["PROFILES", "Profile", "Hyperbolic", "Conic", "Asphere", "Tabulated", "profile_from_keys",
           "check_key", "sag_scalar", "slope_scalar", "intersect_local", "normal_local",
           "KIND_CONIC", "KIND_ASPHERE", "KIND_TABLE"]

# mirror.profile -> its class; the order is the one error messages list.
PROFILES: dict[str, type[Profile]] = {
    "hyperbolic": Hyperbolic,
    "conic": Conic,
    "asphere": Asphere,
    "tabulated": Tabulated,
}


def profile_from_keys(name: str, keys: dict[str, Any], source: str, rim_radius_mm: float) -> Profile:
    """The profile ``name`` built from its validated keys.

    Parameters
    ----------
    name : str
        A key of :data:`PROFILES`.
    keys : dict
        The profile's keys (see its ``KEYS``), validated.
    source : str
        The calibration file, for error messages.
    rim_radius_mm : float
        Radius of the usable surface (mm).

    Profiles are cached on all four (the keys by their exact repr): fitting
    loops rebuild a calibration per evaluation with the mirror unchanged,
    and the rim check alone costs more than a trace of a few thousand pixels.
    A profile that fails its checks raises every time.
    """
    key = (name, repr(sorted(keys.items())), source, float(rim_radius_mm))
    return _PROFILE_CACHE.get_or(key, lambda: PROFILES[name](keys, source, rim_radius_mm))


_PROFILE_CACHE = LRUCache(64)
