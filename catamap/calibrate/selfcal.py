"""Self-calibration from one image of the field (or several).

The misalignment parameters of MODEL.md and the robot's unknown pose on the
field are fitted together so that the white line pixels, mapped through the
calibration, fall on the field model's lines.  The rim and the lens centre
found in the image stay as constraints, and every parameter has a prior
(its starting value, with a spread of about half MODEL.md's knock range), so
that combinations the image cannot separate stay at their priors instead of
wandering; what the data did determine is read off the posterior spread.

Steps (``fit_field``):

1. Line pixels (catamap.lines), mapped with the starting calibration.
2. Pose search: the heading modulo 90 degrees from the mapped lines'
   directions (field lines are axis-parallel), then every position on a
   grid over the field and four headings, scored with a precomputed
   distance table and a bounded cost (400 mm, 2.5 degree steps: the
   pose-only fit that follows closes such gaps); the best distinct candidates are
   refined, and poses the field's symmetry makes equivalent are reported.
3. Joint fit (Gauss-Newton / trust region, scipy.optimize.least_squares) of
   the parameters and the pose, coarse to fine: the per-pixel residual is the
   distance of the mapped point to the nearest line centre, in image pixels
   (divided by the local resolution), passed through the bounded cost
   ``rho(e) = c^2 e^2 / (c^2 + e^2)`` (Lauer et al.'s line-matching cost,
   whose square root is used as the residual), with c shrinking from 8 px
   to 1 px as the fit closes in.
4. Uncertainties from the Jacobian at the solution; a parameter whose
   posterior spread is below half its prior counts as determined.

Parameters, in order (key, prior sigma, unit)::

    camera.focal_mm                0.3 mm     (MODEL.md's whole half-range:
                                              at 0.15 a knock at 4.88 mm was
                                              pulled back to 4.82)
    camera.ccd_offset_mm[0..1]     0.08 mm
    camera.ccd_rotation_deg[1..2]  0.3 deg    (sensor tilt beta, gamma: the
                                              automatic mode has it from the posts)
    lens.radial_correction[2..3]   0.001, 0.003
    mirror.apex_height_mm          8 mm
    mirror.axis_offset_mm[0..1]    1.0 mm
    ground.mirror_height_mm        40 mm
    ground.tilt_deg[0..1]          0.8 deg

Held: camera.ccd_rotation_deg[0] (alpha: the sensor spin is, in one frame,
the same as the robot's heading on the field; the body's front feature
gives it) and robot.center_offset_mm (a shift of the robot centre is the
same as a shift of the pose; the body outline gives it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from dataclasses import field as dc_field

import numba as nb
import numpy as np
from scipy.optimize import least_squares

from catamap.detect.lines import LinePixels, detect_line_pixels, ridge_offsets_mm
from catamap.maps import analysis
from catamap.model import trace
from catamap.model.geometry import Geometry
from catamap.synth.field import Field, field_from_robot
from catamap.util.jit import pjit, threads_for

FIT_PARAMS: tuple[tuple[str, float, str], ...] = (
    ("camera.focal_mm", 0.3, "mm"),      # MODEL.md's knock range is +-0.3
    ("camera.ccd_offset_mm[0]", 0.08, "mm"),
    ("camera.ccd_offset_mm[1]", 0.08, "mm"),
    ("camera.ccd_rotation_deg[1]", 0.3, "deg"),
    ("camera.ccd_rotation_deg[2]", 0.3, "deg"),
    ("lens.radial_correction[2]", 0.001, ""),
    ("lens.radial_correction[3]", 0.003, ""),
    ("mirror.apex_height_mm", 8.0, "mm"),
    ("mirror.axis_offset_mm[0]", 1.0, "mm"),
    ("mirror.axis_offset_mm[1]", 1.0, "mm"),
    ("ground.mirror_height_mm", 40.0, "mm"),
    ("ground.tilt_deg[0]", 0.8, "deg"),
    ("ground.tilt_deg[1]", 0.8, "deg"),
)
HELD_PARAMS = ("camera.ccd_rotation_deg[0]", "robot.center_offset_mm")
# what a lens calibration (catamap lens, chessboards) measures: held at the
# base's values with ``hold_lens`` (one frame cannot separate them well from
# mtf and hmf, and a knock does not change them)
LENS_KEYS = ("camera.focal_mm", "lens.radial_correction[2]", "lens.radial_correction[3]")


def fit_params(hold_lens: bool = False) -> tuple:
    """FIT_PARAMS, without the lens's keys when the lens is calibrated."""
    return tuple(p for p in FIT_PARAMS if not (hold_lens and p[0] in LENS_KEYS))

RIM_SIGMA_PX = 0.3
LENS_SIGMA_PX = 0.5


@dataclass
class Frame:
    """One camera frame's data for the fit.

    u_px, v_px : (N,) line-centre pixels; res_mm_per_px : (N,) the starting
    map's resolution there; pose0 : (x_mm, y_mm, heading_rad) start.
    """

    u_px: np.ndarray
    v_px: np.ndarray
    res_mm_per_px: np.ndarray
    pose0: np.ndarray
    rim: tuple | None = None          # (cu, cv, radius) px, from the features
    lens: tuple | None = None         # (u, v) px, from the features
    candidates: list = dc_field(default_factory=list)
    # robot-frame offset (mm) from each mapped ridge to the painted line's
    # centre (lines.ridge_offsets_mm); None: no offset
    offset_mm: tuple | None = None

    def ground(self, calib):
        """The line centres on the ground under ``calib``: (x, y, status)."""
        x, y, st = trace.ground_from_pixel(calib, self.u_px, self.v_px)
        if self.offset_mm is not None:
            x, y = x + self.offset_mm[0], y + self.offset_mm[1]
        return x, y, st


@dataclass
class FitResult:
    calib: object
    poses: list
    params: list                      # dicts: key, start, value, sigma, prior_sigma, determined
    held: list
    cost_px: dict
    residuals_mm: list                # per frame (N,) after the fit
    ranges_mm: list                   # per frame (N,) robot-frame distance of each pixel
    azimuth_rad: list
    timings_ms: dict
    ambiguous_poses: list
    n_points: list


# ---------------------------------------------------------------------------
# Pose search
# ---------------------------------------------------------------------------

