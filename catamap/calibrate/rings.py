"""A ring mat seen by a robot whose mirror is unknown: the rings in the
image, a start for a conic mirror from them, the fit, and a validation that
needs no truth (leave one ring out).

Teams with a calibration mat lay concentric rings at known radii around the
robot (FIELD.md; the cnc-msl frame in ../shared/data has marks at 1, 1.5, 2,
2.5, 3, 4, 5, 6 and 7 m). With the reference calibration as a start the
field fit (:func:`fit_rings`) serves a robot like the reference one; for
another mirror the start must come from the image:

1. the rings' image radii (:func:`ring_radii_px`): radial luminance
   profiles from the rim centre on 180 rays outside the mask, bright peaks,
   the median radius of the k-th peak counted from the centre; the peaks are
   the rings in order, so the k-th is at the k-th radius;
2. the start (:func:`start_for_unknown_mirror`): a conic mirror (apex radius
   and conic constant free, the rim radius and the pixel pitch kept at the
   reference robot's, which fixes the one arbitrary scale), the focal
   length, mtf and hmf fitted so that the trace puts each ring's image
   radius at its ground radius along eight directions and the rim at its
   image radius;
3. the fit: ``field_fit.fit_field`` on the ring pixels with the conic's two
   parameters free as well, the robot's offset from the rings' centre in
   the pose;
4. the validation (:func:`leave_one_ring_out`): each ring in turn is left
   out, the calibration fitted to the others, and the left-out ring's
   pixels mapped: their distance from the rings' centre against the ring's
   radius is an error measured on a ring the fit has not seen.  The same is
   done with the radial-only model (``radial_baseline.RadialModel``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import map_coordinates
from scipy.optimize import least_squares

from catamap.calibrate.field_fit import FIT_PARAMS, FitResult, Frame, fit_field
from catamap.calibrate.frames import prepare_frame
from catamap.calibrate.radial_baseline import fit_radial_model, fit_tan_model
from catamap.detect.features import Features
from catamap.detect.mask import mask_from_features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.geometry import Geometry
from catamap.synth.field import Field, field_from_robot

CONIC_PARAMS = (("mirror.radius_mm", 2.0, "mm"), ("mirror.conic_constant", 0.3, ""))


def _grey(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    return img.astype(np.float32)


def rings_field(radii_mm: ArrayLike, line_width_mm: float = 125.0) -> Field:
    """A calibration mat of concentric rings (centre-line radii, mm) as a
    field model, so that the field fit serves the mat as it is."""
    radii = np.asarray(radii_mm, float)
    arcs = np.c_[np.zeros_like(radii), np.zeros_like(radii), radii, np.zeros_like(radii),
                 np.full_like(radii, 2 * math.pi)]
    ext = 2 * radii.max() + 1000
    return Field(name="rings", length_mm=ext, width_mm=ext, line_width_mm=line_width_mm, border_mm=0.0,
                 arcs=arcs, source="<rings>")


def fit_rings(image: np.ndarray, base: calib_mod.Calibration, radii_mm: ArrayLike, mask: np.ndarray | None = None,
              rim: tuple | None = None, lens: tuple | None = None,
              progress: Callable[[str, float], None] | None = None) -> FitResult:
    """Calibrate from an image of a ring mat centred (roughly) on the robot:
    the robot's offset from the rings' centre is fitted with the rest (the
    heading is meaningless for circles and stays 0).  ``rim`` (u, v,
    radius) and ``lens`` (u, v) px are kept as constraints."""
    fld = rings_field(radii_mm)
    fr, _ = prepare_frame(image, base, mask, fld, rim=rim, lens=lens, pose_hint=(0.0, 0.0, 0.0))
    return fit_field(base, [fr], fld, progress=progress)


def ring_radii_px(image: np.ndarray, centre_px: tuple, mask: np.ndarray | None, n_rings: int, r_min_px: float,
                  r_max_px: float, n_rays: int = 180, prominence: float = 15.0) -> np.ndarray:
    """Image radii (px) of the first ``n_rings`` bright rings outward from
    ``centre_px``: per ray (outside the mask's zeros) the bright peaks of
    the luminance profile between ``r_min_px`` and ``r_max_px``; on the rays
    with at least ``n_rings`` peaks, the median radius of the k-th.

    Returns (n_rings,) float64.  Raises ValueError when fewer than a quarter
    of the rays show that many rings."""
    Y = _grey(image)
    H, W = Y.shape
    radii = np.arange(r_min_px, r_max_px, 0.5)
    found = []
    from scipy.signal import find_peaks  # deferred: scipy.signal and its scipy.stats cost 0.3 s at start-up

    for a in np.radians((np.arange(n_rays) + 0.5) * 360.0 / n_rays):
        u = centre_px[0] + radii * math.cos(a)
        v = centre_px[1] - radii * math.sin(a)
        valid = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        if mask is not None:
            iu = np.clip(np.rint(u).astype(int), 0, W - 1)
            iv = np.clip(np.rint(v).astype(int), 0, H - 1)
            valid &= np.asarray(mask)[iv, iu] > 0
        # the first unbroken run of usable samples (past the body, up to the
        # frame's edge or a post)
        if not valid.any():
            continue
        i0 = int(np.argmax(valid))
        i1 = i0 + (int(np.argmin(valid[i0:])) if not valid[i0:].all() else valid.size - i0)
        p = map_coordinates(Y, [v[i0:i1], u[i0:i1]], order=1)
        pk, _ = find_peaks(p, prominence=prominence, distance=4)
        if pk.size >= n_rings:
            found.append(radii[i0:i1][pk[:n_rings]])
    if len(found) < max(8, n_rays // 4):
        raise ValueError(f"the {n_rings} rings were seen on only {len(found)} of {n_rays} rays "
                         f"between {r_min_px:.0f} and {r_max_px:.0f} px")
    return np.median(np.array(found), axis=0)


def conic_start(size: tuple[int, int], axis_px: tuple, rim_radius_px: float, rho_px: ArrayLike, ranges_mm: ArrayLike,
                flip: bool = False, source: str = "<conic start>",
                base: calib_mod.Calibration | None = None, pull: tuple | None = None,
                on_axis: bool = False) -> calib_mod.Calibration:
    """A conic set-up whose trace puts the pixels at image radii ``rho_px``
    (K,) about ``axis_px`` (the lens axis's image), along eight directions,
    at ground ranges ``ranges_mm`` (K,), and the rim at ``rim_radius_px``.

    The mirror's axis offset is ``base``'s, or zero with ``on_axis`` (the
    curve then is the same in every direction).  The rim radius and the
    pixel pitch stay at ``base``'s (default the
    reference robot's: they fix the one arbitrary scale); the focal length,
    the conic's apex radius and constant, mtf and hmf are fitted.  ``pull``
    = (focal, mtf, hmf) spreads (mm) adds weak priors towards ``base``'s
    values: many set-ups draw the same radial curve, and without them the
    fit may end at a bound (a focal length of 0.5 mm)."""
    W, H = size
    doc = (base or calib_mod.reference()).to_dict()
    for k in ("field_fit", "autocal"):
        doc.pop(k, None)
    doc["camera"]["image_size_px"] = [W, H]
    doc["camera"]["flip_horizontal"] = flip
    su, sv = doc["camera"]["pixel_pitch_mm"]
    sign = 1.0 if flip else -1.0
    # the lens axis meets the image where q = (dx + sign Xu su, 0, dz + Xv sv) = 0
    doc["camera"]["ccd_offset_mm"] = [-sign * (axis_px[0] - (W - 1) / 2) * su, -(axis_px[1] - (H - 1) / 2) * sv]
    m = doc["mirror"]
    doc["mirror"] = {"profile": "conic", "radius_mm": 31.62, "conic_constant": -2.0,
                     "rim_radius_mm": m["rim_radius_mm"], "apex_height_mm": m["apex_height_mm"],
                     "axis_offset_mm": [0.0, 0.0] if on_axis else m["axis_offset_mm"]}
    start = calib_mod.from_dict(doc, source)
    keys = ["camera.focal_mm", "mirror.radius_mm", "mirror.conic_constant", "mirror.apex_height_mm",
            "ground.mirror_height_mm"]
    A, Rh = np.meshgrid(np.linspace(0, 2 * np.pi, 8, endpoint=False), np.asarray(rho_px, float))
    u, v = axis_px[0] + Rh * np.cos(A), axis_px[1] + Rh * np.sin(A)
    want = np.repeat(np.asarray(ranges_mm, float)[:, None], A.shape[1], axis=1)
    x_base = np.array([start.get(k) for k in keys])
    sig = np.array([pull[0], np.inf, np.inf, pull[1], pull[2]]) if pull else None

    def fun(x):
        prior = (x - x_base)[np.isfinite(sig)] / sig[np.isfinite(sig)] if pull else np.empty(0)
        try:
            g = Geometry(start.with_values(dict(zip(keys, x)), validate=False), exact_lens=True)
            X, Y, st = trace.ground_from_pixel(g, u, v)
            rr = analysis.rim_in_image(g)["radius_px"]
        except (calib_mod.CalibrationError, ValueError):   # a conic that ends before the rim
            return np.full(u.size + 1 + prior.size, 1e3)
        e = np.where(st == 0, (np.hypot(X, Y) - want) / (0.02 * want), 50.0)
        return np.r_[e.ravel(), (rr - rim_radius_px) / 0.5, prior]

    # bounds keep the conic a mirror (a runaway start once went to k = -8650)
    lo, hi = [0.5, 1.0, -40.0, 10.0, 50.0], [50.0, 2000.0, 5.0, 2000.0, 20000.0]
    def polish(x0):
        sol = least_squares(fun, x0, x_scale=[0.3, 5.0, 0.5, 10.0, 50.0], bounds=(lo, hi), diff_step=1e-4,
                            max_nfev=300)
        return sol.x, float(np.sqrt(np.mean(sol.fun[:u.size] ** 2)))

    x, rms = polish(np.clip(x_base, lo, hi))
    if rms > SCREEN_ABOVE:
        # the base's basin does not draw the curve: screen the shapes (kept
        # second, as the screen's fit to a rough curve may leave the right basin)
        x2, rms2 = polish(_screened_start(start, keys, fun, np.clip(x_base, lo, hi), rim_radius_px, u, v, want,
                                          lo, hi))
        if rms2 < rms:
            x = x2
    return start.with_values(dict(zip(keys, x)))


# the shapes are screened when the fit from the base leaves this RMS range
# error (in units of the fit's 2 %: 2.5 is 5 %)
SCREEN_ABOVE = 2.5
# the screened shapes: vertex radius over rim radius, conic constant
SCREEN_SHAPES = np.geomspace(0.25, 3.0, 7)
SCREEN_CONICS = -np.geomspace(0.4, 12.0, 8)


def _conic_sag(r: float, radius_mm: float, k: float) -> float:
    """The conic's sag (mm) at radius ``r`` mm; NaN beyond the conic's end."""
    q = 1.0 - (1.0 + k) * r * r / (radius_mm * radius_mm)
    return r * r / (radius_mm * (1.0 + math.sqrt(q))) if q >= 0 else math.nan


def _screened_start(start, keys, fun, x_base, rim_px, u, v, want, lo, hi) -> np.ndarray:
    """The best of ``x_base`` and a grid of conic shapes (:data:`SCREEN_SHAPES`
    x :data:`SCREEN_CONICS`) by ``fun``'s cost, each with the base's focal
    length, mtf set so that the rim images near ``rim_px`` (pinhole, no
    lens correction) and hmf solved by least squares (a pixel's ground
    range is affine in hmf: two traces give it).  From the base's mirror
    offset the polish alone stalled at 0.76 of NuBot's ranges, differently
    in each direction (docs/decisions.md)."""
    best_x, best_c = x_base, float(np.sum(fun(x_base) ** 2))
    focal, rim = x_base[0], start.mirror.rim_radius_mm
    su = start.camera.pixel_pitch_mm[0]
    h1 = x_base[4]
    for s in SCREEN_SHAPES:
        for k in SCREEN_CONICS:
            sag = _conic_sag(rim, s * rim, k)
            if not math.isfinite(sag):
                continue
            mtf = focal * rim / (rim_px * su) - sag
            x = np.array([focal, s * rim, k, mtf, h1])
            if np.any(x < lo) or np.any(x > hi):
                continue
            rr = []
            for h in (h1, 2.0 * h1):
                x[4] = h
                g = Geometry(start.with_values(dict(zip(keys, x)), validate=False), exact_lens=True)
                X, Y, st = trace.ground_from_pixel(g, u, v)
                rr.append(np.where(st == 0, np.hypot(X, Y), np.nan))
            slope = (rr[1] - rr[0]) / h1
            ok = np.isfinite(slope) & (slope > 0)
            if ok.sum() < 0.5 * ok.size:
                continue
            # least squares of (r0 + slope (h - h1) - want) / want over h
            a, b = (slope / want)[ok], ((want - rr[0]) / want)[ok]
            x[4] = float(np.clip(h1 + (a @ b) / (a @ a), lo[4], hi[4]))
            c = float(np.sum(fun(x) ** 2))
            if c < best_c:
                best_x, best_c = x.copy(), c
    return best_x


def start_for_unknown_mirror(size: tuple[int, int], rim: tuple, ring_px: ArrayLike, radii_mm: ArrayLike,
                             flip: bool = False) -> calib_mod.Calibration:
    """A conic set-up whose trace puts the ring radii ``ring_px`` (about the
    rim centre, taken as the lens axis's image) at ``radii_mm`` and the rim
    at its image radius.  ``rim`` = (u, v, radius) px."""
    return conic_start(size, rim[:2], rim[2], ring_px, radii_mm, flip, "<unknown-mirror start>")


@dataclass
class RingMatResult:
    """A ring-mat calibration of an unknown mirror: the fit, its start and the rings found."""

    calib: object               # the fitted calibration
    fit: FitResult              # the field fit's result
    start: object               # the start from the ring radii
    ring_px: np.ndarray         # the rings' image radii found (px)
    frame: Frame                # the ring pixels
    radii_mm: np.ndarray
    line_width_mm: float


def calibrate_ring_mat(image: np.ndarray, radii_mm: ArrayLike, features: Features, line_width_mm: float = 125.0,
                             r_min_fraction: float = 0.2, r_max_fraction: float = 0.97) -> RingMatResult:
    """Fit a conic set-up to one ring-mat frame (see the module docstring).

    ``features`` : catamap.detect.features.Features of the frame (rim, lens, body,
    posts: they make the mask).  The rings are searched between
    ``r_min_fraction`` and ``r_max_fraction`` of the rim radius."""
    img = np.asarray(image)
    H, W = img.shape[:2]
    radii_mm = np.sort(np.asarray(radii_mm, float))
    rim = (float(features.rim["center_px"][0]), float(features.rim["center_px"][1]),
           float(features.rim["radius_px"]))
    mask = mask_from_features((W, H), features.to_dict())
    ring_px = ring_radii_px(img, rim[:2], mask, radii_mm.size, r_min_fraction * rim[2], r_max_fraction * rim[2])
    start = start_for_unknown_mirror((W, H), rim, ring_px, radii_mm)
    fld = rings_field(radii_mm, line_width_mm=line_width_mm)
    grey = _grey(img)
    fr, _ = prepare_frame(grey, start, mask, fld, rim=rim, pose_hint=(0.0, 0.0, 0.0))
    res = fit_field(start, [fr], fld, params=FIT_PARAMS + CONIC_PARAMS)
    return RingMatResult(res.calib, res, start, ring_px, fr, radii_mm, line_width_mm)


def _ring_of(result: RingMatResult) -> np.ndarray:
    """Index of the nearest ring for each of the frame's pixels (under the fit)."""
    x, y, st = result.frame.ground(result.calib)
    X, Y = field_from_robot(result.fit.poses[0], x, y)
    rho = np.hypot(X, Y)
    k = np.argmin(np.abs(rho[:, None] - result.radii_mm[None, :]), axis=1)
    near = np.abs(rho - result.radii_mm[k]) < 0.25 * np.min(np.diff(result.radii_mm))
    return np.where(near & (st == 0), k, -1)


def _subframe(fr, idx):
    return Frame(u_px=fr.u_px[idx], v_px=fr.v_px[idx], res_mm_per_px=fr.res_mm_per_px[idx],
                         pose0=fr.pose0, rim=fr.rim, lens=fr.lens,
                         offset_mm=None if fr.offset_mm is None else (fr.offset_mm[0][idx], fr.offset_mm[1][idx]))


def leave_one_ring_out(result: RingMatResult) -> list[dict]:
    """For each ring: fit the conic set-up and the radial-only model to the
    other rings' pixels, map the left-out ring's pixels with each, and give
    the median and 90th percentile of |distance from the rings' centre -
    the ring's radius| (mm), with the number of pixels."""
    ring = _ring_of(result)
    fr = result.frame
    rows = []
    for k, r_k in enumerate(result.radii_mm):
        train = np.nonzero((ring >= 0) & (ring != k))[0]
        test = np.nonzero(ring == k)[0]
        if test.size < 10:
            continue
        others = np.delete(result.radii_mm, k)
        fld = rings_field(others, line_width_mm=result.line_width_mm)
        sub = _subframe(fr, train)
        sub.pose0 = np.array(result.fit.poses[0])
        res = fit_field(result.start, [sub], fld, params=FIT_PARAMS + CONIC_PARAMS)
        tf = _subframe(fr, test)
        x, y, _ = tf.ground(res.calib)
        X, Y = field_from_robot(res.poses[0], x, y)
        e_full = np.abs(np.hypot(X, Y) - r_k)
        # the radial model starts from a tan(b rho) through the other rings'
        # image radii (from the start calibration's map it matched each ring
        # to its neighbour)
        keep = np.arange(result.radii_mm.size) != k
        rm, pose = fit_radial_model(result.start, sub, fld, pose=tuple(result.fit.poses[0]),
                                            start_ab=fit_tan_model(result.ring_px[keep], others))
        xr, yr = rm.ground_from_pixel(tf.u_px, tf.v_px)
        Xr, Yr = field_from_robot(pose, xr, yr)
        e_rad = np.abs(np.hypot(Xr, Yr) - r_k)
        rows.append({"ring_mm": float(r_k), "pixels": int(test.size),
                     "full_median_mm": float(np.median(e_full)), "full_p90_mm": float(np.percentile(e_full, 90)),
                     "radial_median_mm": float(np.median(e_rad)),
                     "radial_p90_mm": float(np.percentile(e_rad, 90)),
                     "resolution_mm_per_px": float(np.median(fr.res_mm_per_px[test]))})
    return rows
