"""JSON that is JSON: NaN and infinities become ``null`` (``json.dumps``
writes ``NaN`` and ``Infinity``, which no strict parser reads)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def finite_or_none(obj: Any) -> Any:
    """``obj`` with every non-finite float (nested in dicts, lists, tuples,
    numpy scalars and arrays) replaced by None."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`finite_or_none` (``obj``), strict (no NaN).

    Parameters
    ----------
    obj : any JSON-able value (numpy scalars and arrays too)
    **kwargs : passed to ``json.dumps`` (indent, sort_keys, ...)

    Returns
    -------
    str
    """
    return json.dumps(finite_or_none(obj), allow_nan=False, **kwargs)
