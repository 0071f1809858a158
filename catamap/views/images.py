"""Checks and conversions of the camera images the views take."""

from __future__ import annotations

import cv2
import numpy as np

from catamap.model import calibration as calib_mod


def as_rgba(image: np.ndarray) -> np.ndarray:
    """A uint8 camera image as RGBA.

    Parameters
    ----------
    image : (H, W), (H, W, 3) RGB or (H, W, 4) RGBA uint8

    Returns
    -------
    (H, W, 4) uint8 (the input itself when it is RGBA already)
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGBA)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2RGBA)
    if img.ndim == 3 and img.shape[2] == 4:
        return img
    raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {img.shape}")


def check_image_size(image: np.ndarray, calib: calib_mod.Calibration) -> None:
    """Raise ValueError unless the image is ``calib.image_size`` (W, H) px."""
    H, W = np.asarray(image).shape[:2]
    if (W, H) != tuple(calib.image_size):
        raise ValueError(f"image is {W} x {H} px, but the calibration expects "
                         f"{calib.image_size[0]} x {calib.image_size[1]} (camera.image_size_px)")
