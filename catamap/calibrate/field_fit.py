"""The joint robust fit of calibration parameters and robot poses to the
white line pixels of one or more frames.

The misalignment parameters of MODEL.md and the robot's unknown pose on the
field are fitted together so that the line pixels, mapped through the
calibration, fall on the field model's lines.  The rim and the lens centre
found in the image stay as constraints, and every parameter has a prior
(its starting value, with a spread of about half MODEL.md's knock range), so
that combinations the image cannot separate stay at their priors instead of
wandering; what the data did determine is read off the posterior spread.

The fit (Gauss-Newton / trust region, scipy.optimize.least_squares) runs
coarse to fine: the per-pixel residual is the distance of the mapped point
to the nearest line centre, in image pixels (divided by the local
resolution), passed through the bounded cost ``rho(e) = c^2 e^2 / (c^2 +
e^2)`` (Lauer et al.'s line-matching cost, whose square root is used as the
residual), with c shrinking from 8 px to 1 px as the fit closes in.
Uncertainties come from the Jacobian at the solution; a parameter whose
posterior spread is below half its prior counts as determined.

Parameters, in order (key, prior sigma, unit)::

    camera.focal_mm                0.3 mm     (MODEL.md's whole half-range)
    camera.ccd_offset_mm[0..1]     0.08 mm
    camera.ccd_rotation_deg[1..2]  0.3 deg    (sensor tilt beta, gamma: the
                                              automatic mode has it from the posts;
                                              1 deg when they did not give it)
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
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np
from scipy.optimize import least_squares

from catamap.calibrate.pose_search import field_table, symmetric_poses
from catamap.calibrate.rim_lens import TILT_KEYS
from catamap.maps import analysis
from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import CalibrationLike, Geometry
from catamap.synth.field import Field, field_from_robot, field_from_robot_placed
from catamap.util.cache import LRUCache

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
# the sensor tilt's prior when no posts' vanishing point measured the start:
# about half MODEL.md's knock range (+-2 degrees), as the other priors
TILT_UNMEASURED_SIGMA_DEG = 1.0
# what a lens calibration (catamap lens, chessboards) measures: held at the
# base's values with ``hold_lens`` (one frame cannot separate them well from
# mtf and hmf, and a knock does not change them)
LENS_KEYS = ("camera.focal_mm", "lens.radial_correction[2]", "lens.radial_correction[3]")
RIM_SIGMA_PX = 0.3
# least_squares' xtol and ftol: the stages before the last only bring the start
STAGE_TOL = 1e-4
FINAL_TOL = 1e-8
LENS_SIGMA_PX = 0.5
# the finite differences' relative step (scipy's ``diff_step``)
DIFF_STEP = 1e-4


# what a knock or a new mounting moves (with the spin and the robot centre,
# which the body gives, and the pose): all ``hold_optics`` leaves free
MOUNTING_KEYS = ("ground.mirror_height_mm", "ground.tilt_deg[0]", "ground.tilt_deg[1]")


def fit_params(hold_lens: bool = False, hold_optics: bool = False, tilt_measured: bool = True) -> tuple:
    """The fitted keys of FIT_PARAMS.

    Parameters
    ----------
    hold_lens : bool
        The lens is calibrated: without the lens's keys (LENS_KEYS).
    hold_optics : bool
        The optics are calibrated (boards seen through the mirror): only the
        ground's height and tilt (MOUNTING_KEYS).
    tilt_measured : bool
        Whether the start's sensor tilt was measured (the posts' vanishing
        point); if not, its prior is :data:`TILT_UNMEASURED_SIGMA_DEG`.

    Returns
    -------
    tuple of (key, prior sigma, unit)
    """
    if hold_optics:
        return tuple(p for p in FIT_PARAMS if p[0] in MOUNTING_KEYS)
    out = tuple(p for p in FIT_PARAMS if not (hold_lens and p[0] in LENS_KEYS))
    if not tilt_measured:
        out = tuple((k, TILT_UNMEASURED_SIGMA_DEG, u) if k in TILT_KEYS else (k, s, u) for k, s, u in out)
    return out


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

    def ground(self, calib: CalibrationLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The line centres on the ground under ``calib``: (N,) x_mm, y_mm, status."""
        return self.offset(trace.ground_from_pixel(calib, self.u_px, self.v_px))

    def offset(self, ground: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Traced ridge points (x_mm, y_mm, status) moved by ``offset_mm`` to the line centres."""
        x, y, st = ground
        if self.offset_mm is not None:
            x, y = x + self.offset_mm[0], y + self.offset_mm[1]
        return x, y, st


@dataclass
class FitResult:
    """The field fit's calibration, poses, parameter table and residuals."""

    calib: object
    poses: list
    params: list                      # dicts: key, start, value, sigma, prior_sigma, determined
    held: list
    cost_px: dict
    residuals_mm: list                # per frame (N,) after the fit
    residuals_px: list                # per frame (N,) the same in image pixels (over the local resolution)
    ranges_mm: list                   # per frame (N,) robot-frame distance of each pixel
    azimuth_rad: list
    timings_ms: dict
    ambiguous_poses: list
    n_points: list
    pose_sigma: list = dc_field(default_factory=list)   # per frame (x_mm, y_mm, heading_rad) posterior sigmas
    param_cov: np.ndarray | None = None   # (npar, npar) posterior covariance of ``params``' values, their units
    information: np.ndarray | None = None  # (npar + 3 nf,) square J^T J at the solution, z's units (priors in it)


class FieldProblem:
    """Residuals of the joint fit: z = [theta (normalised by the priors),
    per frame: x/1000, y/1000, heading]."""

    def __init__(self, base: Calibration, frames: list[Frame], field: Field, params: tuple,
                 lens_weight: bool = True):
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
        # coarse stages look distances up in a 25 mm table; the last stage
        # uses the exact distance, since the table rounds off the V of |d|
        # at the line centre
        self.table = field_table(field, 25.0)
        self.exact = False
        self.far = None
        self.stages: list = []
        self.nfev = 0
        self.njev = 0
        # a finite-difference Jacobian moves one entry of z at a time: a pose
        # entry leaves the trace as it was, a ground or robot key the rim and
        # the lens centre (the camera's view of its own mirror)
        self._optics = np.array([not k.startswith(("ground.", "robot.")) for k in self.keys], bool)
        self._traced = LRUCache(2 * len(self.keys) + 8)
        self._last = None
        self._own_view = LRUCache(2 * len(self.keys) + 8)

    def fix_far(self, z: np.ndarray) -> None:
        """Fix, for the coming stage, which pixels lie beyond its range (as
        mapped by ``z``)."""
        theta, _ = self.unpack(z)
        g = Geometry(self.calib_of(theta), exact_lens=True)
        far = []
        for fr in self.frames:
            x, y, _ = fr.ground(g)
            far.append(~(np.hypot(x, y) <= self.max_range_mm))
        self.far = far

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, list]:
        """(parameter values, per-frame poses (x_mm, y_mm, heading_rad)) of ``z``."""
        theta = self.theta0 + self.sig * z[:len(self.keys)]
        poses = []
        for f in range(self.nf):
            q = z[len(self.keys) + 3 * f: len(self.keys) + 3 * f + 3]
            p0 = self.frames[f].pose0
            poses.append((p0[0] + 1000 * q[0], p0[1] + 1000 * q[1], p0[2] + q[2]))
        return theta, poses

    def calib_of(self, theta: np.ndarray) -> Calibration:
        """The base calibration with the fitted keys at ``theta`` (not validated)."""
        return self.base.with_values(dict(zip(self.keys, theta)), validate=False)

    def _line_residual(self, k, fr, ground, pose):
        """The bounded line cost of frame ``k``'s pixels, mapped to ``ground``
        (x, y, status: (N,) or (M, N)) and placed by ``pose`` (three floats,
        or three (M, 1) arrays, one pose per row)."""
        c = self.c_px
        x, y, st = ground
        X, Y = field_from_robot_placed(*pose, x, y)
        if self.exact:
            d = self.field.distance_to_lines(X, Y)
        else:
            fin = np.isfinite(X) & np.isfinite(Y)   # the table cannot index NaN
            d = np.where(fin, self.table.distance(np.where(fin, X, 0.0), np.where(fin, Y, 0.0)), np.inf)
        e = d / fr.res_mm_per_px
        # the stage's pixels are chosen once, at its start (fix_far), so that
        # no pixel jumps between the constant and its line distance
        far = self.far[k] if self.far is not None else np.hypot(x, y) > self.max_range_mm
        e = np.where((st != 0) | ~np.isfinite(e), 1e3, e)
        # the plain bounded cost, not a smoothed |e| (docs/decisions.md)
        r = c * e / np.sqrt(c * c + e * e)
        # pixels beyond the stage's range count as a constant: no pull
        r = np.where(far, c, r)
        return r / math.sqrt(max(fr.u_px.size, 1) / 1000.0)

    @staticmethod
    def _placing(pose) -> tuple[float, float, float, float]:
        """(x_mm, y_mm, cos, sin) of a pose, as field_from_robot_placed takes them."""
        px, py, h = (float(p) for p in pose)
        return px, py, math.cos(h), math.sin(h)

    def _trace(self, theta: np.ndarray) -> tuple[Geometry, list]:
        """The geometry at ``theta`` and every frame's line centres on the ground."""
        g = Geometry(self.calib_of(theta), exact_lens=True)
        return g, [fr.ground(g) for fr in self.frames]

    def _view_of_mirror(self, g: Geometry) -> tuple[dict | None, tuple | None]:
        """The rim's image (when a frame has one) and the lens centre's pixel (when used)."""
        rim = analysis.rim_in_image(g, n=48) if any(fr.rim is not None for fr in self.frames) else None
        lens = None
        if self.use_lens and any(fr.lens is not None for fr in self.frames):
            lens, self._lens_start = analysis.lens_centre_in_image(g, start=self._lens_start, return_start=True)
        return rim, lens

    def _own_residuals(self, fr, rim, lens) -> list:
        """A frame's rim and lens-centre residuals (px over their sigmas)."""
        out = []
        if fr.rim is not None:
            d = [rim["center_px"][0] - fr.rim[0], rim["center_px"][1] - fr.rim[1], rim["radius_px"] - fr.rim[2]]
            out.append(np.array(d) / RIM_SIGMA_PX)
        if fr.lens is not None and self.use_lens:
            out.append(np.array([lens[0] - fr.lens[0], lens[1] - fr.lens[1]]) / LENS_SIGMA_PX)
        return out

    def residuals(self, z: np.ndarray) -> np.ndarray:
        """All residuals at ``z``: lines, rims, lens centres and priors."""
        # the Jacobian asks again for the point just evaluated: the last
        # answer is kept with the stage's state it depends on
        key = (z.tobytes(), self.c_px, self.max_range_mm, self.exact, id(self.far))
        if self._last is not None and self._last[0] == key:
            return self._last[1].copy()   # a copy: a solver may scale its f in place
        out = self._residuals(z)
        self._last = (key, out.copy())
        return out

    def _residuals(self, z: np.ndarray) -> np.ndarray:
        theta, poses = self.unpack(z)
        g, grounds = self._traced.get_or(theta.tobytes(), lambda: self._trace(theta))
        rim, lens = self._own_view.get_or(theta[self._optics].tobytes(), lambda: self._view_of_mirror(g))
        out = []
        for k, (fr, pose) in enumerate(zip(self.frames, poses)):
            out.append(self._line_residual(k, fr, grounds[k], self._placing(pose)))
            out += self._own_residuals(fr, rim, lens)
        out.append(z[:len(self.keys)])   # the priors
        return np.concatenate(out)

    def residuals_many(self, zs: list, near: np.ndarray | None = None) -> list:
        """``[residuals(z) for z in zs]`` (the same but for the batched trace's
        last digits, :func:`trace.ground_from_pixel_many`), with the traces
        that no cache holds done in one batch and the line costs of all z in
        one pass (a finite-difference Jacobian's columns).  ``near``: a point
        traced before, whose calibration the new ones are built from by
        changing only the keys that differ."""
        unpacked = [self.unpack(z) for z in zs]
        traced = {}
        for theta, _ in unpacked:
            key = theta.tobytes()
            if key not in traced:
                traced[key] = self._traced.get(key)
        new = [k for k, v in traced.items() if v is None]
        if new:
            geoms = [Geometry(self._calib_near(np.frombuffer(k), near), exact_lens=True) for k in new]
            per_frame = [trace.ground_from_pixel_many(geoms, fr.u_px, fr.v_px) for fr in self.frames]
            for m, (key, g) in enumerate(zip(new, geoms)):
                grounds = [fr.offset((x[m], y[m], st[m])) for fr, (x, y, st) in zip(self.frames, per_frame)]
                traced[key] = self._traced.put(key, (g, grounds))
        views = []
        for theta, _ in unpacked:   # in order: the lens centre's search starts where the last ended
            g = traced[theta.tobytes()][0]
            views.append(self._own_view.get_or(theta[self._optics].tobytes(), lambda g=g: self._view_of_mirror(g)))
        lines = []
        for k, fr in enumerate(self.frames):
            ground = [np.stack([traced[th.tobytes()][1][k][j] for th, _ in unpacked]) for j in range(3)]
            placing = np.array([self._placing(poses[k]) for _, poses in unpacked])[:, :, None]
            lines.append(self._line_residual(k, fr, ground, tuple(placing[:, j] for j in range(4))))
        out = []
        for m, z in enumerate(zs):
            parts = []
            for k, fr in enumerate(self.frames):
                parts.append(lines[k][m])
                parts += self._own_residuals(fr, *views[m])
            parts.append(z[:len(self.keys)])
            out.append(np.concatenate(parts))
        return out

    def _calib_near(self, theta: np.ndarray, near: np.ndarray | None) -> Calibration:
        """:meth:`calib_of` ``theta``, from ``near``'s traced calibration when
        there is one (the same values, fewer keys replaced)."""
        if near is not None:
            theta0 = self.unpack(near)[0]
            hit = self._traced.get(theta0.tobytes())
            if hit is not None:
                diff = np.flatnonzero(theta != theta0)
                return hit[0].calib.with_values({self.keys[i]: theta[i] for i in diff}, validate=False)
        return self.calib_of(theta)

    def jacobian(self, z: np.ndarray, free: np.ndarray) -> np.ndarray:
        """d residuals / d z[free] by scipy's '2-point' differences with the
        relative step :data:`DIFF_STEP` (least_squares' own steps; the
        columns' traces 1e-11 mm from one-at-a-time ones), the columns in one
        :meth:`residuals_many`."""
        idx = np.flatnonzero(free)
        x0 = z[idx]
        f0 = self.residuals(z)
        sign = (x0 >= 0).astype(float) * 2 - 1
        h = DIFF_STEP * sign * np.abs(x0)
        h = np.where((x0 + h) - x0 == 0, np.finfo(float).eps ** 0.5 * sign * np.maximum(1.0, np.abs(x0)), h)
        zs = []
        for i, j in enumerate(idx):
            zz = z.copy()
            zz[j] = x0[i] + h[i]
            zs.append(zz)
        cols = [(f - f0) / ((x0[i] + h[i]) - x0[i]) for i, f in enumerate(self.residuals_many(zs, near=z))]
        return np.stack(cols, axis=1)

    def line_errors_mm(self, z: np.ndarray) -> list:
        """Per frame: ((N,) distance to the nearest line centre mm, (N,)
        robot-frame range mm, (N,) robot-frame azimuth rad)."""
        theta, poses = self.unpack(z)
        calib = self.calib_of(theta)
        out = []
        for fr, pose in zip(self.frames, poses):
            x, y, st = fr.ground(calib)
            X, Y = field_from_robot(pose, x, y)
            out.append((self.field.distance_to_lines(X, Y), np.hypot(x, y), np.arctan2(y, x)))
        return out