@pjit
def _pose_scores(x, y, w, Xs, Ys, hs, x0, y0, cell, table, c2, out):
    ny, nx = table.shape
    nh = hs.size
    for k in nb.prange(Xs.size * Ys.size * nh):
        ih = k % nh
        ij = k // nh
        iy = ij % Ys.size
        ix = ij // Ys.size
        ch, sh = math.cos(hs[ih]), math.sin(hs[ih])
        s = 0.0
        for i in range(x.size):
            X = Xs[ix] + ch * x[i] - sh * y[i]
            Y = Ys[iy] + sh * x[i] + ch * y[i]
            fx = (X - x0) / cell
            fy = (Y - y0) / cell
            if fx < 0.0 or fy < 0.0 or fx > nx - 1.001 or fy > ny - 1.001:
                s += w[i]
                continue
            i0 = int(fx)
            j0 = int(fy)
            tx = fx - i0
            ty = fy - j0
            a = table[j0, i0] + (table[j0, i0 + 1] - table[j0, i0]) * tx
            b = table[j0 + 1, i0] + (table[j0 + 1, i0 + 1] - table[j0 + 1, i0]) * tx
            d = a + (b - a) * ty
            s += w[i] * d * d / (c2 + d * d)
        out[k] = s


def heading_modulo_90(calib, lines: LinePixels, max_range_mm=5000.0):
    """The robot's heading modulo 90 degrees, from the directions of the
    mapped line pixels (field lines are parallel to the field's axes).

    Returns (heading_rad in [0, pi/2), peak strength 0..1)."""
    tu, tv = -lines.normal[:, 1], lines.normal[:, 0]   # along the line
    h = 0.75
    x0, y0, s0 = trace.ground_from_pixel(calib, lines.u_px - h * tu, lines.v_px - h * tv)
    x1, y1, s1 = trace.ground_from_pixel(calib, lines.u_px + h * tu, lines.v_px + h * tv)
    ok = (s0 == 0) & (s1 == 0) & (np.hypot(x0, y0) < max_range_mm)
    ang = np.arctan2(y1[ok] - y0[ok], x1[ok] - x0[ok])
    # directions modulo 90 degrees as angles on a circle (times 4)
    z = np.exp(4j * ang)
    hist_bins = 360
    idx = (np.floor(((4 * ang) % (2 * np.pi)) / (2 * np.pi) * hist_bins)).astype(int) % hist_bins
    hist = np.bincount(idx, minlength=hist_bins).astype(float)
    k = np.exp(-0.5 * (np.arange(-15, 16) / 4.0) ** 2)
    hs = np.convolve(np.r_[hist[-15:], hist, hist[:15]], k, mode="same")[15:-15]
    peak = int(np.argmax(hs))
    a4 = (peak + 0.5) / hist_bins * 2 * np.pi
    # refine by the circular mean around the peak
    near = np.abs(np.angle(z * np.exp(-1j * a4))) < 0.5
    if near.sum() > 5:
        a4 = a4 + np.angle(np.mean(z[near] * np.exp(-1j * a4)))
    strength = float(np.abs(np.mean(z))) if z.size else 0.0
    # the robot heading h maps robot directions to field ones: field = robot + h
    return float((-(a4 / 4.0)) % (np.pi / 2)), strength


