"""The mirror's outer rim: a first circle from the image alone, then the
radial-derivative search of the chapter, repeated in narrowing windows about
a robust circle fit, and the checks that tell a rim from any other edge."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.detect.errors import NoMirrorError
from catamap.detect.planes import as_planes, planes, smooth
from catamap.detect.polar import (
    N_RAYS,
    edge_strength,
    polar,
    radial_derivative,
    ray_angles,
    subpixel_peak,
)
from catamap.detect.rim_any_mount import SCENE_RATIO_MIN, rim_any_mount, scene_inside_ratio
from catamap.maps.analysis import rim_in_image
from catamap.model.calibration import Calibration
from catamap.util.fit2d import fit_circle_robust, fit_ellipse

N_SECTORS = 6         # independent angular sectors of the rim search (the chapter's six)
STEP_PX = 0.5         # radius step of the search
DARK_GAP_PX = 4.0     # a rim's edge turns dark within this (its blur), a ring of the scene inside it does not
_GAP_SAMPLES = int(round(DARK_GAP_PX / STEP_PX))
OUTERMOST_FRACTION = 0.3   # with no dark mount, each ray's outermost edge this strong against its strongest


def mostly_dark(Y: np.ndarray) -> bool:
    """Whether most of the frame is the dark mount (a mirror that does not
    fill the frame): the median within a quarter-way threshold's double.

    Parameters
    ----------
    Y : ndarray, (H, W)
        Luminance in encoded grey levels.
    """
    lo, med = np.percentile(Y[::2, ::2], [2, 50])
    return bool(med < 2 * (lo + (med - lo) / 4))


def dark_threshold(Y: np.ndarray) -> float:
    """Grey level below which a pixel counts as the dark mount around the
    mirror: a quarter of the way from the darkest pixels (2nd percentile) to
    the median; in a frame that is :func:`mostly_dark`, Otsu's split if higher.

    Parameters
    ----------
    Y : ndarray, (H, W)
        Luminance in encoded grey levels.
    """
    lo, med = np.percentile(Y[::2, ::2], [2, 50])
    t = float(lo + (med - lo) / 4)
    if mostly_dark(Y):
        # the median is the mount's own level: the mount and the mirror are told apart by Otsu's split
        sample = np.clip(Y[::2, ::2], 0, 255).astype(np.uint8)
        t = max(t, float(cv2.threshold(sample, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)[0]))
    return t


def guess_rim(Y: np.ndarray) -> tuple[float, float, float]:
    """A first rim circle from the image alone: the mirror's interior is
    brighter than the dark mount around it.

    With :func:`dark_threshold`, each ray from the bright region's centroid
    ends at its outermost bright pixel; the rays that end inside the frame
    (not at its border) are fitted with a robust circle.  When the mirror
    fills the frame, the frame's centre and half-diagonal.

    Parameters
    ----------
    Y : ndarray, float32, (H, W)
        Luminance in encoded grey levels.

    Returns
    -------
    cu, cv, r : float
        Centre and radius in pixels.
    """
    H, W = Y.shape
    fallback = ((W - 1) / 2, (H - 1) / 2, 0.5 * math.hypot(W, H))
    yb = cv2.GaussianBlur(Y, (0, 0), 2)
    t = dark_threshold(yb)
    bright = yb > t
    if bright.mean() < 0.05:
        return fallback
    vv, uu = np.nonzero(bright)
    c = (float(uu.mean()), float(vv.mean()))
    radii = np.arange(0, math.hypot(W, H), 1.0)
    ang = np.arange(360) + 0.5
    s_, inside = polar(yb[None].astype(np.float32), c, radii, ang)
    b = (s_[0] > t) & inside
    last = np.where(b.any(axis=1), b.shape[1] - 1 - np.argmax(b[:, ::-1], axis=1), 0)
    n_in = inside.sum(axis=1)  # samples before the ray leaves the frame
    ok = (last > 5) & (last < n_in - 3)
    if ok.sum() < 20:
        return fallback
    a = np.radians(ang[ok])
    pu = c[0] + radii[last[ok]] * np.cos(a)
    pv = c[1] - radii[last[ok]] * np.sin(a)
    cu, cv, r, _, _ = fit_circle_robust(pu, pv, scale=3.0, iterations=4)
    if not (0 <= cu < W and 0 <= cv < H) or r > 2 * math.hypot(W, H) or r < 0.1 * min(W, H):
        return fallback
    return cu, cv, r


def _edges_before_dark(e: np.ndarray, y: np.ndarray, inside: np.ndarray, dark_t: float) -> np.ndarray:
    """A window's edges: only those beyond which the ray turns dark (the
    mount) within :data:`DARK_GAP_PX` and stays dark to the end of the window
    or the frame, when 24 rays have one.  Inner field lines may be stronger,
    a bright far wall may lie between a dark ring of the scene and the rim,
    and a bright ring of the scene just inside the rim is followed by the
    mirror's dimmer edge before the mount."""
    n = e.shape[0]
    gap = _GAP_SAMPLES
    yr = np.where(inside, y, -np.inf)
    beyond = np.maximum.accumulate(yr[:, ::-1], axis=1)[:, ::-1]
    beyond = np.r_["1", beyond[:, gap:], np.full((n, gap), -np.inf)]
    dark_after = (beyond < dark_t) & np.r_["1", inside[:, gap:], np.zeros((n, gap), bool)]
    ed = np.where(dark_after, e, 0)
    return ed if np.sum(ed.max(axis=1) > 0) >= 24 else e


