"""Lens calibration from chessboard corners: htf, the principal point (the
CCD offset dx, dz) and the radial correction C(theta), in catamap's own lens
model (MODEL.md steps 1-3), with OpenCV's model fitted beside it.

Method
------
1. Initialisation: OpenCV's ``calibrateCamera`` (k1, k2, p1, p2, k3) on the
   corners gives fx, (cx, cy) and every board's pose; they are converted to
   catamap's camera frame (x_cv = X, y_cv = -Z, z_cv = Y, with u mirrored
   first for flip_horizontal cameras): htf = fx su, dx = (cx - (W-1)/2) su,
   dz = ((H-1)/2 - cy) sv, k = 0.
2. Fit: robust non-linear least squares (``scipy.optimize.least_squares``,
   trf, soft_l1 loss with a 0.5 px scale) of the reprojection residuals
   ``pixel_from_camera_point(calib(p), R_b P + t_b) - detected`` over htf, dx,
   dz, the free k's and each board's rotation vector and translation.  The
   projection is catamap.model.trace's: nothing of the lens is
   re-implemented here.  The Jacobian is by central differences: one
   calibration per intrinsic parameter and one projection per pose
   component (all boards at once, as each board's residuals depend only on
   its own pose).  Boards inconsistent with the others after the fit are
   rejected and the fit run once more.
3. Degeneracies: k0 (a cone: the axis pixel would see a ring) and k1 (to first
   order a change of htf: tan(theta + k1 theta) ~ (1 + k1) tan(theta)) are
   fixed at 0 by default.  The report gives, from the Jacobian at the
   solution, how strongly each would correlate with htf and how much the
   htf uncertainty would grow if it were freed.
4. Uncertainties: covariance s^2 (J^T J)^-1 at the solution with
   s^2 = sum r^2 / (m - n); the band of C(theta) is g^T Cov_k g with
   g = (1, theta, theta^2, theta^3) restricted to the free k's.

RMS reprojection error is sqrt(mean(du^2 + dv^2)) over corners, the
definition OpenCV's calibrateCamera returns.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from catamap.calibrate.lens.detect import Detection
from catamap.calibrate.lens.mirror_angles import theta_range_of_mirror
from catamap.model import project
from catamap.model.calibration import Calibration
from catamap.model.geometry import Geometry
from catamap.synth.chessboard import BoardSpec
from catamap.util.jit import threads_for

# OpenCV's camera frame from catamap's: x_cv = X, y_cv = -Z, z_cv = Y.
M_CV_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

OUTLIER_IMAGE_FACTOR = 4.0  # per-image RMS above this x the median (and 1 px): rejected
F_SCALE_PX = 0.5           # soft_l1 scale: residuals below behave as least squares

PARAM_UNITS = {"htf": "mm", "dx": "mm", "dz": "mm", "k0": "rad", "k1": "", "k2": "1/rad", "k3": "1/rad^2"}


class LensCalError(ValueError):
    """Lens calibration cannot proceed; the message says why."""


def _rotations(rvecs: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rvecs).as_matrix()


class _ReprojectionProblem:
    """Residuals and Jacobian of the reprojection in catamap's lens model:
    x = [free intrinsics (names), per board rotation vector (B, 3), per board
    translation (B, 3) mm]."""

    def __init__(self, base, names, fixed_k, obs_uv, obs_obj, obs_board, n_boards):
        self.base, self.names, self.fixed_k = base, list(names), list(fixed_k)
        self.uv, self.obj, self.board, self.B = obs_uv, obs_obj, obs_board, n_boards
        self.ni = len(self.names)
        self.n_calls = 0
        self.t_calib = 0.0

    def calib(self, intr):
        t0 = time.perf_counter()
        val = dict(zip(self.names, intr))
        k = [val.get(f"k{i}", self.fixed_k[i]) for i in range(4)]
        c = self.base.with_values({"camera.focal_mm": float(val["htf"]),
                                   "camera.ccd_offset_mm": [float(val["dx"]), float(val["dz"])],
                                   "lens.radial_correction": [float(x) for x in k]})
        # the packed geometry with the exact lens formula: no cache key to
        # dump and no lens polynomial to fit for a calibration used once
        g = Geometry(c, exact_lens=True)
        self.t_calib += time.perf_counter() - t0
        return g

    def split(self, x):
        intr = x[:self.ni]
        rv = x[self.ni:self.ni + 3 * self.B].reshape(self.B, 3)
        tt = x[self.ni + 3 * self.B:].reshape(self.B, 3)
        return intr, rv, tt

    def points(self, rv, tt):
        R = _rotations(rv)
        return np.einsum("nij,nj->ni", R[self.board], self.obj) + tt[self.board]

    def project(self, calib, rv, tt):
        self.n_calls += 1
        u, v = project.pixel_from_camera_point(calib, self.points(rv, tt))
        return np.c_[u, v]

    def residuals(self, x, calib=None):
        intr, rv, tt = self.split(x)
        calib = calib or self.calib(intr)
        return (self.project(calib, rv, tt) - self.uv).ravel()

    def intr_steps(self, intr):
        return np.array([1e-5 * abs(v) if n == "htf" else (1e-5 if n in ("dx", "dz") else 1e-6)
                         for n, v in zip(self.names, intr)])

    def jacobian(self, x):
        intr, rv, tt = self.split(x)
        M = self.uv.shape[0]
        J = np.zeros((2 * M, x.size))
        for i, h in enumerate(self.intr_steps(intr)):
            a, b = intr.copy(), intr.copy()
            a[i] += h
            b[i] -= h
            J[:, i] = (self.project(self.calib(a), rv, tt) - self.project(self.calib(b), rv, tt)).ravel() / (2 * h)
        calib = self.calib(intr)
        rows = np.repeat(np.arange(M), 2) * 2 + np.tile([0, 1], M)
        brow = np.repeat(self.board, 2)
        for comp in range(6):
            h = 1e-6 if comp < 3 else 1e-5
            ra, rb, ta, tb = rv.copy(), rv.copy(), tt.copy(), tt.copy()
            if comp < 3:
                ra[:, comp] += h
                rb[:, comp] -= h
                col0 = self.ni + comp
            else:
                ta[:, comp - 3] += h
                tb[:, comp - 3] -= h
                col0 = self.ni + 3 * self.B + comp - 3
            d = (self.project(calib, ra, ta) - self.project(calib, rb, tb)).ravel() / (2 * h)
            J[rows, col0 + 3 * brow] = d[rows]
        return J

    def k_column(self, x, i, h=1e-6):
        """d residuals / d k_i at x (for the degeneracy report of fixed k's)."""
        intr, rv, tt = self.split(x)
        val = dict(zip(self.names, intr))
        out = []
        for s in (h, -h):
            k = [val.get(f"k{j}", self.fixed_k[j]) for j in range(4)]
            k[i] += s
            c = self.base.with_values({"camera.focal_mm": float(val["htf"]),
                                       "camera.ccd_offset_mm": [float(val["dx"]), float(val["dz"])],
                                       "lens.radial_correction": k})
            out.append(self.project(Geometry(c, exact_lens=True), rv, tt).ravel())
        return (out[0] - out[1]) / (2 * h)



@dataclass
class LensFit:
    """The result of :func:`calibrate_lens`."""

    calib: object                       # the base calibration with the fitted lens
    names: list[str]                    # free intrinsic parameters
    values: dict[str, float]
    sigma: dict[str, float]
    fixed: dict[str, float]             # fixed lens coefficients and why
    fixed_notes: list[str]
    degeneracy: dict[str, dict]         # per fixed k: corr with htf, sigma(htf) if freed
    rms_px: float
    detections: list[Detection]
    used: list[int]                     # indices into detections of the boards fitted
    rejected: list[tuple[str, str]]     # (file name, reason)
    per_image: list[dict]               # file, corners, rms_px, max_px, edge_width_px
    residuals: np.ndarray               # (M, 2) px
    observations: np.ndarray            # (M, 2) px
    obs_board: np.ndarray               # (M,) index into used
    poses: list[tuple[np.ndarray, np.ndarray]]
    cov_k: np.ndarray                   # covariance of the free k's (in k order)
    k_free: list[int]
    opencv: dict
    theta_max_rad: float
    timing: dict = field(default_factory=dict)

    def correction_sigma(self, theta: ArrayLike) -> np.ndarray:
        """1-sigma uncertainty of C(theta) (radians) from the fit."""
        th = np.asarray(theta, float)
        if not self.k_free:
            return np.zeros_like(th)
        G = np.stack([th ** i for i in self.k_free], axis=-1)
        return np.sqrt(np.einsum("...i,ij,...j->...", G, self.cov_k, G))


def opencv_column(u: ArrayLike, calib: Calibration) -> np.ndarray:
    """Column u (px, any shape) as OpenCV should see it: mirrored for
    flip_horizontal cameras, so that OpenCV's (proper, right-handed) frame
    is x_cv = X."""
    W = calib.image_size[0]
    return (W - 1) - u if calib.camera.flip_horizontal else u


def opencv_calibrate(calib: Calibration, spec: BoardSpec, corner_sets: list[np.ndarray]) -> dict:
    """OpenCV's calibrateCamera (k1, k2, p1, p2, k3) on the same corners.

    Returns K, dist, per-board R/t (OpenCV frame), its RMS (our definition,
    recomputed with projectPoints), fx and fy in mm (times the pixel pitch).
    ``corner_sets``: per board (cols * rows, 2) px, NaN rows unusable."""
    W, H = calib.image_size
    obj_all = spec.object_points().astype(np.float32)
    objs, imgs = [], []
    for c in corner_sets:
        ok = np.all(np.isfinite(c), axis=1)
        uv = np.c_[opencv_column(c[ok, 0], calib), c[ok, 1]].astype(np.float32)
        objs.append(obj_all[ok].reshape(-1, 1, 3))
        imgs.append(uv.reshape(-1, 1, 2))
    try:
        rms_cv, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, (W, H), None, None)
    except cv2.error as exc:
        raise LensCalError(f"OpenCV's calibrateCamera failed on the detected corners ({exc.msg.strip()})") from None
    sq = []
    for o, im, r, t in zip(objs, imgs, rvecs, tvecs):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        sq.append(((p.reshape(-1, 2) - im.reshape(-1, 2)) ** 2).sum(1))
    sq = np.concatenate(sq)
    su, sv = calib.camera.pixel_pitch_mm
    return {"K": K, "dist": dist.ravel(), "rvecs": [r.ravel() for r in rvecs], "tvecs": [t.ravel() for t in tvecs],
            "rms_px": float(np.sqrt(sq.mean())), "rms_opencv_returned": float(rms_cv),
            "fx_mm": float(K[0, 0] * su), "fy_mm": float(K[1, 1] * sv),
            "cx_px": float(K[0, 2]), "cy_px": float(K[1, 2])}