def search_pose(calib, lines: LinePixels, field: Field, *, step_mm=400.0, max_range_mm=4500.0,
                n_points=300, top=6, rng_seed=0):
    """Global search of the robot's pose on the field.

    Returns a list of candidate poses (x_mm, y_mm, heading_rad) with their
    bounded costs, best first (distinct by at least 0.5 m or 10 degrees)."""
    x, y, st = trace.ground_from_pixel(calib, lines.u_px, lines.v_px)
    ok = (st == 0) & (np.hypot(x, y) < max_range_mm)
    x, y = x[ok], y[ok]
    if x.size < 20:
        return []
    rng = np.random.default_rng(rng_seed)
    if x.size > n_points:
        sel = rng.choice(x.size, n_points, replace=False)
        x, y = x[sel], y[sel]
    w = np.ones_like(x)
    h90, _ = heading_modulo_90(calib, lines)
    hs = np.array([h90 + k * np.pi / 2 + d for k in range(4) for d in np.radians([-2.5, 0, 2.5])])
    table = _table(field, 40.0)
    hx, hy = 0.5 * field.length_mm, 0.5 * field.width_mm
    Xs = np.arange(-hx, hx + 1e-9, step_mm)
    Ys = np.arange(-hy, hy + 1e-9, step_mm)
    out = np.empty(Xs.size * Ys.size * hs.size)
    _pose_scores(x, y, w, Xs, Ys, hs, table.x0, table.y0, table.cell_mm, table.table, 150.0 ** 2, out)
    order = np.argsort(out)
    cands = []
    for k in order:
        ih = k % hs.size
        ij = k // hs.size
        p = (Xs[ij // Ys.size], Ys[ij % Ys.size], hs[ih])
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 500 or
               abs(math.remainder(p[2] - q[2], 2 * math.pi)) > math.radians(10) for q, _ in cands):
            cands.append((p, float(out[k]) / x.size))
        if len(cands) >= top:
            break
    return cands


def symmetric_poses(pose, field: Field, tol_mm=1.0):
    """Poses that the field's symmetry makes indistinguishable from ``pose``
    (the 180-degree rotation about the centre, for a symmetric field)."""
    X, Y, h = pose
    rot = (-X, -Y, math.remainder(h + math.pi, 2 * math.pi))
    pts = field.sample_centre_points(200.0)
    d = field.distance_to_lines(-pts[:, 0], -pts[:, 1])
    return [rot] if np.all(d < tol_mm) else []


# ---------------------------------------------------------------------------
# The joint fit
# ---------------------------------------------------------------------------

def _table(field: Field, cell_mm: float):
    """The field's distance table, built once per field object and cell."""
    cache = field.__dict__.setdefault("_selfcal_tables", {})
    if cell_mm not in cache:
        cache[cell_mm] = field.distance_table(cell_mm=cell_mm, margin_mm=2000.0)
    return cache[cell_mm]


class _Problem:
    def __init__(self, base, frames: list[Frame], field: Field, params, lens_weight=True):
        self.base = base
        self.frames = frames
        self.field = field
        self.keys = [k for k, _, _ in params]
        self.sig = np.array([s for _, s, _ in params])
        self.theta0 = np.array([float(base.get(k)) for k in self.keys])
        self.nf = len(frames)
        self.c_px = 8.0
        self.max_range_mm = 6000.0
        self.fix_params = False
        self.use_lens = lens_weight
        self._lens_start = None
        # coarse stages look distances up in a 25 mm table (bilinear, ~0.1 ms
        # for 2000 points); the last stage uses the exact distance, since the
        # table rounds off the V of |d| at the line centre by ~6 mm
        self.table = _table(field, 25.0)
        self.exact = False
        self.far = None

    def fix_far(self, z):
        """Fix, for the coming stage, which pixels lie beyond its range (as
        mapped by ``z``)."""
        theta, _ = self.unpack(z)
        g = Geometry(self.calib_of(theta), exact_lens=True)
        far = []
        for fr in self.frames:
            x, y, _ = fr.ground(g)
            far.append(~(np.hypot(x, y) <= self.max_range_mm))
        self.far = far

    # z = [theta (normalised), per frame: x/1000, y/1000, heading]
    def unpack(self, z):
        theta = self.theta0 + self.sig * z[:len(self.keys)]
        poses = []
        for f in range(self.nf):
            q = z[len(self.keys) + 3 * f: len(self.keys) + 3 * f + 3]
            p0 = self.frames[f].pose0
            poses.append((p0[0] + 1000 * q[0], p0[1] + 1000 * q[1], p0[2] + q[2]))
        return theta, poses

    def calib_of(self, theta):
        return self.base.with_values(dict(zip(self.keys, theta)), validate=False)

    def residuals(self, z):
        theta, poses = self.unpack(z)
        calib = self.calib_of(theta)
        g = Geometry(calib, exact_lens=True)
        out = []
        c = self.c_px
        for k, (fr, pose) in enumerate(zip(self.frames, poses)):
            x, y, st = fr.ground(g)
            X, Y = field_from_robot(pose, x, y)
            if self.exact:
                d = self.field.distance_to_lines(X, Y)
            else:
                fin = np.isfinite(X) & np.isfinite(Y)   # the table cannot index NaN
                d = np.where(fin, self.table.lookup(np.where(fin, X, 0.0), np.where(fin, Y, 0.0))[0], np.inf)
            e = d / fr.res_mm_per_px
            # the stage's pixels are chosen once, at its start (fix_far):
            # chosen at every evaluation, a pixel crossing the range limit
            # jumped from a constant to its line distance, and the fit
            # shrank the map to pull far pixels inside (on the preset frame
            # the truth then cost more than a fit 8.7 mm off at 1 m)
            far = self.far[k] if self.far is not None else np.hypot(x, y) > self.max_range_mm
            e = np.where((st != 0) | ~np.isfinite(e), 1e3, e)
            # (smoothing |e| at 0 by sqrt(e^2 + eps^2) converged in fewer
            # steps but landed farther from the truth along the directions one
            # frame cannot pin down: on the bench's five frames the 5 m error
            # rose from 55 to 79 mm on average, so the plain form stays)
            r = c * e / np.sqrt(c * c + e * e)
            # pixels beyond the stage's range count as a constant: no pull
            r = np.where(far, c, r)
            out.append(r / math.sqrt(max(fr.u_px.size, 1) / 1000.0))
            if fr.rim is not None:
                out.append(self._rim_residual(g, calib, fr.rim))
            if fr.lens is not None and self.use_lens:
                (lu, lv), self._lens_start = analysis.lens_centre_in_image(
                    g, start=self._lens_start, return_start=True)
                out.append(np.array([lu - fr.lens[0], lv - fr.lens[1]]) / LENS_SIGMA_PX)
        out.append(z[:len(self.keys)])   # the priors
        return np.concatenate(out)

    def _rim_residual(self, g, calib, rim):
        r = analysis.rim_in_image(g, n=48)
        return np.array([r["center_px"][0] - rim[0], r["center_px"][1] - rim[1], r["radius_px"] - rim[2]]) / RIM_SIGMA_PX

    def line_errors_mm(self, z):
        theta, poses = self.unpack(z)
        calib = self.calib_of(theta)
        out = []
        for fr, pose in zip(self.frames, poses):
            x, y, st = fr.ground(calib)
            X, Y = field_from_robot(pose, x, y)
            out.append((self.field.distance_to_lines(X, Y), np.hypot(x, y), np.arctan2(y, x)))
        return out


def _solve(prob: _Problem, z, stages, free_mask=None, max_nfev=60):
    n = z.size
    free = np.ones(n, bool) if free_mask is None else free_mask
    for c_px, rng in stages:
        prob.c_px, prob.max_range_mm = c_px, rng
        prob.exact = (c_px, rng) == stages[-1] and c_px <= 1.0
        prob.fix_far(z)

        def fun(zf):
            zz = z.copy()
            zz[free] = zf
            return prob.residuals(zz)

        last = (c_px, rng) == stages[-1]
        tol = 1e-8 if last else 1e-4
        sol = least_squares(fun, z[free], method="trf", x_scale=1.0, diff_step=1e-4, max_nfev=max_nfev,
                            xtol=tol, ftol=tol)
        z = z.copy()
        z[free] = sol.x
        prob.stages = getattr(prob, "stages", []) + [(c_px, rng, int(sol.nfev), int(sol.njev or 0), int(sol.status),
                                                      float(sol.cost))]
        prob.nfev = getattr(prob, "nfev", 0) + sol.nfev
        prob.njev = getattr(prob, "njev", 0) + (sol.njev or 0)
    return z, sol


def fit_field(base, frames: list[Frame], field: Field, params=FIT_PARAMS, progress=None) -> FitResult:
    """Fit calibration parameters and poses to line pixels of one or more
    frames.  ``base`` is the starting calibration (the automatic mode's)."""
    with threads_for(0):   # thousands of small evaluations: one thread
        return _fit_field(base, frames, field, params, progress)


def _fit_field(base, frames, field, params, progress):
    t0 = time.perf_counter()
    prob = _Problem(base, frames, field, params)
    npar = len(prob.keys)
    z = np.zeros(npar + 3 * len(frames))
    timings = {}
    # 1. poses alone, near points, a wide cost
    pose_mask = np.zeros(z.size, bool)
    pose_mask[npar:] = True
    if progress:
        progress("fitting the pose", 0.45)
    z, _ = _solve(prob, z, [(8.0, 4000.0)], pose_mask, max_nfev=40)
    timings["pose_ms"] = (time.perf_counter() - t0) * 1000
    # 2. everything, coarse to fine
    if progress:
        progress("fitting the calibration", 0.6)
    z, sol = _solve(prob, z, [(6.0, 5000.0), (2.5, 7000.0), (1.0, 7000.0)], None, max_nfev=60)
    timings["fit_ms"] = (time.perf_counter() - t0) * 1000 - timings["pose_ms"]
    timings["evaluations"] = prob.nfev
    timings["jacobians"] = prob.njev
    timings["stages"] = prob.stages
    theta, poses = prob.unpack(z)
    calib = base.with_values(dict(zip(prob.keys, theta)))
    # uncertainty: covariance of the normalised parameters from the
    # Jacobian, in the noise the residuals assume (1 px per line pixel, as
    # if 1000 of them; the rim 0.3 px, the lens 0.5 px), not rescaled by the
    # residuals' measured spread (median 0.05 px on rendered frames, whose
    # errors are biases more than noise)
    J = sol.jac
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(J.T @ J)
    errs = prob.line_errors_mm(z)
    rows = []
    for i, (k, s, unit) in enumerate(params):
        post = float(math.sqrt(max(cov[i, i], 0.0))) * s
        rows.append({"key": k, "unit": unit, "start": float(prob.theta0[i]), "value": float(theta[i]),
                     "sigma": post, "prior_sigma": s, "determined": bool(post < 0.5 * s)})
    held = [{"key": k, "value": base.get(k)} for k in HELD_PARAMS]
    held += [{"key": k, "value": base.get(k)} for k in LENS_KEYS if k not in prob.keys]
    amb = [symmetric_poses(p, field) for p in poses]
    cost = {"median_px": float(np.median(np.concatenate([e[0] / f.res_mm_per_px for e, f in zip(errs, frames)]))),
            # what the last stage minimised (lines, rim, lens, priors)
            "robust": float(sol.cost)}
    return FitResult(calib=calib, poses=[tuple(map(float, p)) for p in poses], params=rows, held=held,
                     cost_px=cost, residuals_mm=[e[0] for e in errs], ranges_mm=[e[1] for e in errs],
                     azimuth_rad=[e[2] for e in errs], timings_ms=timings, ambiguous_poses=amb,
                     n_points=[int(f.u_px.size) for f in frames])


# ---------------------------------------------------------------------------
# From images
# ---------------------------------------------------------------------------

def prepare_frame(image, calib, mask, field: Field, rim=None, lens=None, max_points=2000, seed=0,
                  pose_hint=None, ridge_offsets: bool = True) -> tuple[Frame, LinePixels]:
    """Detect line pixels in one frame and find its starting pose.

    With ``ridge_offsets`` each pixel carries the ground offset from its
    mapped ridge to the painted line's centre (lines.ridge_offsets_mm,
    computed once with ``calib``): without it, the 125 mm lines' centres
    come out 1.2 to 1.8 mm too near the robot under the true calibration."""
    lines = detect_line_pixels(image, mask)
    if len(lines) < 30:
        raise ValueError(f"only {len(lines)} field-line pixels found: is there a field in view?")
    rng = np.random.default_rng(seed)
    if len(lines) > max_points:
        # balance near and far: keep far pixels (few, precious) preferentially
        keep = np.sort(rng.choice(len(lines), max_points, replace=False))
        lines_fit = lines.subset(keep)
    else:
        lines_fit = lines
    from catamap.maps.distance_map import compute_map

    dmap = compute_map(calib)
    ui = np.clip(np.rint(lines_fit.u_px).astype(int), 0, dmap.shape[1] - 1)
    vi = np.clip(np.rint(lines_fit.v_px).astype(int), 0, dmap.shape[0] - 1)
    res = dmap.resolution_mm_per_px[vi, ui].astype(float)
    ok = np.isfinite(res) & (dmap.status[vi, ui] == 0)
    lines_fit = lines_fit.subset(np.nonzero(ok)[0])
    res = np.maximum(res[ok], 2.0)
    if pose_hint is not None:
        cands = [(tuple(pose_hint), 0.0)]
    else:
        cands = search_pose(calib, lines_fit, field)
        if not cands:
            raise ValueError("no pose on the field explains the line pixels")
    off = ridge_offsets_mm(calib, lines_fit, field.line_width_mm) if ridge_offsets else None
    fr = Frame(u_px=lines_fit.u_px, v_px=lines_fit.v_px, res_mm_per_px=res, pose0=np.array(cands[0][0]),
               rim=rim, lens=lens, candidates=cands, offset_mm=off)
    return fr, lines


def calibrate_from_frames(base, images, masks, field: Field, rims=None, lenses=None, progress=None,
                          params=FIT_PARAMS,
                          pose_hints=None, candidates_to_try=3) -> tuple[FitResult, list]:
    """Everything after the features: line pixels, pose search, the fit.
    Several frames (different poses) are fitted jointly."""
    frames, all_lines = [], []
    n = len(images)
    for i, img in enumerate(images):
        if progress:
            progress(f"line pixels and pose, frame {i + 1}/{n}", 0.2 + 0.2 * i / max(n, 1))
        fr, ln = prepare_frame(img, base, masks[i], field, rim=(rims[i] if rims else None),
                               lens=(lenses[i] if lenses else None), seed=i,
                               pose_hint=(pose_hints[i] if pose_hints else None))
        frames.append(fr)
        all_lines.append(ln)
    best = None
    # try the best few pose candidates of the first frame (the others keep
    # their best): the basin of the joint fit is the pose's
    tried = frames[0].candidates[:candidates_to_try] if frames[0].candidates else [(frames[0].pose0, 0)]
    for cand, _ in tried:
        frames[0].pose0 = np.array(cand)
        res = fit_field(base, frames, field, params=params, progress=progress)
        if best is None or res.cost_px["median_px"] < best.cost_px["median_px"]:
            best = res
        if res.cost_px["median_px"] < 0.6:
            break
    return best, all_lines


def map_error_by_distance(calib_est, truth_x, truth_y, truth_status, radii_mm=(1000, 2000, 3000, 5000),
                          band=0.1):
    """Distance-map error of a calibration against a true map.

    For the valid true pixels whose true range lies within ``band`` of each
    radius: median and 95th percentile of the ground-position error (mm),
    and the resolution there (median mm/px of the true map's neighbourhood
    is not stored; the estimated map's is used)."""
    from catamap.maps.distance_map import compute_map

    m = compute_map(calib_est)
    r_true = np.hypot(truth_x, truth_y)
    ok = (truth_status == 0) & (m.status == 0)
    err = np.hypot(m.x_mm - truth_x, m.y_mm - truth_y)
    rows = []
    for R in radii_mm:
        sel = ok & (np.abs(r_true - R) <= band * R)
        e = err[sel]
        res = m.resolution_mm_per_px[sel]
        rows.append({"r_mm": R, "count": int(e.size),
                     "median_mm": float(np.median(e)) if e.size else math.nan,
                     "p95_mm": float(np.percentile(e, 95)) if e.size else math.nan,
                     "resolution_mm_per_px": float(np.median(res)) if e.size else math.nan})
    return rows


# ---------------------------------------------------------------------------
# The automatic mode's hook (catamap.autocal.calibrate(..., field_model=...))
# ---------------------------------------------------------------------------

def _mask_from(features, calib):
    from catamap.calibrate.autocal import features_dict
    from catamap.detect.mask import mask_from_features

    return mask_from_features(calib.image_size, features_dict(features))


def residual_tables(res: FitResult, frame: int = 0):
    """Residual line distances (mm, and in px via the resolution) binned by
    range and by azimuth (robot frame)."""
    d = res.residuals_mm[frame]
    r = res.ranges_mm[frame]
    a = np.degrees(res.azimuth_rad[frame]) % 360
    by_r = []
    for lo, hi in ((0, 1000), (1000, 2000), (2000, 3000), (3000, 5000), (5000, 8000)):
        s = (r >= lo) & (r < hi)
        if s.sum():
            by_r.append([f"{lo / 1000:.0f}-{hi / 1000:.0f} m", int(s.sum()), float(np.median(d[s])),
                         float(np.percentile(d[s], 90))])
    by_a = []
    for k in range(8):
        s = (a >= 45 * k) & (a < 45 * (k + 1)) & (r < 5000)
        if s.sum():
            by_a.append([f"{45 * k}-{45 * (k + 1)} deg", int(s.sum()), float(np.median(d[s])),
                         float(np.percentile(d[s], 90))])
    return by_r, by_a


def report_section(res: FitResult, image, start_calib, field: Field) -> str:
    """HTML of the field-line fit for the automatic mode's report: the
    bird's-eye view and the grid before and after, the residuals by distance
    and by azimuth, and the parameters found with their uncertainties."""
    from catamap.report.html import Report

    rep = Report("")
    rep.parts = []
    pose = res.poses[0]
    rep.paragraph(f"Pose on the field {field.name}: x {pose[0]:.0f} mm, y {pose[1]:.0f} mm, heading "
                  f"{math.degrees(pose[2]):.1f} deg, from {res.n_points[0]} line pixels; median residual "
                  f"{res.cost_px['median_px']:.2f} px.  Fit {res.timings_ms.get('fit_ms', 0):.0f} ms.")
    if res.ambiguous_poses and res.ambiguous_poses[0]:
        q = res.ambiguous_poses[0][0]
        rep.paragraph(f"The field's symmetry makes the pose ({q[0]:.0f}, {q[1]:.0f}) mm, "
                      f"{math.degrees(q[2]):.1f} deg equally good; the calibration is the same for both.")
    try:
        from catamap.views import birdseye, flatten, grid_overlay

        for title, c in (("before the fit", start_calib), ("after the fit", res.calib)):
            be = flatten(birdseye(image, c, mm_per_px=15.0, extent_mm=9000.0))
            gr = grid_overlay(image, c, field=field, pose=pose)
            rep.image(np.concatenate([gr, _fit_height(be, gr.shape[0])], axis=1),
                      f"grid and field lines on the image, and bird's-eye view, {title}")
    except ImportError:
        rep.paragraph("(views not available: no pictures)")
    by_r, by_a = residual_tables(res)
    rep.paragraph("Line residuals (distance of each mapped line pixel to the nearest line centre):")
    rep.table(["range", "pixels", "median mm", "90th pct mm"], by_r)
    rep.table(["azimuth", "pixels", "median mm", "90th pct mm"], by_a)
    rows = [[p["key"], p["start"], p["value"], p["sigma"], p["prior_sigma"],
             "determined" if p["determined"] else "held near its prior"] for p in res.params]
    rep.paragraph("Parameters (uncertainty: 1 sigma from the Jacobian; 'determined' where it is below half the "
                  "prior spread):")
    rep.table(["key", "start", "fitted", "sigma", "prior sigma", "the image"], rows)
    rep.paragraph("Held: " + ", ".join(f"{h['key']} = {h['value']}" for h in res.held)
                  + " (a single frame cannot separate them from the pose; the body gives them).")
    return "\n".join(rep.parts)


def _fit_height(img, h):
    import cv2

    if img.shape[0] == h:
        return img
    w = int(round(img.shape[1] * h / img.shape[0]))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


def _body_again(calib, features, top_below_pinhole_mm=None):
    """The sensor spin and the robot centre once more from the body outline,
    now through the fitted calibration: the automatic mode found them
    through its own, whose focal length, hmf and ground tilt were the base's
    (a single frame cannot give them to the field fit: they are the pose's
    heading and position)."""
    from catamap.calibrate.autocal import TOP_BELOW_PINHOLE_MM, alpha_from_body, body_on_plane

    top = TOP_BELOW_PINHOLE_MM if top_below_pinhole_mm is None else float(top_below_pinhole_mm)
    body = getattr(features, "body", None)
    if not body or not body.get("outline_px"):
        return calib
    al = alpha_from_body(calib, body["outline_px"], top_below_pinhole_mm=top)
    if al is not None and math.isfinite(al[1]) and abs(al[1]) < 1.0:
        calib = calib.with_values({"camera.ccd_rotation_deg[0]": float(al[0])})
    bp = body_on_plane(calib, body["outline_px"], top)
    if bp is not None and abs(bp["cx"]) < 1000 and abs(bp["cy"]) < 1000:
        ox, oy = calib.robot.center_offset_mm
        calib = calib.with_values({"robot.center_offset_mm": [ox + bp["cx"], oy + bp["cy"]]})
    return calib


def refine(image, calib, features, field: Field, progress=None, pose_hint=None, extra_images=(),
           hold_lens: bool = False, top_below_pinhole_mm=None):
    """Refine an automatic-mode calibration by the field-line fit.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB frame
    calib : the automatic mode's calibration (features -> parameters)
    features : catamap.features.Features of the frame
    field : catamap.field.Field
    progress : callable(step, fraction), optional
    extra_images : more frames of the same robot (other poses), fitted
        jointly: their features are found with ``calib``, each gets its pose
    hold_lens : the focal length and radial correction in ``calib`` come
        from a lens calibration: hold them (LENS_KEYS)
    top_below_pinhole_mm : the robot top's plane for the body (default
        autocal.TOP_BELOW_PINHOLE_MM), as the automatic mode used it

    Returns
    -------
    (Calibration, (title, html)) : the fitted calibration and a report
    section.  The fit result is kept as ``refine.last`` for callers that
    want the numbers.
    """
    from catamap.detect.features import find_features

    images, masks, rims, lenses = [], [], [], []
    for k, (img, feats) in enumerate([(image, features)] + [(im, None) for im in extra_images]):
        feats = feats if feats is not None else find_features(img, calib)
        rim = feats.rim
        lens = feats.lens
        images.append(img)
        masks.append(_mask_from(feats, calib))
        rims.append((float(rim["center_px"][0]), float(rim["center_px"][1]), float(rim["radius_px"])))
        lenses.append((float(lens["center_px"][0]), float(lens["center_px"][1])) if lens else None)
    hints = [pose_hint] + [None] * len(extra_images) if pose_hint else None
    res, _ = calibrate_from_frames(calib, images, masks, field, rims=rims, lenses=lenses, params=fit_params(hold_lens),
                                   progress=progress, pose_hints=hints)
    refine.last = res
    out = _body_again(res.calib, features, top_below_pinhole_mm)
    import dataclasses

    extra = dict(out.extra)
    extra["field_fit"] = {
        "field": field.name,
        "pose_mm_deg": [round(res.poses[0][0], 1), round(res.poses[0][1], 1), round(math.degrees(res.poses[0][2]), 3)],
        "median_residual_px": round(res.cost_px["median_px"], 4),
        "parameters": {p["key"]: {"value": round(p["value"], 6), "sigma": round(p["sigma"], 6),
                                  "determined": p["determined"]} for p in res.params},
    }
    out = dataclasses.replace(out, extra=extra)
    return out, ("Field-line fit", report_section(res, image, calib, field))


# ---------------------------------------------------------------------------
# Measured floor points (the chapter's validation, calibration mats)
# ---------------------------------------------------------------------------

POINT_PARAMS = FIT_PARAMS + (
    ("camera.ccd_rotation_deg[0]", 2.5, "deg"),
    ("robot.center_offset_mm[0]", 10.0, "mm"),
    ("robot.center_offset_mm[1]", 10.0, "mm"),
)


def read_points(path) -> np.ndarray:
    """A POINTS.csv: rows ``u, v, x_mm, y_mm`` (a header line is allowed;
    ``#`` starts a comment).  Returns (N, 4) float64; errors name the file
    and the line."""
    from pathlib import Path

    from catamap.util.fileio import InputError

    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read as text ({exc})") from None
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p.strip() for p in line.replace(";", ",").split(",")]
        if len(parts) == 1:
            parts = line.split()
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows and n == 1 or (not rows and any(c.isalpha() for c in line)):
                continue  # a header
            raise InputError(f"{path}: line {n}: expected four numbers u, v, x_mm, y_mm, got {line!r}") from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise InputError(f"{path}: line {n}: expected four finite numbers u, v, x_mm, y_mm, got {line!r}")
        rows.append(vals)
    if not rows:
        raise InputError(f"{path}: no points (expected rows u, v, x_mm, y_mm)")
    return np.array(rows)