def solve_stages(prob: FieldProblem, z: np.ndarray, stages: list, free_mask: np.ndarray | None = None,
                 max_nfev: int = 60, check: Callable | None = None) -> tuple[np.ndarray, object]:
    """Run ``least_squares`` once per stage (c_px, max_range_mm) over the
    entries of ``z`` in ``free_mask`` (all by default); the last stage at
    c <= 1 px uses the exact line distance; ``check(z)``, when given, runs
    after every stage but the last (it raises to stop).  Returns (z, the
    last solution)."""
    n = z.size
    free = np.ones(n, bool) if free_mask is None else free_mask
    for c_px, rng in stages:
        prob.c_px, prob.max_range_mm = c_px, rng
        prob.exact = (c_px, rng) == stages[-1] and c_px <= 1.0
        prob.fix_far(z)

        def fun(zf, z=z):
            zz = z.copy()
            zz[free] = zf
            return prob.residuals(zz)

        last = (c_px, rng) == stages[-1]
        tol = FINAL_TOL if last else STAGE_TOL
        def jac(zf, z=z):
            zz = z.copy()
            zz[free] = zf
            return prob.jacobian(zz, free)

        sol = least_squares(fun, z[free], jac=jac, method="trf", x_scale=1.0, max_nfev=max_nfev,
                            xtol=tol, ftol=tol)
        z = z.copy()
        z[free] = sol.x
        prob.stages = prob.stages + [(c_px, rng, int(sol.nfev), int(sol.njev or 0), int(sol.status),
                                      float(sol.cost))]
        prob.nfev = prob.nfev + sol.nfev
        prob.njev = prob.njev + (sol.njev or 0)
        if check is not None and not last:
            check(z)
    return z, sol


