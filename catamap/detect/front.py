"""The robot's front on a closed outline, by model selection.

The outline's radius about a centre, r(phi), is fitted by a smooth base
(a circle: mean radius and first harmonics, the centre's offset; the image
adds second harmonics, the mirror's non-circular image of a circle) alone,
and by the base plus one front template at angle phi0:

- ``flat``: a chord at the fraction cos(theta) of the radius,
  g = cos(theta) / cos(phi - phi0) - 1 inside |phi - phi0| < theta;
- ``notch`` / ``bump``: a box of half-width w, g = 1 inside |phi - phi0| < w,
  the amplitude's sign telling a notch (inward) from a bump (outward).

Every template's amplitude is linear, so for each template the scan over
phi0 is a few circular correlations (FFT).  The front is taken only when
the best template's reduction of the weighted residual sum of squares is
significant against the plain base: z = sqrt(dRSS) / sigma_eff above
:data:`Z_FRONT`, sigma_eff the residuals' robust scale inflated by their
correlation length.  Masked angles (the posts crossing the outline) and
narrow spikes (a cable, a line or an unmasked post: narrower than half of
:data:`SPIKE_WINDOW_DEG`) get no weight; the rest are Huber-weighted.  A
found front is then refined as the exact shape
(:mod:`catamap.detect.front_shape`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from catamap.detect.front_shape import refine_shape, shape_radius
from catamap.detect.polar import circular_median, wide_runs

N_GRID = 720                     # 0.5-degree resampling of the outline
Z_FRONT = 20.0                   # significance of a front against a plain circle (see docs/decisions.md)
MIN_DEPTH_FRACTION = 0.02        # a front departs at least this fraction of the radius (a real part, not a ripple)
CHORD_HALF_ANGLES_DEG = (12.0, 16.0, 20.0, 25.0, 30.0, 35.0, 40.0, 46.0, 53.0, 60.0)
BOX_HALF_WIDTHS_DEG = (4.0, 6.0, 8.0, 11.0, 14.0, 18.0, 23.0, 29.0, 36.0, 45.0)
HUBER_K = 2.5
SPIKE_WINDOW_DEG = 12.0         # the running median's window that exposes crossings ...
SPIKE_MAX_WIDTH_DEG = 5.0       # ... departures at most this wide: a post, a cable, a line, not a front
WIDTH_SEEDS = (1.15, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5)   # a notch's or bump's half-width, times the template's
HUBER_FLOOR = 0.003               # the Huber scale's floor, a fraction of the radius
BOTTOM_TOL_FRACTION = 0.015      # the heading's line: points this near the front's straight part (of R) ...
BOTTOM_SPAN = 0.8                # ... within this share of its half-width of its middle
BOTTOM_MIN_POINTS = 20
RUNNER_UP_GAP_DEG = 45.0         # a second candidate this far from the best ...
RUNNER_UP_RATIO = 0.5            # ... significant and this deep (of the best's depth) makes the front ambiguous


def _circ_diff(a, b):
    """Signed a - b in degrees, [-180, 180)."""
    return (np.asarray(a) - b + 180.0) % 360.0 - 180.0


def _templates() -> list[tuple[str, float, np.ndarray]]:
    """(kind, size deg, g on the grid centred at angle 0 (N_GRID,)) for every template."""
    d = _circ_diff(np.arange(N_GRID) * 360.0 / N_GRID, 0.0)
    out = []
    for th in CHORD_HALF_ANGLES_DEG:
        inside = np.abs(d) < th
        g = np.zeros(N_GRID)
        g[inside] = math.cos(math.radians(th)) / np.cos(np.radians(d[inside])) - 1.0
        out.append(("flat", th, g))
    for w in BOX_HALF_WIDTHS_DEG:
        out.append(("box", w, (np.abs(d) < w).astype(float)))
    return out


_TEMPLATES = _templates()
# the templates' and their squares' conjugate spectra (n_templates, n_freq): correlations by rfft
_TEMPLATE_FFT_ALL = np.array([np.conj(np.fft.rfft(g)) for _, _, g in _TEMPLATES])
_TEMPLATE_SQ_FFT_ALL = np.array([np.conj(np.fft.rfft(g * g)) for _, _, g in _TEMPLATES])
_TEMPLATE_NORM2 = np.array([float(g @ g) for _, _, g in _TEMPLATES])


def _base(n_harmonics: int) -> np.ndarray:
    """Base columns on the grid (N_GRID, 1 + 2 n_harmonics): 1, cos k phi, sin k phi."""
    t = np.radians(np.arange(N_GRID) * 360.0 / N_GRID)
    cols = [np.ones(N_GRID)]
    for k in range(1, n_harmonics + 1):
        cols += [np.cos(k * t), np.sin(k * t)]
    return np.stack(cols, axis=1)


def _scan(y, w, B, w_mask=None, rows=slice(None)):
    """Per template and phi0 (grid index): amplitude and dRSS of base + template
    over the base alone, weights ``w``; a template needs most of its support
    unmasked in ``w_mask`` (default ``w``).  Returns (amp, drss), each (n_templates, N_GRID),
    or only the templates ``rows`` (an index array or slice).
    Every template's correlations come from one inverse FFT per term."""
    t_fft, tsq_fft, t_norm2 = _TEMPLATE_FFT_ALL[rows], _TEMPLATE_SQ_FFT_ALL[rows], _TEMPLATE_NORM2[rows]
    Bw = B * w[:, None]
    M = B.T @ Bw
    Minv = np.linalg.pinv(M)
    by = Bw.T @ y
    wy_f = np.fft.rfft(w * y)
    wb_f = np.fft.rfft(Bw, axis=0).T                                  # (n_base, n_freq)
    w_f = np.fft.rfft(w)
    m_f = w_f if w_mask is None else np.fft.rfft((w_mask > 0).astype(float))
    sgy = np.fft.irfft(wy_f * t_fft, N_GRID, axis=-1)        # (n_templates, N_GRID)
    sgb = np.fft.irfft(wb_f[:, None, :] * t_fft[None], N_GRID, axis=-1)  # (n_base, n_t, N_GRID)
    sgg = np.fft.irfft(w_f * tsq_fft, N_GRID, axis=-1)
    smask = np.fft.irfft(m_f * tsq_fft, N_GRID, axis=-1)
    # the base's share: sgb . Minv by and sgb . Minv sgb over the base index (tensordot, not a
    # three-operand einsum, which numpy runs as one unoptimised loop)
    num = sgy - np.tensordot(Minv @ by, sgb, axes=(0, 0))
    den = sgg - np.sum(sgb * np.tensordot(Minv, sgb, axes=(1, 0)), axis=0)
    # a template mostly on masked or down-weighted angles fits an outlier, not a front
    ok = (den > 1e-9 * np.maximum(1.0, sgg.max(axis=1, keepdims=True))) & (smask > 0.6 * t_norm2[:, None])
    amp = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
    return amp, np.where(ok, num * amp, 0.0)