def check_points(calib, points: np.ndarray, bins_mm=(0, 1500, 2500, 4000, 6000, 1e9)) -> dict:
    """Errors of a calibration at measured floor points.

    Returns per point (u, v, measured x/y, mapped x/y, error mm, resolution
    mm/px there, error in px) and a table by measured distance with the
    resolution and the chapter's figures."""
    from catamap.maps.distance_map import compute_map

    u, v, xm, ym = points.T
    x, y, st = trace.ground_from_pixel(calib, u, v)
    err = np.hypot(x - xm, y - ym)
    m = compute_map(calib)
    ui = np.clip(np.rint(u).astype(int), 0, m.shape[1] - 1)
    vi = np.clip(np.rint(v).astype(int), 0, m.shape[0] - 1)
    res = m.resolution_mm_per_px[vi, ui].astype(float)
    r = np.hypot(xm, ym)
    rows = []
    for lo, hi in zip(bins_mm[:-1], bins_mm[1:]):
        s = (r >= lo) & (r < hi) & (st == 0)
        if not s.any():
            continue
        claim = analysis.CHAPTER_ERROR_MM
        near = min(claim, key=lambda R: abs(R - np.median(r[s])))
        rows.append({"range": f"{lo / 1000:g}-{hi / 1000:g} m" if hi < 1e8 else f"> {lo / 1000:g} m",
                     "count": int(s.sum()), "median_mm": float(np.median(err[s])), "max_mm": float(err[s].max()),
                     "resolution_mm_per_px": float(np.median(res[s])),
                     "within_2_resolution": float(np.mean(err[s] < 2 * res[s])),
                     "chapter_mm": f"+-{claim[near]:.0f} at {near / 1000:.0f} m"})
    return {"u": u, "v": v, "x_mm": x, "y_mm": y, "status": st, "error_mm": err, "resolution": res,
            "table": rows}