def _check_boards(spec: BoardSpec, detections: list[Detection], free_k: list, min_boards: int) -> tuple:
    """(rejected (name, reason), indices of the usable detections); raises
    LensCalError when the fit cannot proceed."""
    if any(i not in range(4) for i in free_k):
        raise LensCalError(f"radial terms: expected indices 0 to 3, got {free_k}")
    rejected = [(d.path.name, d.reason) for d in detections if not d.ok]
    used = [i for i, d in enumerate(detections) if d.ok]
    if not detections:
        raise LensCalError("no images")
    if not used:
        raise LensCalError(f"no {spec.cols}x{spec.rows} board found in any of the {len(detections)} images "
                           f"(first: {detections[0].path.name}: {detections[0].reason})")
    if len(used) < min_boards:
        raise LensCalError(f"only {len(used)} usable board image(s) of {len(detections)}; at least {min_boards} "
                           f"are needed (rejected: " + "; ".join(f"{n}: {r}" for n, r in rejected) + ")")
    return rejected, used


def _fixed_notes(base: Calibration, free_k: list) -> list[str]:
    """Why each fixed coefficient is fixed, and which of the base's it replaces."""
    notes = []
    if 0 not in free_k:
        notes.append("k0 fixed at 0: a constant term is a cone, the lens axis would image as a ring, "
                     "which no real lens does")
    if 1 not in free_k:
        notes.append("k1 fixed at 0: tan(theta + k1 theta) = (1 + k1) tan(theta) to first order, so k1 is "
                     "a change of focal length; htf carries it")
    for i in range(4):
        if i not in free_k and base.lens.radial_correction[i] != 0:
            notes.append(f"k{i} of {base.source} ({base.lens.radial_correction[i]:g}) replaced by 0")
    return notes


