"""The camera's effects on the scene's linear radiance, in the order light
meets them: vignetting, exposure and white balance, defocus blur, sensor
noise (read + shot) with sRGB-like encoding, and optional JPEG compression.
Everything random comes from the scene's seed."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.model import calibration as calib_mod
from catamap.synth.render.colour import GAMMA
from catamap.synth.scene import Scene

# blur levels (sigma, px) rendered once each; a pixel blends its two neighbours
BLUR_LEVELS = [0.0, 0.4, 0.7, 1.0, 1.5, 2.2, 3.2, 4.5]


def camera_image(calib: calib_mod.Calibration, scene: Scene, lin: np.ndarray, dist: np.ndarray,
                 noise_scale: float) -> np.ndarray:
    """Linear scene radiance -> the delivered camera image.

    Parameters
    ----------
    calib : Calibration
    scene : Scene
        Its vignetting, lighting, blur, noise, seed and JPEG quality.
    lin : (H, W, 3) float64
        Linear radiance at the sensor.
    dist : (H, W) float64
        Pinhole-to-mirror distance (mm) of each pixel centre, NaN off the mirror.
    noise_scale : float
        Multiplies the scene's sensor noise.

    Returns
    -------
    (H, W, 3) uint8 RGB
    """
    img = exposure(scene, lin)
    img = defocus(calib, scene, img, dist)
    out = sensor(scene, img, noise_scale)
    if scene.jpeg_quality is not None:
        out = jpeg(out, int(scene.jpeg_quality))
    return out


def exposure(scene: Scene, lin: np.ndarray) -> np.ndarray:
    """Vignetting (1 - k r^2, r 1 at the frame's corner), exposure and white
    balance: (H, W, 3) linear -> (H, W, 3) float32."""
    H, W = lin.shape[:2]
    vv, uu = np.mgrid[0:H, 0:W]
    rc = math.hypot(0.5 * (W - 1), 0.5 * (H - 1))
    r2 = ((uu - 0.5 * (W - 1)) ** 2 + (vv - 0.5 * (H - 1)) ** 2) / (rc * rc)
    vign = 1.0 - scene.vignetting * r2
    gain = scene.lighting["exposure"] * np.asarray(scene.lighting["white_balance"])
    return (lin * vign[..., None] * gain).astype(np.float32)


def defocus(calib: calib_mod.Calibration, scene: Scene, img: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Defocus blur: the blur disc's diameter on the sensor is A f |1/g - 1/g_focus|,
    g the distance to the mirror; its radius is taken as 2 sigma, plus the
    lens's own softness.  (H, W, 3) float32 -> (H, W, 3) float32."""
    A, gf = scene.blur["aperture_mm"], scene.blur["focus_mm"]
    if not (A > 0 or scene.blur["base_px"] > 0):
        return img
    g = np.where(np.isfinite(dist), dist, np.nanmax(dist) if np.isfinite(dist).any() else gf)
    f = calib.camera.focal_mm
    sigma = A * f * np.abs(1.0 / g - 1.0 / gf) / calib.camera.pixel_pitch_mm[0] / 4.0
    sigma = np.hypot(sigma, scene.blur["base_px"])
    levels = BLUR_LEVELS
    sigma = np.clip(sigma, 0, levels[-1])
    blurred = [img if s == 0 else cv2.GaussianBlur(img, (0, 0), s, borderType=cv2.BORDER_REFLECT)
               for s in levels]
    out = np.zeros_like(img)
    for i in range(len(levels) - 1):
        s0, s1 = levels[i], levels[i + 1]
        m = (sigma >= s0) & (sigma <= s1) if i == 0 else (sigma > s0) & (sigma <= s1)
        if m.any():
            w = ((sigma[m] - s0) / (s1 - s0))[:, None]
            out[m] = blurred[i][m] * (1 - w) + blurred[i + 1][m] * w
    return out


def sensor(scene: Scene, img: np.ndarray, noise_scale: float) -> np.ndarray:
    """Gamma encoding and sensor noise (read + shot, from the scene's seed):
    (H, W, 3) float32 linear -> (H, W, 3) uint8."""
    enc = 255.0 * np.clip(img, 0, 1) ** (1.0 / GAMMA)
    rng = np.random.default_rng([scene.seed, 1])
    nz = scene.noise
    sd = noise_scale * np.sqrt(nz["sigma_dn"] ** 2 + nz["shot_dn"] ** 2 * enc / 255.0)
    enc = enc + sd * rng.standard_normal(enc.shape, dtype=np.float32)
    return np.clip(np.rint(enc), 0, 255).astype(np.uint8)


def jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """An RGB uint8 image through JPEG compression at ``quality`` (0-100)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
