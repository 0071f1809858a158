"""Any mirror, from the frame alone: ``catamap calibrate FRAME --field FIELD
--mirror unknown`` with no base file.

1. the features with no calibration (the rim guessed from the image), the
   generic start (catamap.calibrate.start.base_for_frame), the mask and the
   line pixels;
2. the coarse global search over what one frame cannot pin down, the
   radial mapping and the robot's pose (catamap.calibrate.radial_search),
   the field's symmetric twins left out, and the best few refined;
3. each refined radial model turned into a conic set-up
   (catamap.calibrate.rings.conic_start, then the rim circle), the field
   fit with the conic's two parameters free (catamap.calibrate.field_fit),
   the lowest robust cost kept;
4. with ``asphere="auto"``, when the conic leaves a median line residual
   above ASPHERE_TRIGGER_PX, the even asphere (a4, a6 free from 0) is
   fitted from the conic result and kept only when it lowers the robust
   cost by ASPHERE_GAIN (``"always"`` keeps it, ``"never"`` skips it).

The sensor spin (camera.ccd_rotation_deg[0]) is not fitted (one frame
cannot tell a spin of the sensor from a turn of the robot): it is
``spin_deg``, from the body's front or the user, 0 by default.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from catamap.calibrate import radial_search
from catamap.calibrate.errors import StepError
from catamap.calibrate.field_fit import FIT_PARAMS, TILT_UNMEASURED_SIGMA_DEG, FitResult, fit_field
from catamap.calibrate.frames import prepare_frame
from catamap.calibrate.rim_lens import TILT_KEYS
from catamap.calibrate.rings import CONIC_PARAMS, conic_start
from catamap.calibrate.start import base_for_frame, frame_circles
from catamap.calibrate.verdict import line_recall
from catamap.detect.features import Features, find_features
from catamap.detect.lines import detect_line_pixels
from catamap.detect.mask import mask_from_features
from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.errors import CalibrationError
from catamap.model.geometry import Geometry
from catamap.synth.field import Field, field_from_robot
from catamap.util import workers

ASPHERE_PARAMS = (("mirror.coefficients[0]", 1e-7, ""), ("mirror.coefficients[1]", 1e-9, ""))
# the asphere must lower the robust cost by this fraction to be kept
ASPHERE_GAIN = 0.10
# ... and is tried ("auto") only when the conic leaves this median line residual (px)
ASPHERE_TRIGGER_PX = 0.15
MIN_LINE_PIXELS = 30
FITS_TO_TRY = 2
# the two starts of the mirror's axis offset fitted from each candidate (start_from_radial's on_axis):
# neither is the better on every frame, and one frame's line fit cannot tell them apart beforehand
MIRROR_STARTS = (False, True)
# two fits whose scores differ by less than this many paired standard errors of their line costs
# are told apart by nothing in the frame
INDISTINCT_SE = 2.0
MAX_POINTS = 1000
# the conic start's weak priors towards the generic base (focal, mtf, hmf spreads, mm)
START_PULL = (0.5, 20.0, 150.0)
# the field fit's priors on what the conic start only guesses (from a rough radial model, not a
# measurement), widened from a knock's (FIT_PARAMS, CONIC_PARAMS) to that guess's own spread: about
# 200 mm of mirror height, 0.9 mm of focal length, 10 mm of vertex radius, 0.9 of conic constant and
# 24 mm of apex height; a knock's priors held each fit near its start (docs/decisions.md)
START_GUESS_WIDEN = {"ground.mirror_height_mm": 5.0, "camera.focal_mm": 3.0, "mirror.radius_mm": 5.0,
                     "mirror.conic_constant": 3.0, "mirror.apex_height_mm": 3.0}
# the fits hold the sensor tilt at FIT_PARAMS' 0.3 degree about the generic start's zero, which nothing
# measured (a wider prior made the fits worse, docs/decisions.md): their covariance counts its real spread
UNMEASURED_SPREAD = dict.fromkeys(TILT_KEYS, TILT_UNMEASURED_SIGMA_DEG)
# the coarse ranking is rough (independent frame 2's pose came 4th of 8, refined
# 0.13 against >= 0.46; NuBot frame a's model 5th): all of this many are refined
MAX_REFINED = 8
# the fitted map's ranges may differ from the search's radial model by at most this factor
MAX_SCALE_CHANGE = 1.3
# the fit's robust cost: 90 to 170 on the independent frames, 1e8 and more once it ran away (NuBot)
MAX_ROBUST_COST = 1e4
# the rings at which a kept asphere's map is compared with the conic's (mm)
PROFILE_RINGS_MM = (1000.0, 2000.0, 3000.0)


def diverged(step: str, exc: CalibrationError) -> StepError:
    """The step-named error for a calibration that came out of ``step``
    invalid (``exc`` from validation, which names the key)."""
    m = re.search(r"got (\S+)", str(exc))
    what = f" went to {m.group(1).rstrip(',.')}" if m else ": " + str(exc).split(": ")[-1]
    return StepError(f"{step} diverged", f"{exc.key}{what}")


@dataclass
class UnknownMirrorResult:
    """A calibration of an unknown mirror from one frame.

    calib : the fitted Calibration; fit : its FitResult; pose : (x_mm, y_mm,
    heading_rad) on the field; profile : "conic" or "asphere"; search : the
    global search's evidence (best_cost, runner_up_cost: mean bounded cost
    per pixel, 0..1, of the best and the runner-up refined radial models,
    their ratio margin (NaN when no runner-up; below ~1.2 the frame is
    ambiguous), the refined models, the scores of the fits tried (fit_scores) and
    scale_vs_search); flip_horizontal : the image
    delivered mirror-flipped; lines_uv : (N, 2) the line pixels found.
    """

    calib: calib_mod.Calibration
    fit: FitResult
    pose: tuple
    profile: str
    flip_horizontal: bool
    search: dict
    lines_uv: np.ndarray
    timings_ms: dict = field(default_factory=dict)
    # "conic" (and "asphere" when tried): FitResult; "asphere_error": why the asphere was dropped;
    # "alternatives": [(score, FitResult, line_costs)] of every conic fit that did not fail (the best is "conic")
    fits: dict = field(default_factory=dict)


def start_from_radial(size: tuple[int, int], cand: radial_search.RadialCandidate, rim: tuple, base:
                      calib_mod.Calibration, flip: bool = False, spin_deg: float = 0.0,
                      on_axis: bool = False) -> calib_mod.Calibration:
    """A conic set-up that reproduces the radial model ``cand`` (image radii
    0.1 to 0.85 of the rim radius about its centre, which becomes the lens
    axis's image) and the rim circle ``rim`` = (u, v, radius) px, with the
    sensor spin ``spin_deg``.  The mirror starts on the lens axis
    (``on_axis``) or at ``base``'s axis offset (which puts the rim about the
    lens centre found), then moves to meet the rim.  Raises StepError when
    no valid conic does."""
    rho = np.linspace(0.1, 0.85, 16) * rim[2]
    ranges = cand.range_mm(rho)
    try:
        c = conic_start(size, (cand.cu, cand.cv), rim[2], rho, ranges, flip, "<unknown-mirror start>", base=base,
                        pull=START_PULL, on_axis=on_axis)
        c = c.with_values({"camera.ccd_rotation_deg[0]": float(spin_deg)})
    except CalibrationError as exc:
        raise diverged("mirror start", exc) from exc
    keys = ["mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]", "mirror.apex_height_mm",
            "ground.mirror_height_mm"]
    # the rim circle (a precise measurement) and the radial model's ranges
    # (a rough one, 2 %) together: moving the mirror off the lens axis to
    # meet the rim alone bends the map away from the model
    A, R = np.meshgrid(np.linspace(0, 2 * np.pi, 8, endpoint=False), rho[::3])
    u, v = cand.cu + R * np.cos(A), cand.cv + R * np.sin(A)
    want = cand.range_mm(R)

    def rim_fit(x):
        g = Geometry(c.with_values(dict(zip(keys, x)), validate=False), exact_lens=True)
        ri = analysis.rim_in_image(g, n=96)
        X, Y, st = trace.ground_from_pixel(g, u, v)
        e = np.where(st == 0, (np.hypot(X, Y) - want) / (0.02 * want), 50.0)
        return np.r_[(ri["center_px"][0] - rim[0]) / 0.5, (ri["center_px"][1] - rim[1]) / 0.5,
                     (ri["radius_px"] - rim[2]) / 0.5, e.ravel()]

    x = least_squares(rim_fit, np.array([c.get(k) for k in keys]), x_scale=[0.5, 0.5, 5.0, 20.0], diff_step=1e-5,
                      max_nfev=60).x
    try:
        return c.with_values(dict(zip(keys, x)))
    except CalibrationError as exc:
        raise diverged("mirror start (rim circle)", exc) from exc


def pose_in_calibration(cand: radial_search.RadialCandidate, calib: calib_mod.Calibration, flip: bool) -> tuple:
    """The candidate's pose re-expressed in ``calib``'s robot frame (the two
    differ by a turn, the sensor spin's, and a small shift)."""
    W, H = calib.image_size
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    r = 0.5 * math.hypot(W, H) * 0.25
    u, v = cand.cu + r * np.cos(a), cand.cv + r * np.sin(a)
    xr, yr = cand.ground(u, v, flip)
    xc, yc, st = trace.ground_from_pixel(calib, u, v)
    ok = st == 0
    if ok.sum() < 4:
        return cand.pose
    d = float(np.angle(np.mean(np.exp(1j * (np.arctan2(yc[ok], xc[ok]) - np.arctan2(yr[ok], xr[ok]))))))
    return (cand.pose[0], cand.pose[1], cand.pose[2] - d)


def _fit(image, start, mask, fld, rim, lens, pose, params, step, lines=None):
    """prepare_frame and fit_field, a validation failure named as the step's
    (``lines``: the frame's line pixels, when already found)."""
    fr, lines = prepare_frame(image, start, mask, fld, rim=rim, lens=lens, pose_hint=pose, max_points=MAX_POINTS,
                              lines=lines)
    try:
        return fit_field(start, [fr], fld, params=params, stop_invalid=True, spread=UNMEASURED_SPREAD), lines
    except CalibrationError as exc:
        raise diverged(step, exc) from exc


def scale_against(calib: calib_mod.Calibration, cand: radial_search.RadialCandidate) -> float:
    """Median ratio of ``calib``'s ground ranges to the radial model's, along
    eight image radii at 0.2 to 0.7 of the rim radius (1 when the fit kept
    the search's scale; NaN when nothing maps)."""
    A, R = np.meshgrid(np.linspace(0, 2 * np.pi, 8, endpoint=False), np.linspace(0.2, 0.7, 6) * cand.rim_px)
    x, y, st = trace.ground_from_pixel(calib, cand.cu + R * np.cos(A), cand.cv + R * np.sin(A))
    ok = st == 0
    return float(np.median(np.hypot(x[ok], y[ok]) / cand.range_mm(R[ok]))) if ok.any() else math.nan


def _check_scale(res: FitResult, cand: radial_search.RadialCandidate, step: str) -> None:
    """Raise StepError when the fit's cost blew up (MAX_ROBUST_COST)
    or the fit shrank or stretched the map away from the search's radial
    model (the bounded cost in pixels of the start's resolution rewards a
    shrinking map once the lines are lost)."""
    cost = res.cost_px["robust"]
    if not cost < MAX_ROBUST_COST:
        raise StepError(f"{step} diverged", f"its cost went to {cost:.3g} (the rim, lens and line "
                                   "residuals are not met)")
    k = scale_against(res.calib, cand)
    if not (1 / MAX_SCALE_CHANGE < k < MAX_SCALE_CHANGE):
        raise StepError(f"{step} diverged", f"the map's scale went to {k:.2f} times the global "
                                   "search's (the lines were lost)")


def to_asphere(calib: calib_mod.Calibration) -> calib_mod.Calibration:
    """The conic set-up as an even asphere with a4 = a6 = 0 (the same surface)."""
    d = calib.to_dict()
    m = d["mirror"]
    d["mirror"] = {"profile": "asphere", "radius_mm": m["radius_mm"], "conic_constant": m["conic_constant"],
                   "coefficients": [0.0, 0.0], "rim_radius_mm": m["rim_radius_mm"],
                   "apex_height_mm": m["apex_height_mm"], "axis_offset_mm": m["axis_offset_mm"]}
    d.pop("field_fit", None)
    return calib_mod.from_dict(d, "<unknown-mirror asphere start>")


def line_costs(calib: calib_mod.Calibration, pose: tuple, lines, fld: Field, n_points: int = 2000) -> np.ndarray:
    """(N,) the bounded line cost (0..1; the radial search's at its finest,
    3 % of each pixel's range; 1 where the trace misses) of up to
    ``n_points`` of the frame's line pixels, always the same ones, under
    ``calib`` at ``pose``."""
    idx = np.linspace(0, len(lines) - 1, min(n_points, len(lines))).astype(int)
    x, y, st = trace.ground_from_pixel(calib, lines.u_px[idx], lines.v_px[idx])
    out = np.ones(idx.size)
    ok = st == 0
    if ok.any():
        d = fld.distance_to_lines(*field_from_robot(pose, x[ok], y[ok]))
        c = radial_search.cost_scale_mm(x[ok], y[ok], radial_search.REFINE_FRACTIONS[-1])
        out[ok] = np.where(np.isfinite(d), d * d / (c * c + d * d), 1.0)
    return out


def _ring(m, r, radius_mm: float) -> np.ndarray:
    """The pixels of map ``m`` (ground ranges ``r``, mm) within 10 % of ``radius_mm``."""
    return (m.status == 0) & (np.abs(r - radius_mm) < 0.1 * radius_mm) & np.isfinite(m.resolution_mm_per_px)


def determinacy(fitted: list, best: FitResult) -> dict:
    """Whether the frame pins the map down: of the other fits (``fitted``:
    [(score, FitResult, line_costs)]), those the lines cannot tell from the
    best (score within INDISTINCT_SE paired standard errors of the line
    cost), and the largest median difference of their ground ranges from the
    best's at 0.9 to 1.1 m (mm), with the best map's resolution there."""
    s0, _, b0 = next(f for f in fitted if f[1] is best)
    m0 = compute_map(best.calib)
    r0 = np.hypot(m0.x_mm, m0.y_mm)
    ring = _ring(m0, r0, 1000.0)
    out = {"indistinct": 0, "spread_1m_mm": 0.0,
           "resolution_1m_mm": float(np.median(m0.resolution_mm_per_px[ring])) if ring.any() else None}
    for sc, r, costs in fitted:
        if r is best:
            continue
        diff = costs - b0
        se = float(np.std(diff) / math.sqrt(max(diff.size, 1)))
        if sc - s0 > INDISTINCT_SE * se:
            continue
        m = compute_map(r.calib)
        both = ring & (m.status == 0)
        if both.any():
            out["indistinct"] += 1
            out["spread_1m_mm"] = max(out["spread_1m_mm"],
                                      float(np.median(np.abs(np.hypot(m.x_mm, m.y_mm)[both] - r0[both]))))
    return out


def profile_spread(kept: FitResult, other: FitResult, radii_mm=PROFILE_RINGS_MM) -> list[dict]:
    """How far the maps of two profiles fitted to the same lines (the
    asphere kept and the conic it beat) lie apart: per ring about
    ``radii_mm`` (within 10 %), the median difference of their ground
    ranges (``spread_mm``) and the kept map's median resolution there
    (``resolution_mm_per_px``); a ring that either map does not reach is left out."""
    m0, m1 = compute_map(kept.calib), compute_map(other.calib)
    r0, r1 = np.hypot(m0.x_mm, m0.y_mm), np.hypot(m1.x_mm, m1.y_mm)
    rows = []
    for radius in radii_mm:
        ring = _ring(m0, r0, radius) & (m1.status == 0)
        if ring.any():
            rows.append({"r_mm": float(radius), "spread_mm": float(np.median(np.abs(r1[ring] - r0[ring]))),
                         "resolution_mm_per_px": float(np.median(m0.resolution_mm_per_px[ring]))})
    return rows


def _search(lines, centre, rim, fld, flip, mask, prog):
    """Step 2 of the module docstring: the best MAX_REFINED coarse
    candidates refined and judged (cost and recall); best score first."""
    prog("global search: radial mapping and pose", 0.3)
    cands = radial_search.coarse_search(lines, centre, rim[2], fld, flip=flip, top=MAX_REFINED, mask=mask)
    if not cands:
        raise StepError("global search", f"too few line pixels inside the mirror ({len(lines)})")
    prog("refining the best radial models", 0.45)
    batch = workers.Batch()     # shared with the worker process
    for c in cands:
        batch.add(radial_search.refine, c, lines, rim[2], fld, flip=flip)
    refined = radial_search.judge(batch.gather(), lines, fld, mask, flip)
    return radial_search.distinct(refined, fld, len(refined))


def warm_for_field_fits() -> None:
    """The worker process's warm-up for field fits: this module's imports
    (the calibration chain's), and the kernels' first calls: a trace, and
    the fits' batched one."""
    g = Geometry(calib_mod.reference())
    trace.ground_from_pixel(g, np.array([320.0]), np.array([100.0]))
    trace.ground_from_pixel_many([Geometry(g.calib, exact_lens=True)], np.array([320.0]), np.array([100.0]))


def fit_params(wide: bool = True) -> tuple:
    """The conic fit's parameters and prior spreads: a knock's, with those
    the start only guesses widened (START_GUESS_WIDEN) when ``wide``."""
    return tuple((k, s * (START_GUESS_WIDEN.get(k, 1.0) if wide else 1.0), u) for k, s, u in FIT_PARAMS + CONIC_PARAMS)


def conic_fit(img, cand, rim, base, mask, fld, lens, flip, spin_deg, on_axis, lines, wide=True) -> tuple:
    """One field fit of step 3 from ``cand`` and one mirror start: (score,
    FitResult, LinePixels, line_costs), or the StepError that stopped it
    (returned: a task of the worker process).  ``wide``: see :func:`fit_params`."""
    try:
        start = start_from_radial(img.shape[1::-1], cand, rim, base, flip, spin_deg, on_axis)
        res, ln = _fit(img, start, mask, fld, rim, lens, pose_in_calibration(cand, start, flip),
                       fit_params(wide), "field-line fit", lines)
        _check_scale(res, cand, "field-line fit")
    except StepError as exc:
        return exc
    recall = line_recall(res.calib, res.poses[0], fld, lines, mask)["recall"]
    costs = line_costs(res.calib, res.poses[0], lines, fld)
    return float(np.mean(costs)) + 1.0 - (recall or 0.0), res, ln, costs


def _conic_fits(img, cands, rim, base, mask, fld, lens, flip, spin_deg, prog, lines):
    """Step 3: conic starts and field fits for the best FITS_TO_TRY
    candidates (and the next ones while fewer have fitted: no conic
    reproduces the model, or the fit diverged), from both mirror starts
    (MIRROR_STARTS), shared with the worker process; the fit kept is the
    lowest mean :func:`line_costs` plus the share of the lines in view not
    seen (catamap.calibrate.verdict.line_recall), on the same pixels for
    every fit.  The search's radial model is rough: its runner-up,
    refitted, is sometimes the better map (render 2 of
    bench/nubot_compare.py: 5 mm against 32 mm at 1 m).  The fits hold the
    start's guesses loosely (:func:`fit_params`); when every one of them
    diverges, they run again with a knock's priors.  The last failure is
    raised when all fail.  Returns (FitResult, LinePixels, the candidate,
    [(score, FitResult, line_costs)] of every fit that did not fail, the
    ``wide`` of :func:`fit_params` they had)."""
    args = (img, cands, rim, base, mask, fld, lens, flip, spin_deg, prog, lines)
    try:
        return (*_conic_fits_with(*args, wide=True), True)
    except StepError:
        return (*_conic_fits_with(*args, wide=False), False)


def _conic_fits_with(img, cands, rim, base, mask, fld, lens, flip, spin_deg, prog, lines, wide):
    """:func:`_conic_fits` with the priors of ``fit_params(wide)``."""
    best, n_fitted, err, fitted_all, i = None, 0, None, [], 0
    while n_fitted < FITS_TO_TRY and i < len(cands):
        batch, tried = workers.Batch(), cands[i:i + FITS_TO_TRY - n_fitted]
        for k, cand in enumerate(tried):
            prog(f"field-line fit {i + k + 1}", 0.55 + 0.05 * (i + k))
            for on_axis in MIRROR_STARTS:
                batch.add(conic_fit, img, cand, rim, base, mask, fld, lens, flip, spin_deg, on_axis, lines, wide)
        out = batch.gather()
        for k, cand in enumerate(tried):
            fitted = False
            for got in out[k * len(MIRROR_STARTS):(k + 1) * len(MIRROR_STARTS)]:
                if isinstance(got, StepError):
                    err = got
                    continue
                fitted = True
                fitted_all.append((got[0], got[1], got[3]))
                if best is None or got[0] < best[3]:
                    best = (got[1], got[2], cand, got[0])
            n_fitted += fitted
        i += len(tried)
    if best is None:
        raise err
    return best[0], best[1], best[2], fitted_all


def calibrate_unknown_mirror(image: np.ndarray, field_model: Field, features: Features | None = None,
                             progress: Callable[[str, float], None] | None = None, asphere: str = "auto",
                             spin_deg: float = 0.0, flip: bool = False) -> UnknownMirrorResult:
    """Calibrate a robot whose mirror is unknown from one frame and the field.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB or (H, W) grey frame, any size
    field_model : catamap.synth.field.Field the robot stands on
    features : the frame's Features (found with no calibration if None)
    progress : callable(step, fraction), optional
    asphere : "auto" (tried when the conic leaves more than
        ASPHERE_TRIGGER_PX, kept when it lowers the robust cost by
        ASPHERE_GAIN), "always" or "never"
    spin_deg : the sensor spin camera.ccd_rotation_deg[0] (deg), held
    flip : the camera delivers the image mirror-flipped (on a field with
        mirror-symmetric lines one frame cannot tell)

    Returns
    -------
    UnknownMirrorResult

    Raises
    ------
    StepError
        Too few line pixels, no conic reproducing the search's model, or a
        fit that diverged; the message names the step.
    """
    prog = progress or (lambda step, frac: None)
    t0 = time.perf_counter()
    workers.warm(warm_for_field_fits)     # its start-up beside the features and the search
    img = np.asarray(image)
    H, W = img.shape[:2]
    prog("features", 0.0)
    feats = features if features is not None else find_features(img, None)
    rim, lens_c = frame_circles(feats)
    lens = lens_c if feats.lens.get("visible", True) else None
    base = base_for_frame((W, H), feats)
    mask = mask_from_features((W, H), feats.to_dict())
    prog("line pixels", 0.2)
    lines = detect_line_pixels(img, mask)
    if len(lines) < MIN_LINE_PIXELS:
        raise StepError("line pixels", f"only {len(lines)} field-line pixels found: is there a field "
                                   "in view?")
    t = {"features_ms": (time.perf_counter() - t0) * 1000}
    centre = lens_c if lens is not None else rim[:2]
    cands = _search(lines, centre, rim, field_model, flip, mask, prog)
    t["search_ms"] = (time.perf_counter() - t0) * 1000 - t["features_ms"]
    res, ln, cand, fitted, wide = _conic_fits(img, cands, rim, base, mask, field_model, lens, flip, spin_deg, prog,
                                              lines)
    t["conic_fit_ms"] = (time.perf_counter() - t0) * 1000 - t["features_ms"] - t["search_ms"]
    profile = "conic"
    fits = {"conic": res, "alternatives": fitted}
    if asphere == "always" or (asphere == "auto" and res.cost_px["median_px"] > ASPHERE_TRIGGER_PX):
        prog("asphere", 0.85)
        try:
            res_a, ln_a = _fit(img, to_asphere(res.calib), mask, field_model, rim, lens, res.poses[0],
                               fit_params(wide) + ASPHERE_PARAMS, "field-line fit (asphere)", lines)
            _check_scale(res_a, cand, "field-line fit (asphere)")
        except StepError as exc:
            if asphere == "always":
                raise
            # the asphere is an option on top of a valid conic: keep the conic, say why
            fits["asphere_error"] = str(exc)
        else:
            fits["asphere"] = res_a
            if asphere == "always" or res_a.cost_px["data"] < (1 - ASPHERE_GAIN) * res.cost_px["data"]:
                res, ln, profile = res_a, ln_a, "asphere"
    search_det = determinacy(fitted, fits["conic"])
    if profile == "asphere":
        search_det["profile_spread"] = profile_spread(res, fits["conic"])
    t["total_ms"] = (time.perf_counter() - t0) * 1000
    runner = cands[1].cost if len(cands) > 1 else math.nan
    search = {"best_cost": cands[0].cost, "runner_up_cost": runner, "margin": runner / max(cands[0].cost, 1e-9),
              "radial_models": [(c.a_mm, c.b_per_px, c.e, c.cu, c.cv, c.cost, c.recall) for c in cands],
              "fit_scores": [round(float(f[0]), 5) for f in fitted], "determinacy": search_det,
              "scale_vs_search": scale_against(res.calib, cand)}
    prog("done", 1.0)
    return UnknownMirrorResult(res.calib, res, res.poses[0], profile, flip, search, np.c_[ln.u_px, ln.v_px], t, fits)