def fit_field(base: Calibration, frames: list[Frame], field: Field, params: tuple = FIT_PARAMS,
              progress: Callable[[str, float], None] | None = None, stop_invalid: bool = False,
              spread: dict[str, float] | None = None) -> FitResult:
    """Fit calibration parameters and poses to line pixels of one or more frames.

    Parameters
    ----------
    base : Calibration
        The starting calibration (the automatic mode's).
    frames : list of Frame
        The line pixels and starting poses.
    field : Field
        The field model whose lines the pixels should fall on.
    params : tuple of (key, prior sigma, unit)
        The keys fitted (default FIT_PARAMS).
    progress : callable(step, fraction), optional
    stop_invalid : bool
        Raise CalibrationError as soon as a stage ends outside the model's
        domain (a negative mirror height, say) instead of running the stages
        left: for a search that tries many starts and drops the fits that
        diverge.
    spread : {key: real one-sigma spread}, optional
        Keys the priors hold tighter than they are known (for a stable
        fit): ``param_cov`` is then the fit's mean squared error with that
        spread (:func:`parameter_mse`), not the tight prior's covariance.

    Returns
    -------
    FitResult
    """
    # no thread count set here: each evaluation's trace is small and runs on
    # one thread, a Jacobian's batch of them on the threads there are
    return _fit_field(base, frames, field, params, progress, stop_invalid, spread)