def fit_points(base, points: np.ndarray, params=POINT_PARAMS) -> dict:
    """Fit the calibration to measured floor points (u, v, x_mm, y_mm).

    The residual of each point is its mapped position's error in the
    robot frame divided by the local resolution (so every point counts in
    image pixels), with a soft-L1 loss; the priors of :data:`POINT_PARAMS`
    regularise what the points cannot separate.  Points in the robot frame
    also fix the sensor spin and the robot centre, which the field fit
    cannot."""
    u, v, xm, ym = points.T
    keys = [k for k, _, _ in params]
    sig = np.array([s for _, s, _ in params])
    th0 = np.array([float(base.get(k)) for k in keys])
    from catamap.maps.distance_map import compute_map

    m = compute_map(base)
    ui = np.clip(np.rint(u).astype(int), 0, m.shape[1] - 1)
    vi = np.clip(np.rint(v).astype(int), 0, m.shape[0] - 1)
    res = np.nan_to_num(m.resolution_mm_per_px[vi, ui].astype(float), nan=50.0)
    res = np.maximum(res, 2.0)

    def fun(z):
        c = base.with_values(dict(zip(keys, th0 + sig * z)), validate=False)
        x, y, st = trace.ground_from_pixel(Geometry(c, exact_lens=True), u, v)
        ex = np.where(st == 0, (x - xm) / res, 50.0)
        ey = np.where(st == 0, (y - ym) / res, 50.0)
        return np.concatenate([ex, ey, z])

    with threads_for(0):
        sol = least_squares(fun, np.zeros(len(keys)), method="trf", loss="soft_l1", f_scale=2.0,
                            diff_step=1e-4, xtol=1e-10, ftol=1e-10, max_nfev=200)
    theta = th0 + sig * sol.x
    calib = base.with_values(dict(zip(keys, theta)))
    cov = np.linalg.pinv(sol.jac.T @ sol.jac)
    rows = [{"key": k, "unit": un, "start": float(a), "value": float(b),
             "sigma": float(math.sqrt(max(cov[i, i], 0)) * s), "prior_sigma": s,
             "determined": bool(math.sqrt(max(cov[i, i], 0)) < 0.5)}
            for i, ((k, s, un), a, b) in enumerate(zip(params, th0, theta))]
    return {"calib": calib, "params": rows, "cost": float(sol.cost)}


