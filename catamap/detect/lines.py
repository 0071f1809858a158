"""White field-line pixels in the camera image, with sub-pixel centres.

Steger's ridge detector at several scales: for each scale sigma the Hessian
of the Gaussian-smoothed luminance gives, per pixel, the direction n across a
bright ridge (the eigenvector of the most negative eigenvalue) and the
ridge centre's sub-pixel offset ``t = -(n . grad) / (n^T H n)`` along it; a
pixel is a line centre where |t n| <= 0.5 px in both axes.  Lines in a mirror
image are 1 px wide far away and 10 px wide near the robot, so each pixel
keeps the scale with the strongest scale-normalised response
(``-sigma^2 lambda``).  A ridge counts as a field line only if it is
brighter than both sides (and unsaturated, in colour), and both sides,
sampled across the ridge, look like the frame's carpet: the carpet's colour
is learned from the frame (:mod:`catamap.detect.carpet`), green, blue-green
or grey alike.  This rejects walls, people, the lens body and the goals'
nets, which are bright but not bordered by carpet on both sides.  A net seen
against the carpet passes that test; its strands cross everywhere over a
wide region, and the line pixels there are dropped (:func:`_off_meshes`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from catamap.detect.carpet import CarpetModel, carpet_candidates, is_grey, luminance
from catamap.detect.carpet import chroma as chroma_of
from catamap.model import trace
from catamap.model.geometry import CalibrationLike

SCALES_PX = (1.1, 2.0, 3.6)


@dataclass
class LinePixels:
    """Detected line-centre points.

    u_px, v_px : (N,) sub-pixel centre positions
    strength : (N,) scale-normalised ridge strength (luminance units)
    sigma_px : (N,) the scale that found each point
    normal : (N, 2) unit direction across the line in the image (u, v)
    confidence : (N,) 0..1, from strength and colour contrast
    """

    u_px: np.ndarray
    v_px: np.ndarray
    strength: np.ndarray
    sigma_px: np.ndarray
    normal: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return int(self.u_px.size)

    def subset(self, idx: np.ndarray | slice) -> LinePixels:
        """The points at ``idx`` (indices, a boolean (N,) or a slice)."""
        return LinePixels(self.u_px[idx], self.v_px[idx], self.strength[idx], self.sigma_px[idx],
                          self.normal[idx], self.confidence[idx])


def _hessian(L: np.ndarray, sigma: float):
    k = int(np.ceil(3.5 * sigma)) * 2 + 1
    S = cv2.GaussianBlur(L, (k, k), sigma, borderType=cv2.BORDER_REFLECT)
    gx = cv2.Sobel(S, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(S, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    hxx = cv2.Sobel(S, cv2.CV_32F, 2, 0, ksize=1)
    hyy = cv2.Sobel(S, cv2.CV_32F, 0, 2, ksize=1)
    hxy = cv2.Sobel(gx, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    return gx, gy, hxx, hxy, hyy


def _crop_to_mask(img, mask):
    """The image and mask cut to the mask's bounding box plus a margin for
    the filters (the mirror image is a fraction of the frame), and the
    crop's offset (u0, v0)."""
    u0 = v0 = 0
    if mask is not None:
        vs, us = np.nonzero(np.asarray(mask) > 0)
        if us.size:
            pad = 16
            H0, W0 = img.shape[:2]
            u0, v0 = max(int(us.min()) - pad, 0), max(int(vs.min()) - pad, 0)
            u1, v1 = min(int(us.max()) + pad + 1, W0), min(int(vs.max()) + pad + 1, H0)
            img = img[v0:v1, u0:u1]
            mask = np.asarray(mask)[v0:v1, u0:u1]
    return img, mask, u0, v0


def _colour_planes(img):
    """Luminance (BT.601) and chroma max - min, each (H, W) float32; chroma
    None for a grey image."""
    L = luminance(img)
    if is_grey(img):
        return L, None
    rgb = img.astype(np.float32)
    return L, rgb.max(axis=2) - rgb.min(axis=2)


def _ridge_at_scale(L, s):
    """Steger's ridge test at scale ``s``: the response ``-s^2 lambda``, the
    ridge-centre offset (tu, tv), the unit normal (nx, ny) and the
    most-negative eigenvalue lambda, each (H, W)."""
    gx, gy, hxx, hxy, hyy = _hessian(L, s)
    # eigen-decomposition of the 2 x 2 Hessian, most negative eigenvalue
    tr = 0.5 * (hxx + hyy)
    d = np.sqrt(0.25 * (hxx - hyy) ** 2 + hxy ** 2)
    lam = tr - d
    # eigenvector of lam: (hxy, lam - hxx) or (lam - hyy, hxy)
    ax = np.where(np.abs(hxx - lam) > np.abs(hyy - lam), hxy, lam - hyy)
    ay = np.where(np.abs(hxx - lam) > np.abs(hyy - lam), lam - hxx, hxy)
    nrm = np.sqrt(ax * ax + ay * ay) + 1e-12
    nx, ny = ax / nrm, ay / nrm
    resp = -s * s * lam
    den = hxx * nx * nx + 2 * hxy * nx * ny + hyy * ny * ny
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(gx * nx + gy * ny) / den
        tu, tv = t * nx, t * ny
    return resp, tu, tv, nx, ny, lam