def _parameter_cov(params, info: np.ndarray) -> np.ndarray:
    """The parameters' posterior covariance (npar, npar), in their own
    units, the poses marginalised out.

    It is taken in the noise the residuals assume (1 px per line pixel, as
    if 1000 of them; the rim 0.3 px, the lens 0.5 px), not rescaled by the
    residuals' measured spread (on rendered frames the errors are biases
    more than noise); ``info`` is the fit's J^T J at the solution."""
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(info)
    s = np.array([sig for _, sig, _ in params])
    n = s.size
    return cov[:n, :n] * np.outer(s, s)


def parameter_mse(fit: FitResult, spread: dict[str, float]) -> np.ndarray | None:
    """The parameters' mean squared error (npar, npar), their units, when
    some keys' real spread is wider than the prior the fit held them to.

    A fit may hold a key near its start more tightly than the key is known
    (the unknown mirror's sensor tilt, for a stable fit). Its covariance then
    speaks of that prior, not of the key: the estimate's error is the noise
    through the fit plus the prior's pull on a start that is off by the real
    spread, ``H^-1 (H_data + P S P) H^-1`` (H the fit's information, P its
    prior, S the real spread's), with the poses marginalised out.

    Parameters
    ----------
    fit : FitResult with ``information``
    spread : {key: real one-sigma spread, the key's unit}; keys not fitted,
        or whose prior is as wide, change nothing

    Returns
    -------
    (npar, npar) ndarray, or None without the fit's information. With no key
    wider than its prior it is ``fit.param_cov``.
    """
    if fit.information is None:
        return None
    return _mse([p["key"] for p in fit.params], np.array([p["prior_sigma"] for p in fit.params]),
                fit.information, spread)