def rings_field(radii_mm, line_width_mm=125.0) -> Field:
    """A calibration mat of concentric rings (centre-line radii, mm) as a
    field model, so that the field fit serves the mat as it is."""
    radii = np.asarray(radii_mm, float)
    arcs = np.c_[np.zeros_like(radii), np.zeros_like(radii), radii, np.zeros_like(radii),
                 np.full_like(radii, 2 * math.pi)]
    ext = 2 * radii.max() + 1000
    return Field(name="rings", length_mm=ext, width_mm=ext, line_width_mm=line_width_mm, border_mm=0.0,
                 arcs=arcs, source="<rings>")


def fit_rings(image, base, radii_mm, mask=None, rim=None, lens=None, progress=None) -> FitResult:
    """Calibrate from an image of a ring mat centred (roughly) on the robot:
    the robot's offset from the rings' centre is fitted with the rest (the
    heading is meaningless for circles and stays 0)."""
    fld = rings_field(radii_mm)
    fr, _ = prepare_frame(image, base, mask, fld, rim=rim, lens=lens, pose_hint=(0.0, 0.0, 0.0))
    return fit_field(base, [fr], fld, progress=progress)


def drift(calib, images, masks, field: Field, progress=None) -> dict:
    """Has a robot's calibration moved (a knock)?  From ordinary match
    frames: each frame's line pixels are fitted with the pose alone under
    the stored calibration, then the calibration is refitted jointly over
    all frames.  The verdict compares the residuals and the parameter
    changes with their uncertainties."""
    frames = []
    before = []
    for i, (img, mk) in enumerate(zip(images, masks)):
        if progress:
            progress(f"frame {i + 1}/{len(images)}", i / max(len(images), 1))
        fr, _ = prepare_frame(img, calib, mk, field)
        frames.append(fr)
    with threads_for(0):
        prob = _Problem(calib, frames, field, FIT_PARAMS)
        npar = len(prob.keys)
        z = np.zeros(npar + 3 * len(frames))
        mask = np.zeros(z.size, bool)
        mask[npar:] = True
        z, _ = _solve(prob, z, [(8.0, 4000.0), (2.0, 6000.0), (1.0, 6000.0)], mask, max_nfev=60)
        errs = prob.line_errors_mm(z)
        for (d, r, _), fr in zip(errs, frames):
            before.append(float(np.median(d / fr.res_mm_per_px)))
        for fr, k in zip(frames, range(len(frames))):
            q = z[npar + 3 * k: npar + 3 * k + 3]
            fr.pose0 = np.array([fr.pose0[0] + 1000 * q[0], fr.pose0[1] + 1000 * q[1], fr.pose0[2] + q[2]])
    res = fit_field(calib, frames, field, progress=progress)
    after = [float(np.median(d / fr.res_mm_per_px)) for d, fr in zip(res.residuals_mm, frames)]
    moved = [p for p in res.params if abs(p["value"] - p["start"]) > 3 * max(p["sigma"], 1e-12) and p["determined"]]
    # the map's change: how far ground points move at 1, 2, 3 m
    from catamap.maps.distance_map import compute_map

    m0, m1 = compute_map(calib), compute_map(res.calib)
    ok = m0.valid & m1.valid
    shift = np.hypot(m0.x_mm - m1.x_mm, m0.y_mm - m1.y_mm)
    change = {}
    for R in (1000, 2000, 3000):
        s = ok & (np.abs(m0.r_mm - R) < 0.05 * R)
        change[R] = float(np.median(shift[s])) if s.any() else math.nan
    res_1m = m0.resolution_at(1000.0)["median"]
    verdict = bool(np.median(before) > 1.5 * max(np.median(after), 0.05) and change[1000] > 0.5 * res_1m)
    return {"moved": verdict, "residual_before_px": before, "residual_after_px": after,
            "changed_params": moved, "map_shift_mm": change, "refit": res}


