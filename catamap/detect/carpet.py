"""The carpet's colour, learned from the frame itself.

A field line is a bright ridge with carpet on both sides; what "carpet" looks
like differs between fields (green, blue-green, grey), cameras (white
balance, JPEG, noise) and light.  :func:`carpet_model` finds the dominant
colour of the ground region inside the mask and fits robust statistics to
it: a 2-D Gaussian in a luminance-independent chroma plane (so shadows and
vignetting keep the carpet's chroma) and a robust spread of log-luminance.
Pixels near the image centre of the mask weigh more, because the mirror
sees the ground nearest the robot there, and that ground is carpet.

Grey frames (a 2-D array, or three equal channels) have no chroma: the model
is then the dominant log-luminance level alone (:attr:`CarpetModel.grey`).

The dominant colour is not always the carpet: a robot at the edge of a lab's
carpet sees more of the floor beyond it.  :func:`carpet_candidates` gives
the dominant colour and the dominant one of what it leaves; the line
detector keeps the one that the lines are painted on.

Chroma plane, for linear-ish RGB with S = R + G + B::

    c1 = (R - G) / S,    c2 = (R + G - 2 B) / S

both dimensionless, in [-1, 1] and [-2, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# pixels darker than this (8-bit luminance) have no usable chroma
MIN_LUMINANCE = 12.0
# a channel at or above this is clipped: its chroma is not the surface's
SATURATED = 250
# the largest share of the lines' white mixed into a carpet pixel that still
# counts as carpet
MAX_WHITE_MIX = 0.7
# a chromatic carpet's hue at this share of its saturation or more counts as
# carpet (the green test's generosity, for any hue)
MIN_HUE_SHARE = 0.12
# chi-square(2) 95 % radius: the core kept while refining the Gaussian
_CORE_Z = 2.45
# variance shrink of a 2-D Gaussian truncated at _CORE_Z (P(chi2_4 < c^2) / P(chi2_2 < c^2))
_CORE_SHRINK = (1 - np.exp(-_CORE_Z ** 2 / 2) * (1 + _CORE_Z ** 2 / 2)) / (1 - np.exp(-_CORE_Z ** 2 / 2))
# floors on the spreads: 8-bit quantisation and a very clean render must not
# make the model reject the carpet's own texture
_MIN_CHROMA_SIGMA = 0.01
_MIN_LOG_L_SIGMA = 0.1
# the second ground colour is a candidate carpet when it is this share of the weighted mask or more
SECOND_MIN_SHARE = 0.2


def is_grey(image: np.ndarray) -> bool:
    """True for a 2-D image or one whose three channels are (nearly) equal.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array

    Returns
    -------
    bool
    """
    img = np.asarray(image)
    if img.ndim == 2 or img.shape[-1] == 1:
        return True
    sub = img[::3, ::3].astype(np.int16)
    # JPEG of a grey frame leaves channel differences of a level or two
    return bool(np.percentile(np.abs(sub[..., 0] - sub[..., 1]) + np.abs(sub[..., 2] - sub[..., 1]), 99) <= 2)


def luminance(image: np.ndarray) -> np.ndarray:
    """BT.601 luminance, (H, W) float32 in 8-bit levels (the image itself if 2-D)."""
    img = np.asarray(image)
    if img.ndim == 2:
        return img.astype(np.float32)
    if img.shape[-1] == 1:
        return img[..., 0].astype(np.float32)
    rgb = img.astype(np.float32)
    return 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]


def chroma(rgb: np.ndarray) -> np.ndarray:
    """The chroma plane (c1, c2) of RGB samples (..., 3): (..., 2) float32."""
    x = np.asarray(rgb, np.float32)
    s = x.sum(axis=-1) + 1e-3
    return np.stack([(x[..., 0] - x[..., 1]) / s, (x[..., 0] + x[..., 1] - 2 * x[..., 2]) / s], axis=-1)


@dataclass
class CarpetModel:
    """The carpet's colour statistics.

    Attributes
    ----------
    grey : bool
        No chroma (grey frame): only the luminance term is used.
    chroma_mean : (2,) float
        Centre of the carpet's chroma (c1, c2); zeros when grey.
    chroma_icov : (2, 2) float
        Inverse covariance of the chroma; zeros when grey.
    log_l_median : float
        Median natural log of the carpet's luminance (8-bit levels).
    log_l_sigma : float
        Robust spread of the log-luminance.
    fraction : float
        Share of the weighted mask pixels that the model calls carpet
        (distance < 3): a small value means the frame has no clear carpet.
    dark_allowance : float
        How many times less a darker-than-carpet luminance counts than a
        brighter one.
    white_chroma : (2,) float or None
        The chroma of the lines' white (under the frame's white balance);
        None: neutral (0, 0).  Carpet mixed with it still counts as carpet.
    """

    grey: bool
    chroma_mean: np.ndarray
    chroma_icov: np.ndarray
    log_l_median: float
    log_l_sigma: float
    fraction: float = 1.0
    dark_allowance: float = 1.5
    white_chroma: np.ndarray | None = None

    def _chroma_off_mix(self, x: np.ndarray):
        """The chroma offset (..., 2) of RGB samples (..., 3) from the carpet
        less the part explained by mixing in up to MAX_WHITE_MIX of the
        lines' white (its luminance is not forgiven: a bright neutral wall is
        not a carpet pixel mixed with a line)."""
        d = chroma(x) - self.chroma_mean.astype(np.float32)
        # a pixel that mixes carpet with the lines' white (a line's blurred
        # edge, a thin strip of carpet between a far line and the floor) lies
        # on the segment towards white: up to MAX_WHITE_MIX of it is forgiven
        white = np.zeros(2) if self.white_chroma is None else np.asarray(self.white_chroma, float)
        reach = float(np.hypot(*(white - self.chroma_mean)))
        if reach > 1e-6:
            dirn = ((white - self.chroma_mean) / reach).astype(np.float32)
            t = np.clip((d[..., 0] * dirn[0] + d[..., 1] * dirn[1]) / reach, 0.0, MAX_WHITE_MIX)
            d = d - (t * reach)[..., None] * dirn
        return d

    def distance(self, samples: np.ndarray) -> np.ndarray:
        """How unlike the carpet each sample is, in robust standard deviations.

        The chroma Mahalanobis distance and the log-luminance deviation are
        combined in quadrature; a sample darker than the carpet counts
        :attr:`dark_allowance` times less (shadows, vignetting, poor light),
        one brighter counts fully (walls, the lens housing, lines).

        Parameters
        ----------
        samples : (..., 3) RGB or (...) luminance values (8-bit levels);
            for a colour model, grey samples get only the luminance term.
        Returns
        -------
        (...) float32 distance (0 = the carpet's typical colour).
        """
        x = np.asarray(samples, np.float32)
        rgb = x.ndim >= 1 and x.shape[-1] == 3
        colour = rgb and not self.grey
        L = x @ np.array([0.299, 0.587, 0.114], np.float32) if rgb else x
        dl = (np.log(np.maximum(L, 1.0)) - np.float32(self.log_l_median)) / self.log_l_sigma
        dl = np.where(dl < 0, dl / self.dark_allowance, dl)
        if not colour:
            return np.abs(dl).astype(np.float32)
        d = self._chroma_off_mix(x)
        ic = self.chroma_icov.astype(np.float32)
        m2 = ic[0, 0] * d[..., 0] ** 2 + 2 * ic[0, 1] * d[..., 0] * d[..., 1] + ic[1, 1] * d[..., 1] ** 2
        # a dark pixel's chroma is mostly noise: trust it less
        m2 = m2 * np.clip(L / (4 * MIN_LUMINANCE), 0.0, 1.0)
        out = np.sqrt(m2 + dl * dl)
        hue = self._carpet_hue(x)
        if hue is not None:
            out = np.where(hue, np.minimum(out, np.abs(dl)), out)
        return out.astype(np.float32)

    def _separation(self) -> float:
        """The carpet's chroma distance from the lines' white, in standard
        deviations of the carpet's chroma."""
        white = np.zeros(2) if self.white_chroma is None else np.asarray(self.white_chroma, float)
        axis = np.asarray(self.chroma_mean, float) - white
        return math.sqrt(max(float(axis @ np.asarray(self.chroma_icov, float) @ axis), 0.0))

    def _carpet_hue(self, x: np.ndarray) -> np.ndarray | None:
        """For a carpet well apart from the lines' white in chroma: whether
        each RGB sample (..., 3) shows the carpet's hue at MIN_HUE_SHARE of
        its saturation or more (seen from the white, and at least 3 standard
        deviations of the carpet's chroma from it), whatever else is mixed
        in (the far carpet blurred into the surroundings); None for a carpet
        too near the white (under 4 standard deviations) to tell."""
        white = np.zeros(2) if self.white_chroma is None else np.asarray(self.white_chroma, float)
        axis = np.asarray(self.chroma_mean, float) - white
        reach2 = float(axis @ axis)
        sep = self._separation()
        if reach2 <= 0 or sep < 4.0:
            return None
        c = chroma(x) - white.astype(np.float32)
        p = (c[..., 0] * axis[0] + c[..., 1] * axis[1]) / reach2
        q = np.abs(c[..., 0] * axis[1] - c[..., 1] * axis[0]) / reach2
        return (p >= max(MIN_HUE_SHARE, 3.0 / sep)) & (q <= 0.5 * p)


def _weights(mask: np.ndarray | None, shape: tuple[int, int], step: int):
    """Subsampled pixel indices inside the mask and their weights, a
    Gaussian of the distance from the mask's centre (sigma 0.45 of its
    farthest pixel): the ground nearest the robot is carpet, the far ring
    of the mirror shows the surroundings."""
    H, W = shape
    vv, uu = np.mgrid[0:H:step, 0:W:step]
    inside = np.ones(vv.shape, bool) if mask is None else np.asarray(mask)[::step, ::step] > 0
    vv, uu = vv[inside], uu[inside]
    if uu.size == 0:
        return vv, uu, np.zeros(0)
    r = np.hypot(uu - uu.mean(), vv - vv.mean())
    return vv, uu, np.exp(-0.5 * (r / (0.45 * r.max() + 1e-9)) ** 2)


def _mode_1d(x: np.ndarray, w: np.ndarray, bins: int = 96) -> float:
    """The peak of the weighted, smoothed histogram of x."""
    lo, hi = np.percentile(x, [0.5, 99.5])
    h, edges = np.histogram(x, bins=bins, range=(lo, hi + 1e-6), weights=w)
    k = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
    h = np.convolve(h, k / k.sum(), mode="same")
    i = int(np.argmax(h))
    return 0.5 * (edges[i] + edges[i + 1])


def _mode_2d(c: np.ndarray, w: np.ndarray, bins: int = 64) -> np.ndarray:
    """The peak of the weighted, smoothed 2-D histogram of c (N, 2)."""
    lo = np.percentile(c, 0.5, axis=0)
    hi = np.percentile(c, 99.5, axis=0) + 1e-6
    h, e1, e2 = np.histogram2d(c[:, 0], c[:, 1], bins=bins, range=[[lo[0], hi[0]], [lo[1], hi[1]]], weights=w)
    k = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
    k /= k.sum()
    h = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, h)
    h = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, h)
    i, j = np.unravel_index(int(np.argmax(h)), h.shape)
    return np.array([0.5 * (e1[i] + e1[i + 1]), 0.5 * (e2[j] + e2[j + 1])])