def _climb(e: np.ndarray, idx: np.ndarray, steps: int) -> np.ndarray:
    """Each row's index moved uphill in ``e`` to the local maximum it lies
    on (at most ``steps`` samples)."""
    rows = np.arange(e.shape[0])
    last = e.shape[1] - 1
    idx = idx.copy()
    for _ in range(steps):
        here = e[rows, idx]
        left = np.where(idx > 0, e[rows, np.maximum(idx - 1, 0)], -np.inf)
        right = np.where(idx < last, e[rows, np.minimum(idx + 1, last)], -np.inf)
        move = np.where((right > here) & (right >= left), 1, np.where(left > here, -1, 0))
        if not move.any():
            break
        idx += move
    return idx


def _window_edges(sm, centre, r, w, ang, wide, dark_t, sm_dark):
    """Per ray, the strongest edge within ``w`` of radius ``r`` beyond which
    the ray turns dark (in ``sm_dark``, the values of ``dark_t``; every edge
    when too few rays have one, :func:`_edges_before_dark`): radius,
    strength, a usable flag, and (wide search) the window's noise level.
    The narrow windows keep the test (a ray with no such edge keeps its
    strongest): in linear light a bright ring of the scene just inside the
    rim is a stronger edge than the dim mirror's against the mount.  The
    rays are read :data:`DARK_GAP_PX` beyond the window, so that an edge
    near its end can show the dark beyond it."""
    n_rays = ang.size
    radii = np.arange(max(2.0, r - w), r + w + STEP_PX, STEP_PX)
    n = radii.size
    ext = np.r_[radii, radii[-1] + STEP_PX * np.arange(1, _GAP_SAMPLES + 1)]
    s_, inside = polar(sm, centre, ext, ang)
    dark = s_[0] if sm_dark is sm else polar(sm_dark[:1], centre, ext, ang)[0][0]
    e = edge_strength(radial_derivative(s_, STEP_PX))
    e[:, :2] = 0
    e[:, n - 2:] = 0
    # a sample that leaves the frame belongs to no edge; a ray whose edge
    # region touches the frame border is dropped below
    e[~inside] = 0
    noise = None
    if wide:
        # noise level: the median edge strength over the wide window
        noise = float(np.median(e[:, :n][inside[:, :n]])) if inside[:, :n].any() else 0.0
    ed = _edges_before_dark(e, dark, inside, dark_t)[:, :n]
    e, inside = e[:, :n], inside[:, :n]
    if not wide:
        # a ray with no such edge (the mount lit, the frame's border) keeps its strongest: the window is narrow
        none = ed.max(axis=1) <= 0
        ed[none] = e[none]
    if math.isinf(dark_t):
        # no dark mount to look for: the rim is the outermost edge, beyond it the mount is smooth
        strong = ed >= OUTERMOST_FRACTION * ed.max(axis=1, keepdims=True)
        idx = ed.shape[1] - 1 - np.argmax(strong[:, ::-1], axis=1)
    else:
        idx = np.argmax(ed, axis=1)
    # the test may pass only on an edge's dark tail (a dim mount, noise): its peak is the edge
    idx = _climb(e, idx, _GAP_SAMPLES)
    rows = np.arange(n_rays)
    peak = e[rows, idx]
    rr = radii[0] + (idx + subpixel_peak(e, idx)) * STEP_PX
    lo = np.clip(idx - 3, 0, n - 1)
    hi = np.clip(idx + 3, 0, n - 1)
    ok = inside[rows, lo] & inside[rows, hi] & (idx > 1) & (idx < n - 2) & (peak > 0)
    return rr, peak, ok, noise


