"""The error every invalid calibration value raises, in a module of its own
so that the calibration file, the presets and the mirror profiles can all
raise it without importing each other."""

from __future__ import annotations


class CalibrationError(ValueError):
    """A calibration file or value is invalid; the message names file and key.

    Parameters
    ----------
    source : str
        The file (or ``<memory>``, ``<reference robot>``, ...).
    key : str
        The dotted key, e.g. ``mirror.rim_radius_mm``.
    message : str
        What was expected.
    """

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        super().__init__(f"{source}: {key}: {message}")