def _mse(keys: list, s: np.ndarray, information: np.ndarray, spread: dict[str, float]) -> np.ndarray:
    """:func:`parameter_mse` from the keys, their prior sigmas and the fit's information."""
    n = s.size
    ratio2 = np.array([max(spread.get(k, sig), sig) / sig for k, sig in zip(keys, s)]) ** 2
    prior = np.zeros(information.shape[0])
    prior[:n] = 1.0      # the priors' rows of z: identity on the parameters
    real = prior.copy()
    real[:n] = ratio2
    try:
        inv = np.linalg.inv(information)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(information)
    mse = inv @ (information + np.diag(real - prior)) @ inv
    return mse[:n, :n] * np.outer(s, s)


def _parameter_rows(prob: FieldProblem, params, theta, cov: np.ndarray) -> list[dict]:
    """The parameter table: start, value, posterior sigma (from ``cov``,
    :func:`_parameter_cov`) and whether the image determined it."""
    rows = []
    for i, (k, s, unit) in enumerate(params):
        post = float(math.sqrt(max(cov[i, i], 0.0)))
        rows.append({"key": k, "unit": unit, "start": float(prob.theta0[i]), "value": float(theta[i]),
                     "sigma": post, "prior_sigma": s, "determined": bool(post < 0.5 * s)})
    return rows