def _fit_at(y, w, B, g):
    """Weighted least squares of y on [B, g]: (coefficients, residuals)."""
    A = np.column_stack([B, g]) if g is not None else B
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
    return coef, y - A @ coef


def _sigma_eff(res, w, y_scale):
    """Robust residual scale inflated by the correlation length (grid samples
    of a median-filtered, blurred outline are not independent)."""
    r = res[w > 0]
    s = 1.4826 * float(np.median(np.abs(r - np.median(r)))) + 1e-9
    s = max(s, 1e-4 * float(np.median(np.abs(y_scale))))   # a noise-free outline still has its sampling
    rc = np.clip(res - np.median(r), -3 * s, 3 * s) * (w > 0)
    f = np.fft.rfft(rc)
    ac = np.fft.irfft(f * np.conj(f), N_GRID)
    ac = ac / max(ac[0], 1e-12)
    L = 1.0
    for k in range(1, 40):
        if ac[k] < 0.05:
            break
        L += 2.0 * ac[k]
    return s * math.sqrt(L), s, L


def _uncertainty_deg(drss_row, k, sig2):
    """Heading standard deviation from the curvature of dRSS about its peak
    (grid index k): var = 2 sigma^2 / curvature of RSS."""
    step = 360.0 / N_GRID
    y0, ym, yp = drss_row[k], drss_row[k - 1], drss_row[(k + 1) % N_GRID]
    curv = (2 * y0 - ym - yp) / step ** 2
    off = 0.5 * (ym - yp) / (ym - 2 * y0 + yp) if (ym - 2 * y0 + yp) < 0 else 0.0
    sd = math.sqrt(2.0 * sig2 / curv) if curv > 0 else 180.0
    return float(np.clip(off, -0.5, 0.5)) * step, sd