# ---------------------------------------------------------------------------
# The radial-only model many teams use, as a measured baseline
# ---------------------------------------------------------------------------

@dataclass
class RadialModel:
    """distance_mm = a tan(b rho_px) about an image centre (NuBot's form),
    the ground azimuth following the image azimuth (mirror-reversed): one
    distance per image radius, no tilt, no offset."""

    cu: float
    cv: float
    a_mm: float
    b_per_px: float

    def ground_from_pixel(self, u, v):
        du = np.asarray(u, float) - self.cu
        dv = np.asarray(v, float) - self.cv
        rho = np.hypot(du, dv)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = self.a_mm * np.tan(np.clip(self.b_per_px * rho, 0, 1.55))
            s = np.where(rho > 0, r / rho, 0.0)
        # image up -> robot front (+x), image right -> robot left (+y)
        return -dv * s, du * s


def fit_tan_model(rho_px, r_mm) -> tuple[float, float]:
    """(a_mm, b_per_px) of the radial model r = a tan(b rho) through image
    radii ``rho_px`` and ground ranges ``r_mm`` (least squares, errors
    relative to 2 % of the range plus 10 mm; b below 1.55 / max(rho))."""
    rho = np.asarray(rho_px, float)
    r = np.asarray(r_mm, float)
    b_hi = 1.55 / max(float(rho.max()), 1.0) * 1e3
    fit = least_squares(lambda q: (q[0] * np.tan(q[1] * 1e-3 * rho) - r) / (0.02 * r + 10.0),
                        [1000.0, 0.6 * b_hi], bounds=([1.0, 1e-3], [1e5, b_hi]))
    return float(fit.x[0]), float(fit.x[1]) * 1e-3


