"""Colour planes of a frame for edge location: luminance Y and chrominance
Cb, Cr in linear grey levels, and their Gaussian smoothing."""

from __future__ import annotations

import cv2
import numpy as np

from catamap.util.fileio import InputError

GAMMA = 2.2           # camera encoding undone before edges are located


def _linear_lut(gamma: float) -> np.ndarray:
    return (255.0 * (np.arange(256) / 255.0) ** gamma).astype(np.float32)


def planes(image: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Luminance and chrominance planes (BT.601) of an image.

    The camera's gamma encoding is undone first (value -> 255 (value/255)^gamma):
    optics blur edges in linear light, so a blurred step's half-way point,
    and its derivative's peak, lie at the true edge only in linear values;
    in encoded values the peak moves towards the dark side.

    Parameters
    ----------
    image : ndarray, (H, W, 3) RGB or (H, W) grey
        uint8 values are linearised through ``gamma``; other dtypes are taken
        as they are.
    gamma : float
        The encoding's exponent; 1.0 keeps the encoded values.

    Returns
    -------
    ndarray, float32, (3, H, W)
        Y, Cb, Cr in grey levels (Cb = Cr = 0 for a grey image).
    """
    img = np.asarray(image)
    lut = _linear_lut(gamma) if gamma != 1.0 else np.arange(256, dtype=np.float32)
    if img.ndim == 2:
        y = cv2.LUT(np.ascontiguousarray(img), lut) if img.dtype == np.uint8 else img.astype(np.float32)
        z = np.zeros_like(y)
        return np.stack([y, z, z])
    if img.ndim != 3 or img.shape[2] < 3:
        raise InputError(f"expected an RGB or grey image, got an array of shape {img.shape}")
    if img.dtype == np.uint8:
        # OpenCV's table lookup gives numpy's gather's values at a tenth of its time
        f = cv2.LUT(np.ascontiguousarray(img[..., :3]), lut)
    else:
        f = img[..., :3].astype(np.float32)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return np.stack([y, 0.564 * (b - y), 0.713 * (r - y)])


def as_planes(image_or_planes: np.ndarray, three: bool = False) -> np.ndarray:
    """``image_or_planes`` itself if it already is float32 planes (P, H, W)
    (with ``three``: exactly three of them), else :func:`planes` of it."""
    x = image_or_planes
    if isinstance(x, np.ndarray) and x.ndim == 3 and x.dtype == np.float32 and (x.shape[0] == 3 or not three):
        return x
    return planes(x)


def smooth(planes_: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    """Gaussian smoothing of each plane.

    Parameters
    ----------
    planes_ : ndarray, float32, (P, H, W)
    sigma : float
        Standard deviation in pixels.

    Returns
    -------
    ndarray, float32, (P, H, W)
    """
    return np.stack([cv2.GaussianBlur(p, (0, 0), sigma) for p in planes_])