def _correlation_length(res: np.ndarray) -> float:
    """1 + 2 sum of the residuals' autocorrelation (res in order along the
    line, (n,)) up to its first lag below 0.05: how many neighbours one
    point's error is shared with."""
    n = res.size
    ac = np.correlate(res, res, "full")[n - 1:] / max(float(res @ res), 1e-300)
    below = np.flatnonzero(ac[1:n // 3] < 0.05)
    k_end = int(below[0]) + 1 if below.size else n // 3
    k = np.arange(1, k_end)
    return float(1.0 + 2.0 * np.sum(ac[k] * (1.0 - k / n)))


def _bottom_heading(phi, r, kind, p, sig, L):
    """(heading deg, sd deg) from the front's straight part alone: the
    normal of a line fitted to the points on the flat's chord, the notch's
    bottom or the bump's face (the shape's p of :func:`catamap.detect.front_shape.shape_radius`,
    polar points about its origin), away from its corners.  None with too few
    points.  The walls, which rays from the centre graze, do not enter."""
    cx, cy, R, ph, a, b = (float(v) for v in p)
    dist = {"flat": a, "notch": R - a, "bump": R + a}[kind]
    half = math.sqrt(max(R * R - a * a, 0.0)) if kind == "flat" else b
    t = np.radians(phi)
    x, y = r * np.cos(t) - cx, r * np.sin(t) - cy
    xr = x * math.cos(ph) + y * math.sin(ph)
    yr = -x * math.sin(ph) + y * math.cos(ph)
    tol = max(5.0 * sig, BOTTOM_TOL_FRACTION * R)
    on = (np.abs(xr - dist) < tol) & (np.abs(yr) < BOTTOM_SPAN * half)
    if on.sum() < BOTTOM_MIN_POINTS:
        return None
    ys, xs = yr[on], xr[on]
    A = np.column_stack([np.ones(ys.size), ys - ys.mean()])
    coef, *_ = np.linalg.lstsq(A, xs, rcond=None)
    res = xs - A @ coef
    # the points are correlated: over L grid steps of the whole outline, or, where the
    # edge's own wander is longer (the carpet's texture beside it), over the line's own length
    spread = float(np.sum((ys - ys.mean()) ** 2))
    n_eff = max(L * ys.size / N_GRID, _correlation_length(res[np.argsort(ys)]))
    var = float(np.mean(res * res)) * n_eff / max(spread, 1e-12)
    turn = -math.atan(float(coef[1]))     # the line x = c0 + c1 y has the normal (1, -c1)
    return float(math.degrees(ph + turn) % 360.0), math.degrees(math.sqrt(var))


def _refined(phi, r, keep, kind, size_deg, depth, k_deg, base, sig, L):
    """The exact front shape refined from the scan's seed: (kind, heading deg,
    depth, heading sd deg, [R, cx, cy], (the shape's own heading deg, its sd))
    or None when the refinement wanders off; the heading is the straight
    part's (:func:`_bottom_heading`) when it has enough points."""
    R, cx, cy = base[0], base[1], base[2]
    ph = math.radians(k_deg)
    # the template's edge at size_deg: a notch's walls stand where its bottom line reaches that angle
    tan_w = math.tan(math.radians(min(size_deg, 60.0)))
    if kind == "bump":
        seeds = [("bump", [cx, cy, R, ph, abs(depth), f * R * tan_w / (1 + tan_w)]) for f in WIDTH_SEEDS]
    else:
        seeds = [("flat", [cx, cy, R, ph, R - abs(depth), 0.0])]
        seeds += [("notch", [cx, cy, R, ph, abs(depth), f * (R - abs(depth)) * tan_w]) for f in WIDTH_SEEDS]
    scale = max(2.0 * sig, HUBER_FLOOR * R)
    fits: dict = {}
    ph_k, r_k = phi[keep][::2], r[keep][::2]         # every other point: the shape has few parameters
    c_k, s_k = np.cos(np.radians(ph_k)), np.sin(np.radians(ph_k))

    def cost0(kd, p0):
        e = (shape_radius(np.array(p0, float), kd, c_k, s_k) - r_k) / scale
        return float(np.sum(np.log1p(e * e)))

    # the walls are steps in r(phi): their width has no gradient, so it comes from the seeds;
    # only each kind's best two seeds (by their starting cost) are refined
    for kd in dict.fromkeys(kd for kd, _ in seeds):
        ranked = sorted((p0 for k2, p0 in seeds if k2 == kd), key=lambda p0: cost0(kd, p0))[:2]
        for p0 in ranked:
            fit = refine_shape(ph_k, r_k, kd, np.array(p0, float), scale)
            if kd not in fits or fit[1] < fits[kd][1]:
                fits[kd] = fit
    best = min(fits, key=lambda kd: fits[kd][1])
    if "flat" in fits and best == "notch" and fits["notch"][1] > 0.9 * fits["flat"][1]:
        best = "flat"                         # a notch as wide as the chord is the flat
    p, _, J = fits[best]
    if abs(_circ_diff(math.degrees(p[3]), k_deg)) > 5.0:
        return None
    dep = R - p[4] if best == "flat" else (p[4] if best == "notch" else -p[4])
    # the points are correlated over L grid steps, i.e. L * (points per grid step) points
    cov = np.linalg.pinv(J.T @ J) * sig * sig * L * (len(ph_k) / N_GRID)
    sd = math.degrees(math.sqrt(max(cov[3, 3], 0.0)))
    shape = (float(math.degrees(p[3]) % 360.0), sd)
    line = _bottom_heading(phi[keep], r[keep], best, p, sig, L)
    heading, sd = line if line is not None else shape
    return best, heading, float(dep), sd, [float(p[2]), float(p[0]), float(p[1])], shape


def _not_spikes(y):
    """0 on the grid (N_GRID,) where the outline spikes: departs from its
    running median over SPIKE_WINDOW_DEG by more than 5 robust sigmas and 2 %
    of the radius over at most SPIKE_MAX_WIDTH_DEG (a post, a cable or a line
    crossing it, narrower than any front), widened by 1 degree; else 1."""
    half = int(round(SPIKE_WINDOW_DEG / 2 * N_GRID / 360.0))
    d = y - circular_median(y, half)
    sig = 1.4826 * float(np.median(np.abs(d - np.median(d)))) + 1e-9
    spike = np.abs(d) > max(5.0 * sig, MIN_DEPTH_FRACTION * float(np.median(y)))
    # only narrow runs: at a wide front's corners the median lags, and those are the front's
    if spike.any() and not spike.all():
        spike = spike & ~wide_runs(spike, SPIKE_MAX_WIDTH_DEG)
    grow = int(round(N_GRID / 360.0))
    spike = np.convolve(np.r_[spike[-grow:], spike, spike[:grow]].astype(float), np.ones(2 * grow + 1), "valid") > 0
    return (~spike).astype(float)


def _weights(phi_grid, mask_deg, mask_half_width_deg):
    """1 at the angles ``phi_grid`` (N,), 0 within the masked sectors."""
    w = np.ones(len(phi_grid))
    a = np.asarray(mask_deg, float).ravel()
    if a.size:
        # the nearest masked angle on the circle is one of the two beside phi in sorted order
        phi = np.asarray(phi_grid, float)
        order = np.argsort(a % 360.0, kind="stable")
        i = np.searchsorted((a % 360.0)[order], phi % 360.0)
        lo, hi = a[order][(i - 1) % a.size], a[order][i % a.size]
        near = (np.abs(_circ_diff(phi, lo)) < mask_half_width_deg) | (np.abs(_circ_diff(phi, hi)) < mask_half_width_deg)
        w[near] = 0.0
    return w


def _select(y, B, w0, grid):
    """The best template and angle: chosen unweighted (the front dominates),
    the angle then refined under Huber weights from the model's residuals.
    Returns (template index, grid index, the template's amp and drss (N_GRID,),
    coefficients, residuals, g, weights)."""
    w = w0.copy()
    ti = k0 = None
    for _ in range(2):
        # the second pass refines the angle of the template the first chose: only its row
        amp, drss = _scan(y, w, B, w0, rows=slice(None) if ti is None else [ti])
        if ti is None:
            ti, k0 = (int(i) for i in np.unravel_index(int(np.argmax(drss)), drss.shape))
            amp, drss = amp[ti:ti + 1], drss[ti:ti + 1]
        amp, drss = amp[0], drss[0]
        near = np.abs(_circ_diff(grid, grid[k0])) <= 2.0
        k = int(np.argmax(np.where(near, drss, -np.inf)))
        g = np.roll(_TEMPLATES[ti][2], k)
        coef, res = _fit_at(y, w, B, g)
        # the scale has a floor: on a clean outline the MAD collapses and would weight the front away
        s = max(1.4826 * float(np.median(np.abs(res[w0 > 0]))), HUBER_FLOOR * float(coef[0]))
        a = np.abs(res) / (HUBER_K * s)
        w = w0 * np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12))
    return ti, k, amp, drss, coef, res, g, w