def _fit_rejecting_outliers(base, spec, detections, used, rejected, free_k, f_scale_px, min_boards, timing):
    """Fit; reject the boards far off the others once and fit again.
    Returns (fit dict, OpenCV's result, the used indices)."""
    iteration = 0
    while True:
        iteration += 1
        dets = [detections[i] for i in used]
        t0 = time.perf_counter()
        cv_res = opencv_calibrate(base, spec, [d.corners for d in dets])
        timing["opencv_s"] = time.perf_counter() - t0
        with threads_for(0):   # the fit's problems are small: one thread
            fit = _fit(base, spec, dets, cv_res, free_k, f_scale_px)
        per = fit["per_image_rms"]
        med = float(np.median(per))
        bad = [j for j, r in enumerate(per) if r > max(1.0, OUTLIER_IMAGE_FACTOR * med)]
        if not bad or iteration > 1 or len(used) - len(bad) < min_boards:
            return fit, cv_res, used
        for j in bad:
            rejected.append((detections[used[j]].path.name,
                             f"inconsistent with the other boards (RMS {per[j]:.2f} px after the fit, "
                             f"median {med:.2f} px)"))
        used = [u for j, u in enumerate(used) if j not in bad]


def _per_image(fit: dict, detections: list[Detection], used: list) -> list[dict]:
    per_image = []
    res = fit["residuals"]
    for j, i in enumerate(used):
        e = np.hypot(*res[fit["obs_board"] == j].T)
        per_image.append({"file": detections[i].path.name, "corners": int(e.size),
                          "rms_px": float(np.sqrt(np.mean(e ** 2))), "max_px": float(e.max()),
                          "edge_width_px": detections[i].edge_width_px})
    return per_image


