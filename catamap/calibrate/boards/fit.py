"""The joint fit of the physical model with each board's pose, from
checkerboard corners seen in the mirror.

Each corner's residual is its reprojection through the non-central model
(:func:`catamap.model.project_scene.pixel_from_scene_point`) minus where it
was detected, in pixels, under a soft-L1 loss whose knee follows the
corners' own robust spread.  What the boards cannot see is held: the sensor
spin alpha (a turn of every board about the mirror axis gives nearly the
same image), the lens term k0, the ground and the robot frame (a field
frame gives them: ``catamap calibrate --hold-optics``).  The misalignments
carry only very wide priors, which keep the normal equations defined; a
parameter whose posterior spread is not well below its prior's is reported
as held by the prior.  A mirror of unknown shape frees the conic's vertex
radius and constant (and an even asphere's first terms); its scale, which a
near-central mirror leaves almost free, is held by the rim: the rim's
radius in mm must image at the radius of the rim circle found in the
frames (else the vertex radius is held, and the report says so).  The rim
seen also holds, weakly, where the mirror sits (known or not), which closes
the valley of sensor tilt against mirror and CCD offsets that boards leave.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from catamap.calibrate.boards import solver, start
from catamap.calibrate.boards.packing import Packer
from catamap.model import calibration as calib_mod
from catamap.model import layout as L
from catamap.model import project, project_scene
from catamap.model.errors import CalibrationError
from catamap.util.jit import threads_for

# The optics the boards give, in order: key, unit, prior sigma (None: none).  The
# priors are about a hundred times MODEL.md's knock ranges: they only keep the
# normal equations defined; tighter ones biased the fit (docs/decisions.md).
OPTICS = [
    ("camera.focal_mm", "mm", None),
    ("camera.ccd_offset_mm[0]", "mm", 30.0),
    ("camera.ccd_offset_mm[1]", "mm", 30.0),
    ("camera.ccd_rotation_deg[1]", "deg", 400.0),
    ("camera.ccd_rotation_deg[2]", "deg", 400.0),
    ("lens.radial_correction[2]", "", 0.4),
    ("lens.radial_correction[3]", "", 1.2),
    ("lens.radial_correction[1]", "", 0.05),
    ("mirror.apex_height_mm", "mm", None),
    ("mirror.axis_offset_mm[0]", "mm", 400.0),
    ("mirror.axis_offset_mm[1]", "mm", 400.0),
]
# ... and, for a mirror of unknown shape, its conic
PROFILE = [
    ("mirror.radius_mm", "mm", None),
    ("mirror.conic_constant", "", None),
]
# ... and, for an even asphere, its first two terms
ASPHERE = [
    ("mirror.coefficients[0]", "mm^-3", None),
    ("mirror.coefficients[1]", "mm^-5", None),
]
# ... and, for a camera not known, the pixels' aspect, and C's linear term as free as the rest
UNKNOWN_CAMERA = (("camera.pixel_pitch_mm[1]", "mm", None), ("lens.radial_correction[1]", "", 5.0))
MISS_PX = 30.0        # residual of a corner that the model sees no reflection of
RIM_PENALTY_PX_PER_MM = 10.0  # a corner reflected on the mirror continued past its rim: added per mm past it
F_SCALE_PX = 1.0      # soft-L1 knee of the first fit (px); then the residuals' own robust spread
MIN_F_SCALE_PX = 0.05
RIM_SIGMA_PX = 0.2    # the rim circle's radius accuracy, for the scale gauge
RIM_CIRCLE_SIGMA_PX = 10.0  # each rim point's, for a known mirror: a weak hold on what boards leave free
RIM_POINTS = 24
RIM_CENTRE_UNKNOWN = True   # the rim's centre also weakly holds an unknown mirror ...
RIM_CENTRE_SIGMA_PX = 10.0  # ... at this spread a point (docs/decisions.md)
_AZ = np.linspace(0, 2 * np.pi, RIM_POINTS, endpoint=False)
_COS, _SIN = np.cos(_AZ), np.sin(_AZ)
HELD_RATIO = 0.5      # posterior / prior spread above which the prior held it
RTOL = 1e-7     # the fit stops when a step lowers the cost by less than this fraction


@dataclass
class Board:
    """One board's corners and its fitted pose."""

    file: str
    corners_px: np.ndarray     # (N, 2)
    board_mm: np.ndarray       # (N, 2), the labelling that fits
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    residuals_px: np.ndarray | None = None   # (N, 2) reprojected - detected
    error_px: float = float("nan")           # mean reprojection error at the start's pose