def _runner_up(y_without, w, B, w0, grid, k, sig_eff):
    """(z, depth) of the best second front more than RUNNER_UP_GAP_DEG from
    the first, on the outline with the first one taken away."""
    amp2, drss2 = _scan(y_without, w, B, w0)
    drss2[:, np.abs(_circ_diff(grid, grid[k])) <= RUNNER_UP_GAP_DEG] = -np.inf
    t2, k2 = np.unravel_index(int(np.argmax(drss2)), drss2.shape)
    z2 = math.sqrt(max(float(drss2[t2, k2]), 0.0)) / sig_eff
    return z2, abs(float(amp2[t2, k2]) * float(np.abs(_TEMPLATES[t2][2]).max()))


def _kind_and_depth(ti: int, a_t: float) -> tuple[str, float, float]:
    """(kind, size deg, depth) of template ``ti`` fitted with amplitude ``a_t``:
    a box is a notch (inward) or a bump, an inverted chord a rounded bulge."""
    kind, size, g = _TEMPLATES[ti]
    depth = -a_t * float(g[0]) if kind == "flat" else -a_t
    if kind == "box":
        kind = "notch" if a_t < 0 else "bump"
    elif a_t < 0:
        kind = "bump"
        depth = -abs(depth)
    return kind, size, depth