def calibrate_lens(base: Calibration, spec: BoardSpec, detections: list[Detection], free_k: tuple = (2, 3),
                   f_scale_px: float = F_SCALE_PX, min_boards: int = 3) -> LensFit:
    """Fit htf, (dx, dz), the free k's and every board's pose.

    Parameters
    ----------
    base : Calibration
        Supplies the pixel pitch, image size, flip, sensor rotation and the
        mirror (for the angle range the mirror uses); its lens is replaced.
    spec : BoardSpec
        The board's inner corners and square size.
    detections : list of Detection
        One per image; rejected ones are reported.
    free_k : indices of the radial coefficients to fit (the others fixed at 0).
    f_scale_px : the soft_l1 loss's scale, px.
    min_boards : fewer usable boards raise LensCalError.

    Returns
    -------
    LensFit
    """
    t_start = time.perf_counter()
    free_k = sorted(set(int(i) for i in free_k))
    rejected, used = _check_boards(spec, detections, free_k, min_boards)
    notes = _fixed_notes(base, free_k)
    timing = {}
    fit, cv_res, used = _fit_rejecting_outliers(base, spec, detections, used, rejected, free_k, f_scale_px,
                                                min_boards, timing)
    timing.update(fit["timing"])
    timing["total_s"] = time.perf_counter() - t_start
    per_image = _per_image(fit, detections, used)
    calib = fit["calib"]
    return LensFit(calib=calib, names=fit["names"], values=fit["values"], sigma=fit["sigma"],
                   fixed={f"k{i}": 0.0 for i in range(4) if i not in free_k}, fixed_notes=notes,
                   degeneracy=fit["degeneracy"], rms_px=fit["rms_px"], detections=detections, used=used,
                   rejected=rejected, per_image=per_image, residuals=fit["residuals"], observations=fit["uv"],
                   obs_board=fit["obs_board"], poses=fit["poses"], cov_k=fit["cov_k"], k_free=free_k,
                   opencv=cv_res, theta_max_rad=theta_range_of_mirror(calib), timing=timing)


def _stack_corners(spec: BoardSpec, dets: list[Detection]) -> tuple:
    """The usable corners of all boards: (M, 2) px, (M, 3) board points mm, (M,) board index."""
    obj_all = spec.object_points()
    uv, obj, board = [], [], []
    for b, d in enumerate(dets):
        ok = np.all(np.isfinite(d.corners), axis=1)
        uv.append(d.corners[ok])
        obj.append(obj_all[ok])
        board.append(np.full(int(ok.sum()), b))
    return np.concatenate(uv), np.concatenate(obj), np.concatenate(board)