@dataclass
class BoardFit:
    """The result of :func:`fit_boards`."""

    calib: calib_mod.Calibration
    boards: list[Board]
    parameters: list[dict]     # name, value, sigma, unit, held, prior_sigma
    mean_error_px: float
    rms_px: float
    median_error_px: float
    gauge: str                 # what fixes the scale
    notes: list[str]
    time_s: float


def _rotation(rv: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rv, dtype=np.float64))[0]


def _past_rim_penalised(r: np.ndarray, mirror_mm: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Residuals (n, 2) px, lengthened by RIM_PENALTY_PX_PER_MM for each mm
    that a corner's mirror point (n, 3), camera frame, lies past the rim."""
    past = np.hypot(mirror_mm[:, 0] - P[L.MCX], mirror_mm[:, 2] - P[L.MCZ]) - P[L.RIM]
    out = past > 0.0      # NaN rows (misses) compare False
    if out.any():
        d = r[out]
        size = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        r[out] = d * (1.0 + RIM_PENALTY_PX_PER_MM * past[out] / size)[:, None]
    return r


class _Problem:
    """The residual vector over (optics..., then rvec, t for each board)."""

    def __init__(self, base, boards, names, priors, rim_circle, rim_whole=False):
        self.base, self.boards, self.names = base, boards, names
        self.units = units_of(names, base)
        self.priors = priors                      # (index, centre, sigma)
        self.rim_circle = rim_circle
        self.rim_whole = rim_whole
        self.n_rim = 0 if rim_circle is None else (RIM_POINTS if rim_whole else 1 + RIM_POINTS * RIM_CENTRE_UNKNOWN)
        self.n_opt = len(names)
        self.sizes = [len(b.corners_px) for b in boards]
        self.obs = np.concatenate([b.corners_px for b in boards])
        self.B = [start.board_points(b.board_mm) for b in boards]
        self.guess = None    # mirror points of the last Jacobian's point: Newton's starts
        self.mirror_mm = None  # mirror points of the last evaluation
        self.packer = Packer(base, names)
        # columns whose step leaves each corner's mirror point where it is
        self.camera_side = [n.startswith(("camera.", "lens.")) for n in names]
        self.last = (None, None, None)
        # one-entry memos: a Jacobian's optics columns keep the poses, its pose columns the optics
        self._geometry_memo = (None, None)
        self._points_memo = (None, None)
        self._rim_sag_memo = (None, None, None)

    def calib(self, x: np.ndarray) -> calib_mod.Calibration:
        values = x[:self.n_opt] * self.units
        return self.base.with_values(dict(zip(self.names, map(float, values))), validate=False)

    def poses(self, x: np.ndarray):
        for i in range(len(self.boards)):
            p = x[self.n_opt + 6 * i: self.n_opt + 6 * i + 6]
            yield _rotation(p[:3]), p[3:]

    def geometry(self, x: np.ndarray):
        key = x[:self.n_opt].tobytes()
        if self._geometry_memo[0] != key:
            self._geometry_memo = (key, self.packer.geometry(x[:self.n_opt] * self.units))
        return self._geometry_memo[1]

    def scene_points(self, x: np.ndarray) -> np.ndarray:
        """The boards' corners in the camera frame (N, 3), mm."""
        key = x[self.n_opt:].tobytes()
        if self._points_memo[0] != key:
            X = np.concatenate([B @ R.T + t for B, (R, t) in zip(self.B, self.poses(x))])
            self._points_memo = (key, X)
        return self._points_memo[1]

    def corner_residuals(self, x: np.ndarray, g=None, X=None) -> np.ndarray:
        g = g or self.geometry(x)
        X = self.scene_points(x) if X is None else X
        # beyond the rim, the surface continued: a residual that grows past the rim draws the fit back
        u, v, status, m = project_scene.pixel_from_scene_point(g, X, return_mirror=True,
                                                               guess_mirror_mm=self.guess, beyond_rim=True)
        self.mirror_mm = np.where((status == 1)[:, None], np.nan, m)
        if self.guess is None:
            self.guess = self.mirror_mm
        r = np.column_stack([u, v]) - self.obs
        r[status == 1] = MISS_PX
        return _past_rim_penalised(r, self.mirror_mm, g.P)

    def _camera_side_residuals(self, g, mirror_mm: np.ndarray) -> np.ndarray:
        # the camera's side (sensor, lens) does not move where a corner reflects
        miss = np.isnan(mirror_mm[:, 0])
        u, v = project.pixel_from_camera_point(g, np.where(miss[:, None], 1.0, mirror_mm))
        r = np.column_stack([u, v]) - self.obs
        r[miss] = MISS_PX
        return _past_rim_penalised(r, mirror_mm, g.P)

    def rim_residuals(self, x: np.ndarray, g=None) -> np.ndarray:
        if self.rim_circle is None:
            return np.zeros(0)
        g = g or self.geometry(x)
        P = g.P
        rim = P[L.RIM]
        if self._rim_sag_memo[:2] != (g.profile, rim):
            self._rim_sag_memo = (g.profile, rim, float(g.profile.sag(np.array([rim]))[0]))
        sag = self._rim_sag_memo[2]
        pts = np.column_stack([P[L.MCX] + rim * _COS, np.full(RIM_POINTS, P[L.MTF] + sag), P[L.MCZ] + rim * _SIN])
        u, v = project.pixel_from_camera_point(g, pts)
        cu, cv_, cr = self.rim_circle
        d = np.hypot(u - cu, v - cv_) - cr
        if self.rim_whole:      # a known mirror: where its rim images, centre and size
            return d / RIM_CIRCLE_SIGMA_PX
        # an unknown mirror: the rim's size is the scale's gauge; its centre a weak hold
        gauge = np.array([d.mean() / RIM_SIGMA_PX])
        if not RIM_CENTRE_UNKNOWN:
            return gauge
        return np.concatenate([gauge, (d - d.mean()) / RIM_CENTRE_SIGMA_PX])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.last[0] is not None and np.array_equal(self.last[0], x):
            return self.last[1]
        self.mirror_mm = None
        f = self._evaluate(x)
        self.last = (x.copy(), f, self.mirror_mm)
        return f

    def _evaluate(self, x: np.ndarray, corners_only: bool = False, mirror_mm: np.ndarray | None = None) -> np.ndarray:
        """The residuals at x; ``mirror_mm``, the corners' mirror points when
        only the camera's side moved from where they were found."""
        prior = [(x[i] - c) / s for i, c, s in self.priors]
        try:
            g = self.geometry(x)
            corners = (self.corner_residuals(x, g) if mirror_mm is None
                       else self._camera_side_residuals(g, mirror_mm)).ravel()
            if corners_only:
                return corners
            rim = self.rim_residuals(x, g)
        except CalibrationError:    # a step out of the model's domain (a mirror no longer convex)
            corners = np.full(2 * sum(self.sizes), MISS_PX)
            if corners_only:
                return corners
            rim = np.full(self.n_rim, MISS_PX)
        return np.concatenate([corners, rim, prior])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Forward differences, dense: one evaluation per optics value; the
        poses' columns by the chain rule, three evaluations for the pixels'
        derivatives along the corners' x, y and z, then each board's
        dX/dpose (Rodrigues' Jacobian; dX/dt = I)."""
        f0 = self(x)
        if self.last[2] is not None:
            # the columns' Newton searches start from this point's mirror points, one step away
            self.guess = self.last[2]
        J = np.zeros((f0.size, x.size))
        h = 1e-6 * np.maximum(1.0, np.abs(x))
        for j in range(self.n_opt):
            xp = x.copy()
            xp[j] += h[j]
            J[:, j] = (self._evaluate(xp, mirror_mm=self.last[2] if self.camera_side[j] else None) - f0) / h[j]
        if self.boards:
            self._pose_columns(x, f0, J)
        return J

    def _pose_columns(self, x: np.ndarray, f0: np.ndarray, J: np.ndarray) -> None:
        n_c = 2 * sum(self.sizes)
        r0 = f0[:n_c].reshape(-1, 2)
        X0 = self.scene_points(x)
        try:
            g = self.geometry(x)
        except CalibrationError:
            return
        hx = 1e-6 * np.maximum(1.0, np.abs(X0))
        G = np.empty((len(X0), 2, 3))          # d(u, v)/d(X, Y, Z) per corner
        for k in range(3):
            Xp = X0.copy()
            Xp[:, k] += hx[:, k]
            G[:, :, k] = (self.corner_residuals(x, g, Xp) - r0) / hx[:, k:k + 1]
        start_row = 0
        for i, B in enumerate(self.B):
            p = x[self.n_opt + 6 * i: self.n_opt + 6 * i + 3]
            _, dR = cv2.Rodrigues(np.asarray(p, dtype=np.float64))   # (3, 9): d(R, row-major)/d(rvec)
            dX = np.empty((len(B), 3, 6))
            for j in range(3):
                dX[:, :, j] = B @ dR[j].reshape(3, 3).T
            dX[:, :, 3:] = np.eye(3)
            n = len(B)
            blk = np.einsum("nak,nkj->naj", G[start_row:start_row + n], dX)   # (n, 2, 6)
            c0 = self.n_opt + 6 * i
            J[2 * start_row:2 * (start_row + n), c0:c0 + 6] = blk.reshape(2 * n, 6)
            start_row += n

    def robust_rows(self) -> np.ndarray:
        """The corner and rim rows (under the robust loss), not the priors."""
        n = 2 * sum(self.sizes) + self.n_rim
        return np.arange(n + len(self.priors)) < n


def units_of(names: list[str], calib: calib_mod.Calibration) -> np.ndarray:
    """The unit each fitted value is counted in: 1, except an asphere's
    coefficient a_2k, counted as its sag at the rim (mm) so that every
    variable moves on a comparable scale."""
    rim = calib.mirror.rim_radius_mm
    out = np.ones(len(names))
    for i, n in enumerate(names):
        if n.startswith("mirror.coefficients["):
            out[i] = rim ** -(4 + 2 * int(n[len("mirror.coefficients["):-1]))
    return out


def _x0(base, names, boards) -> np.ndarray:
    opt = [float(base.get(n)) for n in names] / units_of(names, base)
    poses = [np.concatenate([cv2.Rodrigues(b.R)[0].ravel(), b.t_mm]) for b in boards]
    return np.concatenate([opt] + poses)


def _solve(prob: _Problem, x0: np.ndarray, max_nfev: int, f_scale: float = F_SCALE_PX,
           stop=None) -> solver.Solution:
    # a few hundred corners a call: one thread throughout, set once rather than twice per call
    with threads_for(0):
        return solver.levenberg_marquardt(prob, prob.jacobian, x0, prob.robust_rows(), f_scale,
                                          max_iter=max_nfev, rtol=RTOL, stop=stop)


def _table(prob: _Problem, res, rows) -> list[dict]:
    J = res.jac
    r = prob.corner_residuals(res.x).ravel()
    dof = max(1, r.size - res.x.size)
    s2 = float(np.sum(np.minimum(r * r, 9.0)) / dof)
    try:
        cov = s2 * np.linalg.pinv(J.T @ (res.weights[:, None] * J))
    except np.linalg.LinAlgError:
        cov = np.full((res.x.size, res.x.size), np.nan)
    out = []
    for i, (name, unit, prior) in enumerate(rows):
        sd = float(math.sqrt(max(cov[i, i], 0.0))) * prob.units[i]
        held = prior is not None and sd > HELD_RATIO * prior
        out.append({"name": name, "value": float(res.x[i] * prob.units[i]), "sigma": sd, "unit": unit,
                    "held": bool(held), "prior_sigma": prior})
    return out


@dataclass
class Setup:
    """What a fit frees, holds and weighs: built once by :func:`fit_boards`
    and reused by its refits (leave-one-out)."""

    base: calib_mod.Calibration
    rows: list            # (key, unit, prior sigma) of the free optics, in order
    rim_circle: tuple | None
    gauge: str
    hold: set
    f_scale_px: float = F_SCALE_PX   # the loss's knee: set from the first fit's residuals
    flip_tilts: bool = True          # try the tilt's sign flips (not when starting from a fit)
    rim_whole: bool = False          # the rim seen constrains a known mirror's centre and size

    @property
    def names(self) -> list[str]:
        return [r[0] for r in self.rows]

    def problem(self, start_calib, boards) -> _Problem:
        u = units_of(self.names, self.base)
        priors = [(i, float(self.base.get(n)) / u[i], s / u[i])
                  for i, (n, _, s) in enumerate(self.rows) if s is not None]
        return _Problem(start_calib, boards, self.names, priors, self.rim_circle, self.rim_whole)


def make_setup(base: calib_mod.Calibration, *, mirror: str = "known", rim_circle=None,
               hold: tuple[str, ...] = (), free: tuple = (), rim_radius_known: bool = True) -> Setup:
    """The parameters a fit frees and what fixes its scale.

    Parameters
    ----------
    base : Calibration
        The priors' centres; its mirror is converted for ``mirror``.
    mirror : "known", "conic" or "asphere"
        Hold the base's mirror, or free a conic, or a conic with two even
        asphere terms.
    rim_circle : (u, v, r) px, optional
        The rim seen in the frames (the scale of an unknown mirror).
    rim_radius_known : bool
        Whether the base's rim radius in mm is known (given); an unknown
        mirror's rim holds the scale only then, else its vertex radius is held.
    hold : keys of :data:`OPTICS` to hold at the base's values.
    free : extra (key, unit, prior sigma) rows to free.
    """
    hold_set = set(hold)
    replaced = {r[0] for r in free}
    rows = [r for r in OPTICS if r[0] not in replaced] + list(free)
    gauge = "the mirror's profile, known from the base calibration"
    if mirror == "known" and rim_circle is not None:
        gauge += f"; the rim seen ({rim_circle[2]:.1f} px) weakly holds where the mirror sits"
    if mirror != "known":
        base = start.conic_part(base)
        base = start.as_asphere(base) if mirror == "asphere" else base
        rows += PROFILE + (ASPHERE if mirror == "asphere" else [])
        if rim_circle is not None and not rim_radius_known:
            # an assumed rim radius would pull the mirror to that size, not only fix its scale
            hold_set.add("mirror.radius_mm")
            gauge = (f"the mirror's vertex radius, held at its start's value (the rim is seen, "
                     f"{rim_circle[2]:.1f} px, but its radius in mm was not given)")
            rim_circle = None
        elif rim_circle is None:
            hold_set.add("mirror.radius_mm")
            gauge = "the mirror's vertex radius, held at its start's value (no rim found in the frames)"
        else:
            gauge = (f"the rim radius {base.mirror.rim_radius_mm:g} mm, imaged on the rim circle found "
                     f"({rim_circle[2]:.1f} px)")
    rows = [r for r in rows if r[0] not in hold_set]
    setup = Setup(base, rows, rim_circle, gauge, hold_set)
    setup.rim_whole = mirror == "known" and rim_circle is not None
    return setup


def refit(setup: Setup, fit: BoardFit, keep: list[int], max_nfev: int = 60,
          x0: np.ndarray | None = None) -> BoardFit:
    """``fit`` refitted on the boards ``keep`` (indices into ``fit.boards``),
    started from its own values (or from ``x0``, in the refit's layout)."""
    t0 = time.perf_counter()
    boards = [fit.boards[i] for i in keep]
    prob = setup.problem(fit.calib, boards)
    start_x = _x0(fit.calib, setup.names, boards)
    if x0 is not None and _valid(prob, x0) and _cost(prob, x0, setup) < _cost(prob, start_x, setup):
        start_x = x0
    res = _solve(prob, start_x, max_nfev=max_nfev, f_scale=setup.f_scale_px)
    return _result(setup, prob, res, t0)


def _valid(prob: _Problem, x: np.ndarray) -> bool:
    try:
        prob.calib(x).with_values({}, validate=True)
    except CalibrationError:
        return False
    return True


def _cost(prob: _Problem, x: np.ndarray, setup: Setup) -> float:
    f = prob(x)
    rob = prob.robust_rows()
    return float(solver.soft_l1(f[rob], setup.f_scale_px)[0].sum() + np.sum(f[~rob] ** 2))


def removal_steps(setup: Setup, fit: BoardFit) -> list[np.ndarray]:
    """For each board, the Gauss-Newton start of the fit without it: the
    full fit's solution with that board's rows and pose removed, moved by
    one step of the reduced normal equations (the full gradient is zero, so
    the reduced one is minus the board's own).  Each is in :func:`refit`'s
    layout for the other boards."""
    prob = setup.problem(fit.calib, fit.boards)
    x = _x0(fit.calib, setup.names, fit.boards)
    f = prob(x)
    J = prob.jacobian(x)
    w = np.ones_like(f)
    rob = prob.robust_rows()
    w[rob] = solver.soft_l1(f[rob], setup.f_scale_px)[1]
    n_opt, out, row = prob.n_opt, [], 0
    for i, n in enumerate(prob.sizes):
        rows = np.zeros(f.size, bool)
        rows[row:row + 2 * n] = True
        row += 2 * n
        cols = np.ones(x.size, bool)
        cols[n_opt + 6 * i: n_opt + 6 * i + 6] = False
        Jk, Ji = J[~rows][:, cols], J[rows][:, cols]
        A = Jk.T @ (w[~rows][:, None] * Jk)
        g = Ji.T @ (w[rows] * f[rows])
        try:
            step = np.linalg.solve(A + 1e-3 * np.diag(np.diag(A)), g)
        except np.linalg.LinAlgError:
            step = np.zeros(cols.sum())
        out.append(x[cols] + step)
    return out


def _result(setup: Setup, prob: _Problem, res, t0: float) -> BoardFit:
    calib = prob.calib(res.x).with_values({}, validate=True)
    r = prob.corner_residuals(res.x)
    boards = []
    row = 0
    for b, (R, t), n in zip(prob.boards, prob.poses(res.x), prob.sizes):
        boards.append(Board(b.file, b.corners_px, b.board_mm, R, t.copy(), r[row:row + n]))
        row += n
    e = np.hypot(r[:, 0], r[:, 1])
    table = _table(prob, res, setup.rows)
    notes = []
    held = [p["name"] for p in table if p["held"]]
    if held:
        notes.append("held by their priors (the boards do not pin them down): " + ", ".join(held))
    if setup.hold:
        notes.append("held at the base's values: " + ", ".join(sorted(setup.hold)))
    return BoardFit(calib, boards, table, float(e.mean()), float(np.sqrt(np.mean(r * r) * 2)),
                    float(np.median(e)), setup.gauge, notes, time.perf_counter() - t0)


def fit_pose(calib: calib_mod.Calibration, corners_px: np.ndarray, board_mm: np.ndarray,
             f_scale_px: float = F_SCALE_PX) -> Board | None:
    """One board's pose with the model held (the leave-one-out check): the
    labelling and start from :func:`start.initial_pose`, then least squares."""
    p = start.initial_pose(calib, corners_px, board_mm)
    if p is None:
        return None
    b = Board("<board>", np.asarray(corners_px, float), p.board_mm, p.R, p.t_mm)
    prob = _Problem(calib, [b], [], [], None, True)
    res = _solve(prob, _x0(calib, [], [b]), max_nfev=100, f_scale=f_scale_px)
    R, t = next(prob.poses(res.x))
    return Board(b.file, b.corners_px, b.board_mm, R, t.copy(), prob.corner_residuals(res.x))