def fit_front(phi_deg: ArrayLike, r: ArrayLike, mask_deg: ArrayLike = (), mask_half_width_deg: float = 3.0,
              n_harmonics: int = 1, z_threshold: float = Z_FRONT, refine: bool = True) -> dict:
    """The front feature of an outline given in polar form about a centre.

    Parameters
    ----------
    phi_deg, r : array_like (N,)
        The outline's angles (degrees, any convention counter-clockwise) and
        radii (px or mm) about a centre near the body's.
    mask_deg : array_like
        Angles to leave out (the posts crossing the outline), degrees.
    mask_half_width_deg : float
        Half-width of each masked sector, degrees.
    n_harmonics : int
        Harmonics of the smooth base (1: a circle; 2 adds an ellipse).
    z_threshold : float
        Significance required of the front against the base alone.
    refine : bool
        Refine a found front as the exact shape (a circle cut by a chord, a
        notch or a bump: centre, radius, angle and size by robust least
        squares on the points), which removes the templates' grid bias.

    Returns
    -------
    dict
        ``front_found``; ``heading_deg`` (the template's axis, the convention
        of ``phi_deg``; None when not found); ``front_kind`` ("flat", "notch",
        "bump" or "none"); ``front_strength`` (z, the significance);
        ``runner_up_strength`` (the best candidate more than 45 degrees
        away: a front is taken only when it is unique);
        ``heading_sd_deg`` (1-sigma, None when not found); ``depth`` (the
        front's departure at its axis, units of r, inward positive);
        ``size_deg`` (chord half-angle or box half-width); ``base``: the base
        coefficients (mean radius, then a1, b1 (the centre's offset), ...);
        ``sigma`` (robust residual scale, units of r), ``correlation_length``;
        ``second_heading_deg``, ``second_heading_sd_deg``: a second
        opinion on the heading and its sd, the exact shape's when refined
        (the refined heading itself is the normal of the front's straight
        part alone, :func:`_bottom_heading`), else the templates' (None when
        not found).
    """
    phi = np.asarray(phi_deg, float) % 360.0
    rr = np.asarray(r, float)
    ok = np.isfinite(phi) & np.isfinite(rr)
    order = np.argsort(phi[ok])
    grid = np.arange(N_GRID) * 360.0 / N_GRID
    y = np.interp(grid, phi[ok][order], rr[ok][order], period=360.0)
    B = _base(n_harmonics)
    w0 = _weights(grid, np.atleast_1d(np.asarray(mask_deg, float)), mask_half_width_deg) * _not_spikes(y)
    ti, k, amp, drss, coef, res, g, w = _select(y, B, w0, grid)   # amp, drss: template ti's
    sig_eff, sig, L = _sigma_eff(res, w0, y)
    z = math.sqrt(max(float(drss[k]), 0.0)) / sig_eff
    z2, depth2 = _runner_up(y - coef[-1] * g, w, B, w0, grid, k, sig_eff)
    kind, size, depth = _kind_and_depth(ti, float(amp[k]))
    frac_ok = abs(depth) >= MIN_DEPTH_FRACTION * float(coef[0])
    # a front must be unique: a square or a hexagon has no heading
    unique = z2 < z_threshold or depth2 < RUNNER_UP_RATIO * abs(depth)
    found = bool(z >= z_threshold and frac_ok and unique)
    off, sd = _uncertainty_deg(drss, k, sig_eff ** 2)
    heading = float((grid[k] + off) % 360.0)
    if not found:
        coef, _ = _fit_at(y, w, B, None)   # no front: the centre from the circle alone
    base = [float(b) for b in coef[:B.shape[1]]]
    second_heading, second_sd = heading, sd
    if found and refine:
        keep = _weights(phi[ok], np.atleast_1d(np.asarray(mask_deg, float)), mask_half_width_deg) > 0
        keep &= w0[np.round(phi[ok] * N_GRID / 360.0).astype(int) % N_GRID] > 0
        ref = _refined(phi[ok], rr[ok], keep, kind, size, depth, heading, base, sig, L)
        if ref is not None:                # the exact shape: no template's grid bias
            kind, heading, depth, sd, base[:3], (second_heading, second_sd) = ref
    return {"front_found": found, "heading_deg": heading if found else None,
            "front_kind": kind if found else "none", "front_strength": float(z),
            "runner_up_strength": float(z2),
            "heading_sd_deg": float(sd) if found else None, "depth": float(depth), "size_deg": float(size),
            "candidate_deg": heading, "candidate_kind": kind,
            "second_heading_deg": second_heading if found else None,
            "second_heading_sd_deg": float(second_sd) if found else None,
            "base": base, "sigma": float(sig), "correlation_length": float(L)}