def _robust_log_l(x: np.ndarray, w: np.ndarray, start: float) -> tuple[float, float]:
    """Median and spread of log-luminance x about the mode ``start``,
    refined on the core within 2.5 spreads."""
    med, sig = start, max(0.5 * float(np.std(x)), _MIN_LOG_L_SIGMA)
    for _ in range(4):
        core = np.abs(x - med) < 2.5 * sig
        if core.sum() < 20:
            break
        med = float(np.median(x[core]))
        # MAD of a Gaussian truncated at 2.5 sigma is 0.6571 sigma (not 0.6745)
        sig = max(float(np.median(np.abs(x[core] - med))) / 0.6571, _MIN_LOG_L_SIGMA)
    return med, sig


def _mahalanobis2(c: np.ndarray, mean: np.ndarray, icov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances (N,) of chroma samples c (N, 2) from
    ``mean`` under the inverse covariance ``icov`` (written out: numpy runs
    a three-operand einsum as one unoptimised loop)."""
    d0 = c[:, 0] - mean[0]
    d1 = c[:, 1] - mean[1]
    return icov[0, 0] * d0 * d0 + (icov[0, 1] + icov[1, 0]) * d0 * d1 + icov[1, 1] * d1 * d1


def _robust_chroma(c: np.ndarray, w: np.ndarray, start: np.ndarray):
    """Weighted mean and covariance of the chroma cluster about ``start``,
    refined on its 95 % core (corrected for the truncation)."""
    mean = start.astype(np.float64)
    # start narrow: a wide start would take the neighbouring clusters in
    cov = np.eye(2) * (4 * _MIN_CHROMA_SIGMA) ** 2
    for _ in range(6):
        core = _mahalanobis2(c, mean, np.linalg.inv(cov)) < _CORE_Z ** 2
        if core.sum() < 20:
            break
        wc = w[core]
        mean = (c[core] * wc[:, None]).sum(0) / wc.sum()
        d = c[core] - mean
        cov = (d * wc[:, None]).T @ d / wc.sum() / _CORE_SHRINK
        cov += np.eye(2) * _MIN_CHROMA_SIGMA ** 2
    return mean, cov


def carpet_model(image: np.ndarray, mask: np.ndarray | None = None, step: int = 2) -> CarpetModel:
    """Learn the carpet's colour from the frame: the dominant colour of the
    ground region inside the mask.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB, or (H, W) grey
    mask : (H, W), optional
        Non-zero where the mirror sees the ground (the usable-pixel mask).
    step : int
        Sample every ``step``-th pixel in each axis.

    Returns
    -------
    CarpetModel
    """
    return _fitted(np.asarray(image), mask, step)[0]


def _fitted(img: np.ndarray, mask: np.ndarray | None, step: int):
    """:func:`carpet_model`'s model with what it was fitted on: (model, vv,
    uu, w, samples, d), the subsampled pixels, their weights, their colours
    (RGB, or luminance for a grey model) and their distances from the model
    (None with too few pixels)."""
    vv, uu, w = _weights(mask, img.shape[:2], step)
    grey = is_grey(img)
    L = luminance(img[vv, uu][None])[0] if img.ndim == 3 else img[vv, uu].astype(np.float32)
    if uu.size < 50:
        model = CarpetModel(grey, np.zeros(2), np.zeros((2, 2)), float(np.log(max(np.median(L), 1.0)))
                            if L.size else 4.0, 0.5, 0.0)
        return model, vv, uu, w, L, None
    if grey:
        x = np.log(np.maximum(L, 1.0))
        med, sig = _robust_log_l(x, w, _mode_1d(x, w))
        model = CarpetModel(True, np.zeros(2), np.zeros((2, 2)), med, sig)
        samples = L
    else:
        samples = img[vv, uu].astype(np.float32)
        ok = (L > MIN_LUMINANCE) & (samples.max(axis=1) < SATURATED)
        if ok.sum() < 50:
            ok = np.ones(L.size, bool)
        c = chroma(samples[ok])
        mean, cov = _robust_chroma(c, w[ok], _mode_2d(c, w[ok]))
        in_c = _mahalanobis2(c, mean, np.linalg.inv(cov)) < _CORE_Z ** 2
        x = np.log(np.maximum(L[ok][in_c], 1.0)) if in_c.sum() >= 20 else np.log(np.maximum(L[ok], 1.0))
        wx = w[ok][in_c] if in_c.sum() >= 20 else w[ok]
        med, sig = _robust_log_l(x, wx, _mode_1d(x, wx))
        model = CarpetModel(False, mean, np.linalg.inv(cov), med, sig)
    d = model.distance(samples)
    model.fraction = float((w * (d < 3.0)).sum() / w.sum())
    return model, vv, uu, w, samples, d


def carpet_candidates(image: np.ndarray, mask: np.ndarray | None = None, step: int = 2) -> list[CarpetModel]:
    """The carpet's candidates: the dominant colour of the ground region
    (:func:`carpet_model`), then the dominant colour of the pixels it does
    not call carpet when that covers SECOND_MIN_SHARE of the weighted mask
    or more (its ``fraction`` is that share).

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB, or (H, W) grey
    mask : (H, W), optional
        Non-zero where the mirror sees the ground.
    step : int
        Sample every ``step``-th pixel in each axis.

    Returns
    -------
    list of CarpetModel, the dominant first.
    """
    img = np.asarray(image)
    first, vv, uu, w, samples, d = _fitted(img, mask, step)
    if d is None or w.size < 200 or not first.fraction:
        return [first]
    rest = d >= 3.0
    if rest.sum() < 50:
        return [first]
    rest_mask = np.zeros(img.shape[:2], np.uint8)
    rest_mask[vv[rest], uu[rest]] = 1
    second = carpet_model(img, rest_mask, 2 * step)     # a candidate only: coarser
    # its share of the whole mask, under the whole mask's weights
    second.fraction = float((w * (rest & (second.distance(samples) < 3.0))).sum() / w.sum())
    return [first, second] if second.fraction >= SECOND_MIN_SHARE else [first]