def fit_radial_model(base, frame: Frame, field: Field, pose=None, start_ab=None) -> tuple[RadialModel, tuple]:
    """Fit the radial model and the pose to the same line pixels as the full
    fit (same bounded cost, same per-pixel weights).  ``start_ab`` = (a_mm,
    b_per_px) starts it instead of the base calibration's map."""
    from catamap.maps.distance_map import compute_map

    m = compute_map(base)
    rim = analysis.rim_in_image(base)
    cu, cv = frame.rim[:2] if frame.rim is not None else rim["center_px"]
    # start: a tan(b rho) through the starting calibration's map along rows
    ys, xs = np.nonzero(m.valid & (m.r_mm < 6000))
    rho = np.hypot(xs - cu, ys - cv)
    rr = m.r_mm[ys, xs].astype(float)
    if start_ab is not None:
        starts = [(float(start_ab[0]), float(start_ab[1]))]
    else:
        # two starts, the better fit kept (the bounded cost has neighbouring
        # minima that match lines to their neighbours): b fixed and the
        # median a, and a tan(b rho) fitted to the base map's ranges
        b0 = 1.2 / max(rho.max(), 1.0)
        starts = [(float(np.median(rr / np.tan(b0 * np.maximum(rho, 1.0)))), b0)]
        sel = np.random.default_rng(0).choice(rho.size, min(rho.size, 4000), replace=False)
        starts.append(fit_tan_model(rho[sel], rr[sel]))
    p0 = np.array(pose if pose is not None else frame.pose0, float)

    def model(z):
        return RadialModel(z[0], z[1], z[2], z[3] / 1000)

    def fun(z, c, near):
        rm = model(z[:4])
        x, y = rm.ground_from_pixel(frame.u_px, frame.v_px)
        pz = (p0[0] + 1000 * z[4], p0[1] + 1000 * z[5], p0[2] + z[6])
        X, Y = field_from_robot(pz, x, y)
        e = field.distance_to_lines(X, Y) / frame.res_mm_per_px
        e = np.where(np.isfinite(e) & near, e, 1e3)
        return c * e / np.sqrt(c * c + e * e)

    def within(z):
        # the pixels within 7 m, chosen at each stage's start (as the full
        # fit does: chosen per evaluation, the fit could pull pixels inside)
        x, y = model(z[:4]).ground_from_pixel(frame.u_px, frame.v_px)
        return np.hypot(x, y) < 7000

    best = None
    with threads_for(0):
        for a0, b0 in starts:
            z = np.r_[cu, cv, a0, b0 * 1000, 0.0, 0.0, 0.0]
            for c in (6.0, 2.5, 1.0):
                sol = least_squares(fun, z, args=(c, within(z)), method="trf", diff_step=1e-5,
                                    x_scale=np.r_[5, 5, 50, 0.05, 1, 1, 0.05], xtol=1e-10, ftol=1e-10, max_nfev=200)
                z = sol.x
            if best is None or sol.cost < best[0]:
                best = (sol.cost, z)
    z = best[1]
    pz = (p0[0] + 1000 * z[4], p0[1] + 1000 * z[5], p0[2] + z[6])
    return model(z[:4]), pz


def radial_map_error(model: RadialModel, truth_x, truth_y, truth_status, radii_mm=(1000, 2000, 3000, 5000),
                     band=0.1, align: bool = True):
    """Map error of the radial model against the true map.  With ``align``
    the model's map is first moved by the best rigid motion onto the true
    one (its robot frame is the image centre's, with an unknown heading),
    which favours the baseline."""
    H, W = truth_status.shape
    vv, uu = np.nonzero(truth_status == 0)
    x, y = model.ground_from_pixel(uu, vv)
    tx, ty = truth_x[vv, uu], truth_y[vv, uu]
    r_true = np.hypot(tx, ty)
    ok = np.isfinite(x) & (r_true < 6000)
    if align:
        P = np.c_[x[ok], y[ok]]
        Q = np.c_[tx[ok], ty[ok]]
        mp, mq = P.mean(0), Q.mean(0)
        U, _, Vt = np.linalg.svd((P - mp).T @ (Q - mq))
        R = (U @ Vt).T
        if np.linalg.det(R) < 0:
            Vt[-1] *= -1
            R = (U @ Vt).T
        xy = (np.c_[x, y] - mp) @ R.T + mq
        x, y = xy[:, 0], xy[:, 1]
    err = np.hypot(x - tx, y - ty)
    rows = []
    for Rr in radii_mm:
        s = np.isfinite(err) & (np.abs(r_true - Rr) <= band * Rr)
        e = err[s]
        rows.append({"r_mm": Rr, "count": int(e.size), "median_mm": float(np.median(e)) if e.size else math.nan,
                     "p95_mm": float(np.percentile(e, 95)) if e.size else math.nan})
    return rows