def _pose_sigmas(info: np.ndarray, nf: int) -> list:
    """Per frame (x_mm, y_mm, heading_rad) posterior sigmas from the fit's
    J^T J, in the noise the residuals assume (as :func:`_parameter_cov`)."""
    cov = np.linalg.pinv(info)
    d = np.sqrt(np.maximum(np.diag(cov), 0.0))
    free = info.shape[0] - 3 * nf   # the poses are the last 3 nf entries
    return [(1000 * float(d[free + 3 * f]), 1000 * float(d[free + 3 * f + 1]), float(d[free + 3 * f + 2]))
            for f in range(nf)]


def _fit_field(base, frames, field, params, progress, stop_invalid=False, spread=None):
    t0 = time.perf_counter()
    prob = FieldProblem(base, frames, field, params)
    npar = len(prob.keys)
    z = np.zeros(npar + 3 * len(frames))
    timings = {}
    # 1. poses alone, near points, a wide cost
    pose_mask = np.zeros(z.size, bool)
    pose_mask[npar:] = True
    if progress:
        progress("fitting the pose", 0.45)
    z, _ = solve_stages(prob, z, [(8.0, 4000.0)], pose_mask, max_nfev=40)
    timings["pose_ms"] = (time.perf_counter() - t0) * 1000
    # 2. everything, coarse to fine
    if progress:
        progress("fitting the calibration", 0.6)
    check = (lambda zz: base.with_values(dict(zip(prob.keys, prob.unpack(zz)[0])))) if stop_invalid else None
    z, sol = solve_stages(prob, z, [(6.0, 5000.0), (2.5, 7000.0), (1.0, 7000.0)], None, max_nfev=60, check=check)
    timings["fit_ms"] = (time.perf_counter() - t0) * 1000 - timings["pose_ms"]
    timings["evaluations"] = prob.nfev
    timings["jacobians"] = prob.njev
    timings["stages"] = prob.stages
    theta, poses = prob.unpack(z)
    calib = base.with_values(dict(zip(prob.keys, theta)))
    info = sol.jac.T @ sol.jac
    cov = _mse(prob.keys, prob.sig, info, spread) if spread else _parameter_cov(params, info)
    rows = _parameter_rows(prob, params, theta, cov)
    errs = prob.line_errors_mm(z)
    held = [{"key": k, "value": base.get(k)} for k in HELD_PARAMS]
    held += [{"key": k, "value": base.get(k)} for k, _, _ in FIT_PARAMS if k not in prob.keys]
    amb = [symmetric_poses(p, field) for p in poses]
    cost = {"median_px": float(np.median(np.concatenate([e[0] / f.res_mm_per_px for e, f in zip(errs, frames)]))),
            # what the last stage minimised (lines, rim, lens, priors)
            "robust": float(sol.cost),
            # the same less the priors, which are about the start: fits from different starts compare on this
            "data": float(sol.cost - 0.5 * np.sum(z[:npar] ** 2))}
    return FitResult(calib=calib, poses=[tuple(map(float, p)) for p in poses], params=rows, held=held,
                     cost_px=cost, residuals_mm=[e[0] for e in errs],
                     residuals_px=[e[0] / f.res_mm_per_px for e, f in zip(errs, frames)],
                     ranges_mm=[e[1] for e in errs],
                     azimuth_rad=[e[2] for e in errs], timings_ms=timings, ambiguous_poses=amb,
                     n_points=[int(f.u_px.size) for f in frames], pose_sigma=_pose_sigmas(info, len(frames)),
                     param_cov=cov, information=info)