def _best_ridges(L, scales, min_strength, ok_mask, noise_k):
    """Per pixel, the strongest scale-normalised ridge response over the
    scales (0 where none) and that scale's offset, normal and sigma.  At
    each scale the response must also beat ``noise_k`` times the robust
    spread of the response over the mask (the sensor noise's ridges)."""
    H, W = L.shape
    best = np.zeros((H, W), np.float32)
    out = {k: np.zeros((H, W), np.float32) for k in ("tu", "tv", "nx", "ny", "sigma")}
    for s in scales:
        resp, tu, tv, nx, ny, lam = _ridge_at_scale(L, s)
        inside = resp[ok_mask][::3]
        floor = noise_k * 1.4826 * float(np.median(np.abs(inside))) if inside.size else 0.0
        ridge = ((lam < 0) & (np.abs(tu) <= 0.5) & (np.abs(tv) <= 0.5) & (resp > best)
                 & (resp > max(min_strength, floor)))
        best[ridge] = resp[ridge]
        out["tu"][ridge] = tu[ridge]
        out["tv"][ridge] = tv[ridge]
        out["nx"][ridge] = nx[ridge]
        out["ny"][ridge] = ny[ridge]
        out["sigma"][ridge] = s
    return best, out


# side samples at these multiples of the line's half-width estimate: the
# nearest that looks like carpet counts (wide lines near the robot, a
# neighbouring line beyond the carpet between two lines)
SIDE_STEPS = (1.0, 1.35, 1.7, 2.2)


def _bordered_by_carpet(L, sm, carpet, chroma, ok_mask, pts, max_carpet_distance):
    """The colour test: on both sides, beyond the line's half-width (about
    sqrt(3) sigma for a bar the scale matched), one of the samples at
    :data:`SIDE_STEPS` must look like the frame's carpet (``carpet.distance``
    of the smoothed image ``sm``) and be 8 levels darker than the line; the line must
    be unsaturated, in colour.  Returns the keep flags and the contrast
    factor of the confidence."""
    H, W = L.shape
    vv, uu, uc, vc, nx, ny, sig = pts
    off = 2.2 * sig + 1.5
    lc = L[vv, uu]
    keep = np.ones(uu.size, bool)
    contrast = np.full(uu.size, np.inf, np.float32)
    for sgn in (-1.0, 1.0):
        found = np.zeros(uu.size, bool)
        side_contrast = np.zeros(uu.size, np.float32)
        for k, step in enumerate(SIDE_STEPS):
            su = np.clip(np.rint(uc + sgn * step * off * nx), 0, W - 1).astype(int)
            sv = np.clip(np.rint(vc + sgn * step * off * ny), 0, H - 1).astype(int)
            if k == 0:
                keep &= ok_mask[sv, su]
            c = lc - L[sv, su]
            good = ok_mask[sv, su] & (c > 8) & (carpet.distance(sm[sv, su]) < max_carpet_distance)
            found |= good
            side_contrast = np.where(good, np.maximum(side_contrast, c), side_contrast)
        keep &= found
        contrast = np.minimum(contrast, side_contrast)
    if chroma is not None:
        keep &= chroma[vv, uu] < 0.6 * lc + 20
    return keep, np.clip(contrast / 60.0, 0, 1)


# a second ground colour is the carpet when it borders this many times the dominant colour's line pixels
CARPET_SWITCH_GAIN = 2.0


def _painted_on(L, sm, carpets, chroma, ok_mask, pts, max_carpet_distance):
    """:func:`_bordered_by_carpet` under the carpet the lines are painted
    on: the dominant colour (``carpets[0]``) unless another candidate
    borders CARPET_SWITCH_GAIN times as many ridge pixels."""
    kept = [_bordered_by_carpet(L, sm, c, chroma, ok_mask, pts, max_carpet_distance) for c in carpets]
    best = kept[0]
    for k in kept[1:]:
        if k[0].sum() >= CARPET_SWITCH_GAIN * max(best[0].sum(), 1):
            best = k
    return best


