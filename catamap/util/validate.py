"""One validator for the values of catamap's YAML files (calibrations,
mirror profiles, scenes, fields): a named :class:`Spec` says what a value
must be, :func:`check_value` checks it and returns it normalised, and the
caller's error class carries the file and key.

Kinds::

    int      a whole number (a float with a fractional part is refused)
    float    any finite number, returned as float
    bool     true or false
    str      a string
    finite   a finite number for scenes and fields: one message for every
             kind of refusal, bounds report the value as written, and a
             spec with both bounds says "from lo to hi"
    whole    a whole number that is an int in the file (scene counts)

``length`` asks for a list of that many values of the kind.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# error(source, key, message) -> the exception to raise (CalibrationError, SceneError, ...)
ErrorFactory = Callable[[str, str, str], Exception]


@dataclass(frozen=True)
class Spec:
    """What one value must be.

    Attributes
    ----------
    kind : str
        ``int``, ``float``, ``bool``, ``str``, ``finite`` or ``whole`` (see the module docstring).
    length : int or None
        A list of exactly this many values, or a single value (None).
    lo, hi : float or None
        Bounds, in the file's units; None for no bound.
    lo_inclusive, hi_inclusive : bool
        Whether the bound itself is allowed.
    """

    kind: str
    length: int | None = None
    lo: float | None = None
    hi: float | None = None
    lo_inclusive: bool = True
    hi_inclusive: bool = True

    def item(self) -> Spec:
        """The spec of one element of a list spec."""
        return Spec(self.kind, None, self.lo, self.hi, self.lo_inclusive, self.hi_inclusive)


def check_value(source: str, key: str, value: Any, spec: Spec, error: ErrorFactory) -> Any:
    """Validate one value against ``spec``; return it normalised.

    Parameters
    ----------
    source, key : str
        The file and the dotted key, for the message.
    value : Any
        The parsed YAML value.
    spec : Spec
    error : callable
        ``error(source, key, message)`` builds the exception raised on a bad value.

    Returns
    -------
    The value as int, float, bool or str, or a tuple of them for a list spec.
    """
    if spec.length is not None:
        if not isinstance(value, (list, tuple)) or len(value) != spec.length:
            raise error(source, key, f"expected a list of {spec.length} {spec.kind} values, got {value!r}")
        item = spec.item()
        return tuple(check_value(source, f"{key}[{i}]", v, item, error) for i, v in enumerate(value))
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise error(source, key, f"expected true or false, got {value!r}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise error(source, key, f"expected a string, got {value!r}")
        return value
    if spec.kind == "finite":
        return _check_finite(source, key, value, spec, error)
    if spec.kind == "whole":
        if isinstance(value, bool) or not isinstance(value, int) or (spec.lo is not None and value < spec.lo) \
                or (spec.hi is not None and value > spec.hi):
            bound = f"from {spec.lo} to {spec.hi}" if spec.hi is not None else f">= {spec.lo}"
            raise error(source, key, f"expected a whole number {bound}, got {value!r}")
        return int(value)
    return _check_number(source, key, value, spec, error)


def _as_float(value: int | float) -> float:
    """``float(value)``, infinite for an int too large for a float (YAML reads 1e400 digits as an int)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _check_number(source: str, key: str, value: Any, spec: Spec, error: ErrorFactory) -> int | float:
    """The calibration's numbers: type, finiteness, then the bounds on the normalised value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(source, key, f"expected a number, got {value!r}")
    if spec.kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise error(source, key, f"expected a whole number, got {value!r}")
        value = int(value)
    else:
        value = _as_float(value)
        if not math.isfinite(value):
            raise error(source, key, f"expected a finite number, got {value!r}")
    _check_bounds(source, key, value, value, spec, error)
    return value


def _check_finite(source: str, key: str, value: Any, spec: Spec, error: ErrorFactory) -> float:
    """Scene and field numbers: messages quote the value as written."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(_as_float(value)):
        shown = repr(value)
        raise error(source, key, f"expected a finite number, got {shown if len(shown) <= 40 else shown[:37] + '...'}")
    x = float(value)
    if spec.lo is not None and spec.hi is not None:
        if not spec.lo <= x <= spec.hi:
            raise error(source, key, f"expected a value from {spec.lo} to {spec.hi}, got {value!r}")
        return x
    _check_bounds(source, key, x, value, spec, error)
    return x


def _check_bounds(source: str, key: str, x: float, shown: Any, spec: Spec, error: ErrorFactory) -> None:
    lo, hi = spec.lo, spec.hi
    if lo is not None and (x < lo or (x == lo and not spec.lo_inclusive)):
        rel = ">=" if spec.lo_inclusive else ">"
        raise error(source, key, f"expected a value {rel} {lo}, got {shown!r}")
    if hi is not None and (x > hi or (x == hi and not spec.hi_inclusive)):
        rel = "<=" if spec.hi_inclusive else "<"
        raise error(source, key, f"expected a value {rel} {hi}, got {shown!r}")
