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

    def __reduce__(self):
        return rebuilt_error, (type(self), str(self), self.__dict__)


def rebuilt_error(cls: type, text: str, state: dict) -> Exception:
    """An error of ``cls`` with its message and attributes, whatever its
    constructor takes: what a worker process's error is unpickled with."""
    exc = cls.__new__(cls)
    Exception.__init__(exc, text)
    exc.__dict__.update(state)
    return exc
