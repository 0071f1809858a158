"""Forward projection of ground points for the views, with an optional
warm start (the same points' pixels under a slightly different calibration)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import calibration as calib_mod
from catamap.model import project, trace

VALID, OUTSIDE = trace.VALID, trace.OUTSIDE

# The views build a table per calibration (every slider move in the app): a
# coarse one, whose starts Newton mends in a step or two more.
GUESS_STEP_PX = 8.0


def project_ground(calib: calib_mod.Calibration, x_mm: ArrayLike, y_mm: ArrayLike,
                   guess: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`catamap.model.project.pixel_from_ground`, with a fallback for a
    bad warm start.

    Same contract: returns ``u, v`` (float64, NaN where no pixel sees the
    point) and ``status`` (uint8: 0 inside the image, 1 not seen by the
    mirror, 5 seen by the mirror but outside the image frame), broadcast
    shape of the inputs.  Without ``guess`` the starting pixels come from the
    trace's own inverse table, traced every ``GUESS_STEP_PX``.

    Parameters
    ----------
    calib : Calibration
    x_mm, y_mm : array_like
        Robot-frame ground points (mm), broadcast together.
    guess : (u0, v0) arrays of the inputs' shape, optional
        Starting pixels (e.g. the same points' pixels under a slightly
        different calibration).  Points whose solve from it fails are solved
        again from the inverse table, so a bad guess costs time, never a
        wrong answer.

    Returns
    -------
    u, v : ndarray, float64, px
    status : ndarray, uint8
    """
    x, y = np.broadcast_arrays(np.asarray(x_mm, dtype=np.float64), np.asarray(y_mm, dtype=np.float64))
    shape = x.shape
    xf = np.ascontiguousarray(x).ravel()
    yf = np.ascontiguousarray(y).ravel()
    if guess is None:
        u, v, st = project.pixel_from_ground(calib, xf, yf,
                                             guess=project.inverse_table(calib, GUESS_STEP_PX).guess(xf, yf))
        redo = np.nonzero((st != VALID) & (st != OUTSIDE))[0]
        if redo.size:
            u[redo], v[redo], st[redo] = project.pixel_from_ground(calib, xf[redo], yf[redo])
    else:
        gu = np.broadcast_to(np.asarray(guess[0], np.float64), shape).ravel()
        gv = np.broadcast_to(np.asarray(guess[1], np.float64), shape).ravel()
        u, v, st = project.pixel_from_ground(calib, xf, yf, guess=(gu, gv))
        redo = np.nonzero((st != VALID) & (st != OUTSIDE))[0]
        if redo.size:
            u[redo], v[redo], st[redo] = project.pixel_from_ground(calib, xf[redo], yf[redo])
    return u.reshape(shape), v.reshape(shape), st.reshape(shape)