def _start_from_opencv(base: Calibration, cv_res: dict, n_names: int, n_free_k: int) -> tuple:
    """The fit's start x0 from OpenCV's intrinsics and poses, and its bounds (lo, hi)."""
    W, H = base.image_size
    su, sv = base.camera.pixel_pitch_mm
    K = cv_res["K"]
    intr0 = [0.5 * (K[0, 0] * su + K[1, 1] * sv), (K[0, 2] - (W - 1) / 2) * su, ((H - 1) / 2 - K[1, 2]) * sv]
    intr0 += [0.0] * n_free_k
    Rcv = Rotation.from_rotvec(np.array(cv_res["rvecs"])).as_matrix()
    R0 = np.einsum("ji,njk->nik", M_CV_FROM_CAM, Rcv)            # M^T R_cv
    t0 = np.array(cv_res["tvecs"]) @ M_CV_FROM_CAM               # M^T t_cv
    x0 = np.r_[intr0, Rotation.from_matrix(R0).as_rotvec().ravel(), t0.ravel()]
    lo = np.full(x0.size, -np.inf)
    hi = np.full(x0.size, np.inf)
    lo[0], hi[0] = 0.3 * x0[0], 3.0 * x0[0]
    lo[1:3], hi[1:3] = -19.0, 19.0
    lo[3:n_names], hi[3:n_names] = -1.0, 1.0
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    return x0, lo, hi


def _degeneracy(prob: _ReprojectionProblem, x, J, s2: float, sig, free_k: list) -> dict:
    """How each fixed k would trade against htf if it were freed."""
    degeneracy = {}
    for i in range(4):
        if i in free_k:
            continue
        col = prob.k_column(x, i)
        Ja = np.c_[J, col]
        cova = s2 * np.linalg.pinv(Ja.T @ Ja)
        sa = np.sqrt(np.diag(cova))
        degeneracy[f"k{i}"] = {"corr_with_htf": float(cova[0, -1] / (sa[0] * sa[-1])),
                               "sigma_if_free": float(sa[-1]),
                               "sigma_htf_if_free_mm": float(sa[0]), "sigma_htf_mm": float(sig[0])}
    return degeneracy


def _fit(base, spec, dets, cv_res, free_k, f_scale_px) -> dict:
    uv, obj, board = _stack_corners(spec, dets)
    names = ["htf", "dx", "dz"] + [f"k{i}" for i in free_k]
    prob = _ReprojectionProblem(base, names, [0.0] * 4, uv, obj, board, len(dets))
    x0, lo, hi = _start_from_opencv(base, cv_res, len(names), len(free_k))
    t_fit = time.perf_counter()
    sol = least_squares(prob.residuals, x0, jac=prob.jacobian, bounds=(lo, hi), method="trf",
                        loss="soft_l1", f_scale=f_scale_px, x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-10, max_nfev=200)
    t_fit = time.perf_counter() - t_fit
    x = sol.x
    intr, rv, tt = prob.split(x)
    geom = prob.calib(intr)
    r = prob.residuals(x, geom)
    res = r.reshape(-1, 2)
    J = prob.jacobian(x)
    m, n = J.shape
    s2 = float(r @ r) / max(m - n, 1)
    cov = s2 * np.linalg.pinv(J.T @ J)
    sig = np.sqrt(np.diag(cov))
    ki = [names.index(f"k{i}") for i in free_k]
    per = [float(np.sqrt(np.mean((res[board == b] ** 2).sum(1)))) for b in range(len(dets))]
    return {"calib": geom.calib, "names": names, "values": {nm: float(v) for nm, v in zip(names, intr)},
            "sigma": {nm: float(s) for nm, s in zip(names, sig[:len(names)])}, "cov_k": cov[np.ix_(ki, ki)],
            "degeneracy": _degeneracy(prob, x, J, s2, sig, free_k),
            "rms_px": float(np.sqrt(np.mean((res ** 2).sum(1)))),
            "residuals": res, "uv": uv, "obs_board": board, "poses": [(R, t) for R, t in zip(_rotations(rv), tt)],
            "per_image_rms": per,
            "timing": {"fit_s": t_fit, "nfev": int(sol.nfev), "njev": int(sol.njev or 0),
                       "projections": prob.n_calls, "calibration_builds_s": prob.t_calib,
                       "status": int(sol.status), "message": sol.message}}