def _strong_enough(peak, ok, wide, noise):
    """Edges above the noise (wide search) and a quarter of the median."""
    if wide:
        ok &= peak > max(1.5 * noise, 0.5)
    else:
        ok &= peak > 0
    if ok.any():
        ok &= peak > 0.25 * np.median(peak[ok])
    if ok.sum() < 12:
        raise NoMirrorError("no mirror rim found in the image (no consistent circular edge)")
    return ok


def _search(sm_enc, sm_lin, circle, windows, ang, dark_t, size):
    """The search repeated in each window about the last fit: the final
    circle, the edge points (u, v), their inlier flags and the noise level."""
    W, H = size
    cu, cv, r = circle
    pts = None
    noise = None
    for w in windows:
        wide = w == windows[0]
        rr, peak, ok, n_ = _window_edges(sm_enc if wide else sm_lin, (cu, cv), r, w, ang, wide, dark_t, sm_enc)
        noise = n_ if wide else noise
        ok = _strong_enough(peak, ok, wide, noise)
        a = np.radians(ang)
        pu = cu + rr * np.cos(a)
        pv = cv - rr * np.sin(a)
        cu, cv, r, keep, _ = fit_circle_robust(pu[ok], pv[ok], ransac_px=2.0 if wide else 0.0)
        inl = np.zeros(ang.size, bool)
        inl[np.flatnonzero(ok)[keep]] = True
        pts = (pu, pv, inl)
        if not (np.isfinite(r) and r > 0.05 * min(W, H) and r < 3 * math.hypot(W, H)):
            raise NoMirrorError("no mirror rim found in the image (the edge points fit no circle)")
    return (cu, cv, r), pts, noise