def _white_of_lines(sm, best, vv, uu):
    """The lines' white under the frame's white balance: the median chroma
    (2,) of the strongest fifth of the ridge candidates."""
    strength = best[vv, uu]
    top = strength >= np.percentile(strength, 80)
    return np.median(chroma_of(sm[vv[top], uu[top]]), axis=0).astype(np.float64)


def _long_runs(uu, vv, keep, shape, min_run):
    """Keep only the kept pixels whose 8-connected chain of kept pixels has
    at least ``min_run`` pixels: a line is a long chain, the sensor noise's
    and the surroundings' ridges are short bits."""
    if min_run <= 1 or not keep.any():
        return keep
    img = np.zeros(shape, np.uint8)
    img[vv[keep], uu[keep]] = 1
    n, lab, stats, _ = cv2.connectedComponentsWithStats(img, connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_run
    big[0] = False
    return keep & big[lab[vv, uu]]


# a junction: the ridges within JUNCTION_RADIUS_PX disagree in direction (the
# coherence of their doubled angles below JUNCTION_COHERENCE, over at least
# JUNCTION_MIN_PIXELS of them); a mesh: at least MESH_MIN_CELLS cells of
# MESH_CELL_PX a side, 8-connected, each with a junction.  A field's lines
# cross in a few cells at a time, even where a whole penalty area spans a
# few cells; a net's strands cross in every cell it covers (docs/decisions.md)
JUNCTION_RADIUS_PX = 4
JUNCTION_COHERENCE = 0.5
JUNCTION_MIN_PIXELS = 6
MESH_CELL_PX = 8
MESH_MIN_CELLS = 40


def _off_meshes(uu, vv, nx, ny, keep, shape):
    """Keep only the kept pixels that are not on a mesh: a goal's net seen
    against the carpet passes the colour test, but its strands cross in
    every few pixels over a wide region, where a field's lines cross at a
    few separate places."""
    if not keep.any():
        return keep
    H, W = shape
    k = np.nonzero(keep)[0]
    planes = np.zeros((3, H, W), np.float32)
    planes[0, vv[k], uu[k]] = 1.0
    planes[1, vv[k], uu[k]] = nx[k] * nx[k] - ny[k] * ny[k]     # the normal's doubled angle
    planes[2, vv[k], uu[k]] = 2.0 * nx[k] * ny[k]
    size = (2 * JUNCTION_RADIUS_PX + 1,) * 2
    n, c, s = (cv2.boxFilter(p, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT) for p in planes)
    junction = (n >= JUNCTION_MIN_PIXELS) & (np.hypot(c, s) < JUNCTION_COHERENCE * n)
    cell = MESH_CELL_PX
    hc, wc = -(-H // cell), -(-W // cell)
    padded = np.zeros((hc * cell, wc * cell), bool)
    padded[:H, :W] = junction
    cells = padded.reshape(hc, cell, wc, cell).any(axis=(1, 3)).astype(np.uint8)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(cells, connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= MESH_MIN_CELLS
    big[0] = False
    if not big.any():
        return keep
    # the mesh's cells and their neighbours (a strand's last piece beyond its last crossing)
    mesh = cv2.dilate(big[lab].astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return keep & ~mesh[vv // cell, uu // cell]


def smoothed(img: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    """The image blurred by a Gaussian of ``sigma`` px, float32, same shape
    (the side samples are single pixels: this takes the sensor noise off)."""
    return cv2.GaussianBlur(np.asarray(img).astype(np.float32), (0, 0), sigma, borderType=cv2.BORDER_REFLECT)


def detect_line_pixels(image: np.ndarray, mask: np.ndarray | None = None, *,
                       scales: tuple[float, ...] = SCALES_PX, min_strength: float = 6.0,
                       max_carpet_distance: float = 4.0, carpet: CarpetModel | None = None,
                       noise_k: float = 4.0, min_run: int = 1) -> LinePixels:
    """Find field-line centre pixels.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB camera frame, or (H, W) grey (three equal
        channels count as grey: the carpet is then judged by luminance).
    mask : (H, W), optional
        Non-zero where real-time analysis may look
        (:func:`catamap.detect.mask.mask_from_features`); points within 2 px
        of its edge are dropped.
    scales : Gaussian scales in pixels.
    min_strength : minimum ``-sigma^2 lambda`` (luminance levels).
    max_carpet_distance : how unlike the carpet (robust standard deviations
        of :meth:`CarpetModel.distance`) each side of a line may be.
    carpet : the carpet model; default learned from the frame inside the
        mask (:func:`catamap.detect.carpet.carpet_candidates`: the dominant
        colour, or another that borders far more of the ridges).
    noise_k : a ridge must be this many robust standard deviations of the
        ridge response over the mask strong (noisy frames raise the bar
        above ``min_strength``).
    min_run : the fewest 8-connected line pixels a chain must have.

    Returns
    -------
    LinePixels
    """
    img, mask, u0, v0 = _crop_to_mask(np.asarray(image), mask)
    if img.ndim == 3 and img.shape[-1] == 1:
        img = img[..., 0]
    H, W = img.shape[:2]
    L, chroma = _colour_planes(img)
    if mask is None:
        ok_mask = np.ones((H, W), bool)
    else:
        ok_mask = cv2.erode((np.asarray(mask) > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    sm = smoothed(img if chroma is not None else L)
    carpets = carpet_candidates(sm, mask) if carpet is None else [carpet]
    best, out = _best_ridges(L, scales, min_strength, ok_mask, noise_k)
    vv, uu = np.nonzero((best > 0) & ok_mask)
    if chroma is not None and uu.size >= 20:
        white = _white_of_lines(sm, best, vv, uu)
        carpets = [c if c.white_chroma is not None else dataclasses.replace(c, white_chroma=white) for c in carpets]
    nx, ny, sig = out["nx"][vv, uu], out["ny"][vv, uu], out["sigma"][vv, uu]
    uc = uu + out["tu"][vv, uu]
    vc = vv + out["tv"][vv, uu]
    strength = best[vv, uu]
    conf = np.clip(strength / (4 * min_strength), 0, 1)
    keep, contrast = _painted_on(L, sm, carpets, chroma, ok_mask, (vv, uu, uc, vc, nx, ny, sig),
                                 max_carpet_distance)
    conf = conf * contrast
    keep = _off_meshes(uu, vv, nx, ny, keep, (H, W))
    idx = np.nonzero(_long_runs(uu, vv, keep, (H, W), min_run))[0]
    return LinePixels(uc[idx].astype(np.float64) + u0, vc[idx].astype(np.float64) + v0, strength[idx],
                      sig[idx], np.c_[nx[idx], ny[idx]], conf[idx])


def ridge_offsets_mm(calib: CalibrationLike, lines: LinePixels, line_width_mm: float,
                     step_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Where a painted line's centre lies on the ground relative to its
    image ridge, mapped: a robot-frame offset (dx, dy) mm per line pixel.

    A ridge detector finds the middle of the line's image (the midpoint of
    its two edges, or for a line narrower than a pixel the centroid of its
    coverage, which is the same).  The mirror compresses the ground more the
    farther it is, so the image midpoint of a line of width w maps to a point
    nearer the robot than the line's centre.  With g(t) = m . G(p + t n) the
    ground position across the line (m the line's ground normal) along the
    image normal n, expanded as g0 + g1 t + g2 t^2, the centre is at
    g0 + g2 w^2 / (4 g1^2) (to first order in g2).

    Parameters
    ----------
    calib : Calibration or Geometry used to map (the starting one)
    lines : the detected line pixels (their ``normal`` is used)
    line_width_mm : the painted line width
    step_px : finite-difference step along the image normal and tangent

    Returns
    -------
    dx_mm, dy_mm : (N,) float64, 0 where the mapping is not defined.
    """
    u, v = lines.u_px, lines.v_px
    nu, nv = lines.normal[:, 0], lines.normal[:, 1]
    h = float(step_px)
    us = np.concatenate([u, u + h * nu, u - h * nu, u - h * nv, u + h * nv])
    vs = np.concatenate([v, v + h * nv, v - h * nv, v + h * nu, v - h * nu])
    x, y, st = trace.ground_from_pixel(calib, us, vs)
    n = u.size
    P = np.stack([x, y], axis=-1).reshape(5, n, 2)
    ok = (st.reshape(5, n) == 0).all(axis=0)
    d1 = (P[1] - P[2]) / (2 * h)                 # along the image normal
    d2 = (P[1] - 2 * P[0] + P[2]) / (h * h)
    along = P[3] - P[4]                           # along the line on the ground
    m = np.stack([-along[:, 1], along[:, 0]], axis=-1)
    with np.errstate(all="ignore"):
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        m *= np.sign((m * d1).sum(axis=1))[:, None]
        g1 = (m * d1).sum(axis=1)
        g2 = 0.5 * (m * d2).sum(axis=1)
        delta = g2 * line_width_mm ** 2 / (4.0 * g1 * g1)
    ok &= np.isfinite(delta) & (np.abs(delta) < 0.25 * line_width_mm)
    delta = np.where(ok, delta, 0.0)
    m = np.where(ok[:, None], m, 0.0)
    return delta * m[:, 0], delta * m[:, 1]
