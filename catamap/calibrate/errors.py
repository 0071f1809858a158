"""The error a calibration step raises when it cannot give a result from
the data: it names the step, never an input file that was fine."""

from __future__ import annotations

from catamap.model.errors import rebuilt_error


class StepError(ValueError):
    """A calibration step failed on this frame (too few line pixels, no pose
    explains them, a fit that diverged).  Printed as one line, exit 2.

    Parameters
    ----------
    step : str
        The step, e.g. ``"field-line fit"``.
    message : str
        What went wrong, and what would help.
    """

    def __init__(self, step: str, message: str):
        self.step = step
        super().__init__(f"{step}: {message}")

    def __reduce__(self):
        return rebuilt_error, (type(self), str(self), self.__dict__)
