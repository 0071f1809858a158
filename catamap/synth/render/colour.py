"""Colours in linear light: the scene's sRGB-like 0-255 colours decoded with
one display gamma (the camera model encodes with its inverse)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

GAMMA = 2.2


def linear_rgb(rgb: ArrayLike) -> np.ndarray:
    """0-255 colour(s) -> linear light in [0, 1] (same shape, float64).

    Parameters
    ----------
    rgb : array_like, (..., 3)
        Encoded colour components, 0 to 255.

    Returns
    -------
    ndarray, (..., 3) float64
    """
    return (np.asarray(rgb, np.float64) / 255.0) ** GAMMA