def _sectors(ang, inl, in_frame):
    """Inliers per angular sector, and the sectors the frame shows."""
    sector = (ang // (360.0 / N_SECTORS)).astype(int)
    counts = [int(np.sum(inl & (sector == k))) for k in range(N_SECTORS)]
    seen = [k for k in range(N_SECTORS) if np.any(in_frame & (sector == k))]
    return counts, seen


def _contrast_agreement(sm_enc, circle, ang, in_frame):
    """Fraction of rays with the majority's sign of contrast across the
    circle: a rim separates the mirror from its mount on (nearly) every ray
    with the same sign; a chessboard or noise does not."""
    cu, cv, r = circle
    band = np.array([-6.0, -4.0, 4.0, 6.0])
    s_, ins2 = polar(sm_enc[:1], (cu, cv), r + band, ang)
    con = s_[0, :, :2].mean(axis=1) - s_[0, :, 2:].mean(axis=1)
    good = in_frame & ins2.all(axis=1)
    return float(max(np.mean(con[good] > 0), np.mean(con[good] < 0))) if good.any() else 0.0


def _edge_snr(sm_enc, circle, ang, inl, noise):
    """Edge strength at the final circle, in encoded values, over the noise."""
    cu, cv, r = circle
    s_, _ = polar(sm_enc, (cu, cv), r + np.arange(-4.0, 4.5, 0.5), ang)
    e3 = edge_strength(radial_derivative(s_, 0.5))[:, 1:-1].max(axis=1)
    return float(np.median(e3[inl]) / max(noise, 1e-6)) if inl.any() else 0.0


def _check(circle, support, rms, sign_agree, seen_ok, n_seen, sign_needed=0.75, rms_max=1.5):
    # (the edge strength is reported, not tested: a dim rim against a black
    # mount, as on the carpet frame, is weak beside bright scene edges)
    need = min(3, n_seen)
    if support < 0.45 or rms > rms_max or sign_agree < sign_needed or seen_ok < need:
        cu, cv, r = circle
        exc = NoMirrorError(
            "no mirror rim found in the image: the best circle "
            f"(centre ({cu:.0f}, {cv:.0f}) px, radius {r:.0f} px) has edges on {100 * support:.0f} % of its "
            f"visible length (need 45 %), residual {rms:.2f} px (need <= {rms_max:g}), the same contrast on "
            f"{100 * sign_agree:.0f} % (need {100 * sign_needed:.0f} %), {seen_ok} of {n_seen} visible sectors with "
            f"edges (need {need})")
        exc.circle = circle     # a start for the search that assumes no dark mount
        raise exc


def _assess(sm_enc, circle, pts, ang, noise, size, mount_dark=True):
    """The rim's report: coverage, residual, contrast and sectors; raises
    NoMirrorError when they do not make a rim (a mount that is not dark may
    be darker than the scene on some rays and brighter on others: its
    contrast's sign is not tested)."""
    W, H = size
    cu, cv, r = circle
    pu, pv, inl = pts
    a = np.radians(ang)
    fu = cu + r * np.cos(a)
    fv = cv - r * np.sin(a)
    in_frame = (fu >= 1) & (fu <= W - 2) & (fv >= 1) & (fv <= H - 2)
    sectors, seen = _sectors(ang, inl, in_frame)
    support = float(min(1.0, inl.sum() / max(1, in_frame.sum())))
    res = np.hypot(pu[inl] - cu, pv[inl] - cv) - r
    rms = float(np.sqrt(np.mean(res ** 2)))
    sign_agree = _contrast_agreement(sm_enc, circle, ang, in_frame)
    strength = _edge_snr(sm_enc, circle, ang, inl, noise)
    seen_ok = sum(1 for k in seen if sectors[k] >= 3)
    # a mount as bright as the scene beyond the rim hides its edge on some rays: a looser residual
    _check(circle, support, rms, sign_agree, seen_ok, len(seen), *((0.75, 1.5) if mount_dark else (0.0, 2.5)))
    ell = fit_ellipse(pu[inl], pv[inl]) if inl.sum() >= 40 else None
    return {"center_px": [cu, cv], "radius_px": r, "visible_fraction": float(in_frame.mean()),
            "support_fraction": support, "rms_px": rms, "contrast_agreement": sign_agree,
            "edge_snr": strength, "ellipse": ell, "sectors": sectors,
            "u": pu[inl], "v": pv[inl]}


def find_rim(image_or_planes: np.ndarray, guess: tuple[float, float, float] | None = None,
             windows: tuple[float, ...] | None = None, n_rays: int = N_RAYS,
             planes_enc: np.ndarray | None = None, mount_dark: bool = True) -> dict:
    """The mirror's outer rim: the chapter's radial-derivative search, then
    better.

    From a first circle (``guess``, e.g. from :func:`rim_guess_from_calib`;
    else :func:`guess_rim`), every ray of the polar grid looks for the
    strongest edge of luminance and chrominance within a window about the
    current circle; sub-pixel positions by parabolic interpolation; rays
    whose edge leaves the frame are dropped (the rim of the reference robot
    is cut at the top and bottom).  Every search takes the edge beyond
    which the ray stays dark (the mount), dark in encoded values
    ``planes_enc`` if given; the first, wide one finds its edges in those
    values too (a dark mount against a dim mirror is a weak edge in linear
    light), the narrow ones in linear values.  The rim is then
    fitted (robust geometric circle) and the search repeated with a narrower
    window, three times as in the chapter.  Edge points are rejected when
    weak, or off the fit by more than 3 robust sigma; the six angular
    sectors each must keep edges for the rim to count as seen.

    Parameters
    ----------
    image_or_planes : ndarray
        (H, W, 3) or (H, W) uint8 image, or its float32 planes (3, H, W)
        (see :func:`catamap.detect.planes.planes`).
    guess : (u, v, r) in pixels, optional
    windows : half-widths of the successive searches in pixels, optional
    n_rays : int
    planes_enc : ndarray, float32, (3, H, W), optional
        The planes in encoded values (gamma 1); from a uint8 image that is
        :func:`mostly_dark`, taken from it when not given.
    mount_dark : bool
        Whether the mount beyond the rim is dark: False drops the dark test
        and the contrast's sign (:mod:`catamap.detect.rim_any_mount`).

    Returns
    -------
    dict
        ``center_px``, ``radius_px``, ``visible_fraction`` (of the fitted
        circle inside the frame), ``support_fraction`` (of the in-frame rays
        with an inlier edge), ``rms_px``, ``contrast_agreement``,
        ``edge_snr``, ``ellipse`` (or None), ``sectors`` (inliers per sector)
        and the inlier edge points ``u``, ``v`` ((N,) pixels).

    Raises
    ------
    NoMirrorError
        When no consistent rim is found.
    """
    pl = as_planes(image_or_planes, three=True)
    P, H, W = pl.shape
    if float(pl[0].std()) < 2.0:
        raise NoMirrorError("no mirror in the image: it is blank (no contrast)")
    pe = planes_enc if planes_enc is not None else pl
    raw = np.asarray(image_or_planes)
    if planes_enc is None and raw.dtype == np.uint8:
        # a frame mostly dark around a mirror that does not fill it is split in encoded values
        enc = planes(raw, gamma=1.0)
        pe = enc if mostly_dark(enc[0]) else pl
    circle = guess if guess is not None else guess_rim(pe[0])
    r = circle[2]
    dark_t = dark_threshold(pe[0]) if mount_dark else -math.inf
    sm_lin = smooth(pl, 1.0)
    sm_enc = smooth(pe, 1.0) if pe is not pl else sm_lin
    ang = ray_angles(n_rays)
    if windows is None:
        windows = (max(25.0, 0.12 * r), 8.0, 4.0) if guess is not None else (max(40.0, 0.35 * r), 12.0, 5.0, 3.0)
    circle, pts, noise = _search(sm_enc, sm_lin, circle, windows, ang, dark_t, (W, H))
    return _assess(sm_enc, circle, pts, ang, noise, (W, H), mount_dark)


def rim_guess_from_calib(calib: Calibration | None, size: tuple[int, int]) -> tuple[float, float, float] | None:
    """The rim circle a calibration predicts (analysis.rim_in_image).

    Parameters
    ----------
    calib : Calibration or None
    size : (W, H) of the image in pixels

    Returns
    -------
    (u, v, r) in pixels, or None without a calibration for this image size.
    """
    if calib is None or tuple(calib.image_size) != tuple(size):
        return None
    r = rim_in_image(calib)
    return (r["center_px"][0], r["center_px"][1], r["radius_px"])


def rim_from_either_guess(pl: np.ndarray, pe: np.ndarray, guess: tuple[float, float, float] | None) -> dict:
    """The rim from the calibration's circle, and from the image's own guess
    when that fails or fits poorly: a knock within MODEL.md's ranges moves
    the rim's image by up to about 50 px in radius and 32 px in centre,
    beyond the calibration guess's first window.  The better fit wins.
    Where neither finds a rim, or the one found has no scene inside it
    (:func:`catamap.detect.rim_any_mount.scene_inside_ratio`: the robot's
    body, say), the search that assumes no dark mount runs
    (:func:`catamap.detect.rim_any_mount.rim_any_mount`), and its circle
    replaces the first only when larger.

    Parameters
    ----------
    pl, pe : ndarray, float32, (3, H, W)
        The planes in linear and in encoded values.
    guess : (u, v, r) in pixels, or None

    Returns
    -------
    dict, as :func:`find_rim`, with ``scene_ratio`` (and
    ``outside_edge_share`` from the search that assumes no dark mount)
    """
    tries, starts = [], [guess] if guess is not None else []
    first_error = None
    for g in ((guess, None) if guess is not None else (None,)):
        try:
            rim = find_rim(pl, g, planes_enc=pe)
        except NoMirrorError as exc:
            first_error = first_error or exc
            starts += [exc.circle] if getattr(exc, "circle", None) is not None else []
            continue
        tries.append(rim)
        if rim["rms_px"] <= 0.5 and rim["support_fraction"] >= 0.8:
            break   # a clean fit: no need for the other guess
    best = min(tries, key=lambda r: r["rms_px"] / max(r["support_fraction"], 1e-3)) if tries else None
    sm_enc = smooth(pe, 1.0)
    if best is not None:
        best["scene_ratio"] = scene_inside_ratio(sm_enc, (best["center_px"][0], best["center_px"][1],
                                                          best["radius_px"]))
        if best["scene_ratio"] >= SCENE_RATIO_MIN:
            return best
        starts.append((best["center_px"][0], best["center_px"][1], best["radius_px"]))
    # no dark mount found, or the circle found has no scene inside (the robot's body, say): the mount
    # may be lit; a circle found so replaces the first only outside it (the rim is the outermost)
    try:
        other = rim_any_mount(pe, lambda g: find_rim(pl, g, planes_enc=pe, mount_dark=False), sm_enc, starts,
                              beyond_px=best["radius_px"] + 2.0 if best is not None else 0.0)
    except NoMirrorError:
        if best is None:
            raise first_error from None
        return best
    return other if best is None or other["radius_px"] > best["radius_px"] + 2.0 else best
