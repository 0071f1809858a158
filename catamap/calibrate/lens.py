"""Lens calibration from chessboard images: htf, the principal point (the
CCD offset dx, dz) and the radial correction C(theta), in catamap's own lens
model (MODEL.md steps 1-3), with OpenCV's model fitted beside it.

Method
------
1. Detection: ``cv2.findChessboardCorners`` (``findChessboardCornersSB`` as a
   fallback) gives the COLS x ROWS inner corners; ``cv2.cornerSubPix`` with a
   window scaled to the corner spacing refines them.  Images are rejected with
   a reason: no board found, blurred (OpenCV's edge-width estimate above a
   limit), too few usable corners, or inconsistent with the other boards after
   the fit.
2. Initialisation: OpenCV's ``calibrateCamera`` (k1, k2, p1, p2, k3) on the same
   corners gives fx, (cx, cy) and every board's pose; they are converted to
   catamap's camera frame (x_cv = X, y_cv = -Z, z_cv = Y, with u mirrored
   first for flip_horizontal cameras): htf = fx su, dx = (cx - (W-1)/2) su,
   dz = ((H-1)/2 - cy) sv, k = 0.
3. Fit: robust non-linear least squares (``scipy.optimize.least_squares``,
   trf, soft_l1 loss with a 0.5 px scale) of the reprojection residuals
   ``pixel_from_camera_point(calib(p), R_b P + t_b) - detected`` over htf, dx,
   dz, the free k's and each board's rotation vector and translation.  The
   projection is catamap.trace's: nothing of the lens is re-implemented here.
   The Jacobian is by central differences: one calibration per intrinsic
   parameter and one projection per pose component (all boards at once, as
   each board's residuals depend only on its own pose).
4. Degeneracies: k0 (a cone: the axis pixel would see a ring) and k1 (to first
   order a change of htf: tan(theta + k1 theta) ~ (1 + k1) tan(theta)) are
   fixed at 0 by default.  The report gives, from the Jacobian at the
   solution, how strongly each would correlate with htf and how much the
   htf uncertainty would grow if it were freed.
5. Uncertainties: covariance s^2 (J^T J)^-1 at the solution with
   s^2 = sum r^2 / (m - n); the band of C(theta) is g^T Cov_k g with
   g = (1, theta, theta^2, theta^3) restricted to the free k's.

RMS reprojection error is sqrt(mean(du^2 + dv^2)) over corners, the
definition OpenCV's calibrateCamera returns.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from catamap.model import lens as lens_mod
from catamap.model import project, trace
from catamap.model.geometry import Geometry
from catamap.synth.chessboard import BoardSpec
from catamap.util.fileio import InputError, read_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")

# OpenCV's camera frame from catamap's: x_cv = X, y_cv = -Z, z_cv = Y.
M_CV_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

MAX_EDGE_WIDTH_PX = 5.0   # OpenCV's sharpness estimate above this: blurred
MIN_CORNER_FRACTION = 0.5  # fewer usable corners than this fraction: rejected
OUTLIER_IMAGE_FACTOR = 4.0  # per-image RMS above this x the median (and 1 px): rejected
F_SCALE_PX = 0.5           # soft_l1 scale: residuals below behave as least squares

PARAM_UNITS = {"htf": "mm", "dx": "mm", "dz": "mm", "k0": "rad", "k1": "", "k2": "1/rad", "k3": "1/rad^2"}


class LensCalError(ValueError):
    """Lens calibration cannot proceed; the message says why."""


# ---------------------------------------------------------------------------
# Images and detection
# ---------------------------------------------------------------------------

def image_paths(args: list[str]) -> list[Path]:
    """Files named, and image files inside folders named (sorted)."""
    if not args:
        raise InputError("no images given: expected image files or a folder of images")
    out: list[Path] = []
    for a in args:
        p = Path(a)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES and q.is_file())
            if not found:
                raise InputError(f"{p}: folder holds no images (expected {', '.join(IMAGE_SUFFIXES)})")
            out += found
        elif p.exists():
            out.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    return out


@dataclass
class Detection:
    """One image's corners (pixels, (cols * rows, 2), NaN rows unusable) or
    the reason it was rejected."""

    path: Path
    corners: np.ndarray | None
    reason: str = ""
    edge_width_px: float = math.nan

    @property
    def ok(self) -> bool:
        return self.corners is not None


def _find(gray, size):
    import cv2

    # the fast check turns a failure from ~1 s into ~0.1 s on 640 x 480
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    ok, c = cv2.findChessboardCorners(gray, size, flags=flags)
    if ok:
        return c.reshape(-1, 2)
    ok, c = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    return c.reshape(-1, 2) if ok else None


def detect_corners(gray: np.ndarray, spec: BoardSpec, path: Path | str = "<image>",
                   max_edge_px: float = MAX_EDGE_WIDTH_PX) -> Detection:
    """Inner corners of one grey image, refined to sub-pixel precision."""
    import cv2

    path = Path(path)
    size = (spec.cols, spec.rows)
    c = _find(gray, size)
    if c is None:
        lap = float(cv2.Laplacian(gray, cv2.CV_64F).var())
        hint = f" (the image looks blurred: Laplacian variance {lap:.1f})" if lap < 5.0 else ""
        return Detection(path, None, f"no {spec.cols}x{spec.rows} board found{hint}")
    sharp = cv2.estimateChessboardSharpness(gray, size, c.reshape(-1, 1, 2).astype(np.float32))
    edge = float(sharp[0][0])
    if edge > max_edge_px:
        return Detection(path, None, f"blurred (edge width {edge:.1f} px > {max_edge_px:g} px)", edge)
    grid = c.reshape(spec.rows, spec.cols, 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
    # a window of ~half the square: the four edges through the corner, no more
    win = int(np.clip(round(0.25 * spacing), 2, 10))
    ref = cv2.cornerSubPix(gray, c.reshape(-1, 1, 2).astype(np.float32).copy(), (win, win), (-1, -1),
                           (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)).reshape(-1, 2)
    ref = ref.astype(np.float64)
    H, W = gray.shape
    moved = np.linalg.norm(ref - c, axis=1)
    bad = ((moved > 2.0) | (ref[:, 0] < win) | (ref[:, 1] < win)
           | (ref[:, 0] > W - 1 - win) | (ref[:, 1] > H - 1 - win))
    ref[bad] = np.nan
    n_ok = int((~bad).sum())
    if n_ok < max(6, MIN_CORNER_FRACTION * spec.n_corners):
        return Detection(path, None, f"too few corners ({n_ok} of {spec.n_corners} usable: "
                                     f"at the image border or not refined)", edge)
    return Detection(path, ref, "", edge)


def _size_hint(paths: list[Path], spec: BoardSpec) -> str:
    """When no image holds the board: which other size is there, if any."""
    import cv2

    c, r = spec.cols, spec.rows
    cands = [(r, c), (c + 1, r + 1), (c - 1, r - 1), (c + 1, r), (c - 1, r), (c, r + 1), (c, r - 1),
             (r + 1, c + 1), (r - 1, c - 1)]
    cands = [s for s in dict.fromkeys(cands) if min(s) >= 3 and s != (c, r)]
    for p in paths[:2]:
        try:
            gray = read_image(p, grey=True)
        except InputError:
            continue
        for s in cands:
            ok, _ = cv2.findChessboardCorners(gray, s, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                              | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
            if ok:
                return (f"; {p.name} holds a {s[0]}x{s[1]} board (inner corners): "
                        f"the --board size {c}x{r} does not match")
    return ""


def detect_images(paths: list[Path], spec: BoardSpec, image_size: tuple[int, int],
                  max_edge_px: float = MAX_EDGE_WIDTH_PX) -> list[Detection]:
    """Detect every image; unreadable files and wrong sizes raise InputError."""
    grays = [(p, read_image(p, expected_size=image_size, grey=True)) for p in paths]
    return [detect_corners(g, spec, p, max_edge_px) for p, g in grays]


# ---------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------

def _rotations(rvecs: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rvecs).as_matrix()


class _Problem:
    """Residuals and Jacobian of the reprojection in catamap's lens model."""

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

    def correction_sigma(self, theta):
        """1-sigma uncertainty of C(theta) (radians) from the fit."""
        th = np.asarray(theta, float)
        if not self.k_free:
            return np.zeros_like(th)
        G = np.stack([th ** i for i in self.k_free], axis=-1)
        return np.sqrt(np.einsum("...i,ij,...j->...", G, self.cov_k, G))


def _cv_u(u, calib):
    """Column as OpenCV should see it: mirrored for flip_horizontal cameras,
    so that OpenCV's (proper, right-handed) frame is x_cv = X."""
    W = calib.image_size[0]
    return (W - 1) - u if calib.camera.flip_horizontal else u


def opencv_calibrate(calib, spec: BoardSpec, corner_sets: list[np.ndarray]) -> dict:
    """OpenCV's calibrateCamera (k1, k2, p1, p2, k3) on the same corners.

    Returns K, dist, per-board R/t (OpenCV frame), its RMS (our definition,
    recomputed with projectPoints), fx and fy in mm (times the pixel pitch)."""
    import cv2

    W, H = calib.image_size
    obj_all = spec.object_points().astype(np.float32)
    objs, imgs = [], []
    for c in corner_sets:
        ok = np.all(np.isfinite(c), axis=1)
        uv = np.c_[_cv_u(c[ok, 0], calib), c[ok, 1]].astype(np.float32)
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


def mirror_field(calib, step: int = 2):
    """Pixels (u, v) inside the image that see the mirror (inside the rim's
    image, catamap.analysis.rim_in_image), on a grid of ``step`` px."""
    import cv2

    from catamap.maps.analysis import rim_in_image

    W, H = calib.image_size
    rim = rim_in_image(calib)
    mask = np.zeros((H, W), np.uint8)
    poly = np.round(np.c_[rim["u"], rim["v"]] * 16).astype(np.int32)
    cv2.fillPoly(mask, [poly], 1, lineType=cv2.LINE_8, shift=4)
    vv, uu = np.nonzero(mask[::step, ::step])
    return uu * step, vv * step


def theta_range_of_mirror(calib) -> float:
    """Largest sensor-side angle theta (radians) over the image pixels that
    see the mirror: the range of C(theta) the mirror uses (the image
    corners' when the rim encloses no pixel of the frame)."""
    u, v = mirror_field(calib)
    if u.size == 0:  # no mirror in the frame (a bare camera): the whole image
        W, H = calib.image_size
        u, v = np.array([0, W - 1, 0, W - 1]), np.array([0, 0, H - 1, H - 1])
    d = trace.camera_rays_from_pixel(calib, u, v)
    th_out = float(np.arccos(np.clip(d[:, 1], -1, 1)).max())
    k0, k1, k2, k3 = calib.lens.radial_correction
    return float(lens_mod.theta_in_from_out(th_out, k0, k1, k2, k3))


class _SingleThreadBLAS:
    """Run OpenBLAS and numba single-threaded for the fit's small problems.

    On a loaded machine OpenBLAS's thread pool thrashes: one SVD of the
    1300 x 95 Jacobian was measured at 1 to 4 s with its default threads and
    10 ms with one.  Linux only (the loaded libraries are found in
    /proc/self/maps); elsewhere, and if anything fails, a no-op."""

    NAMES = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
             "openblas_set_num_threads64_", "openblas_set_num_threads")

    def __enter__(self):
        import ctypes

        import numba

        # the same for numba's pool: the fit projects ~1000 points per call
        self.numba_threads = numba.get_num_threads()
        numba.set_num_threads(1)
        self.restore = []
        try:
            with open("/proc/self/maps") as fh:
                libs = sorted({ln.split()[-1] for ln in fh if "openblas" in ln and ln.rstrip().endswith(".so")})
        except OSError:
            return self
        for path in libs:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            # numpy and scipy each bundle their own OpenBLAS
            for name in self.NAMES:
                setter = getattr(lib, name, None)
                getter = getattr(lib, name.replace("set_", "get_"), None)
                if setter is None or getter is None:
                    continue
                try:
                    n = int(getter())
                    setter(1)
                    self.restore.append((setter, n))
                except Exception:  # noqa: BLE001 - a foreign library: never fail the fit
                    pass
                break
        return self

    def __exit__(self, *exc):
        import numba

        numba.set_num_threads(self.numba_threads)
        for setter, n in self.restore:
            try:
                setter(n)
            except Exception:  # noqa: BLE001
                pass
        return False


def calibrate_lens(base, spec: BoardSpec, detections: list[Detection], free_k=(2, 3),
                   f_scale_px: float = F_SCALE_PX, min_boards: int = 3) -> LensFit:
    """Fit htf, (dx, dz), the free k's and every board's pose.

    Parameters
    ----------
    base : Calibration
        Supplies the pixel pitch, image size, flip, sensor rotation and the
        mirror (for the angle range the mirror uses); its lens is replaced.
    free_k : indices of the radial coefficients to fit (the others fixed at 0).
    """
    t_start = time.perf_counter()
    free_k = sorted(set(int(i) for i in free_k))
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
    timing = {}
    iteration = 0
    while True:
        iteration += 1
        dets = [detections[i] for i in used]
        t0 = time.perf_counter()
        cv_res = opencv_calibrate(base, spec, [d.corners for d in dets])
        timing["opencv_s"] = time.perf_counter() - t0
        with _SingleThreadBLAS():
            fit = _fit(base, spec, dets, cv_res, free_k, f_scale_px)
        per = fit["per_image_rms"]
        med = float(np.median(per))
        bad = [j for j, r in enumerate(per) if r > max(1.0, OUTLIER_IMAGE_FACTOR * med)]
        if not bad or iteration > 1 or len(used) - len(bad) < min_boards:
            break
        for j in bad:
            rejected.append((detections[used[j]].path.name,
                             f"inconsistent with the other boards (RMS {per[j]:.2f} px after the fit, "
                             f"median {med:.2f} px)"))
        used = [u for j, u in enumerate(used) if j not in bad]
    timing.update(fit["timing"])
    timing["total_s"] = time.perf_counter() - t_start
    per_image = []
    res = fit["residuals"]
    for j, i in enumerate(used):
        e = np.hypot(*res[fit["obs_board"] == j].T)
        per_image.append({"file": detections[i].path.name, "corners": int(e.size),
                          "rms_px": float(np.sqrt(np.mean(e ** 2))), "max_px": float(e.max()),
                          "edge_width_px": detections[i].edge_width_px})
    calib = fit["calib"]
    return LensFit(calib=calib, names=fit["names"], values=fit["values"], sigma=fit["sigma"],
                   fixed={f"k{i}": 0.0 for i in range(4) if i not in free_k}, fixed_notes=notes,
                   degeneracy=fit["degeneracy"], rms_px=fit["rms_px"], detections=detections, used=used,
                   rejected=rejected, per_image=per_image, residuals=res, observations=fit["uv"],
                   obs_board=fit["obs_board"], poses=fit["poses"], cov_k=fit["cov_k"], k_free=free_k,
                   opencv=cv_res, theta_max_rad=theta_range_of_mirror(calib), timing=timing)


def _fit(base, spec, dets, cv_res, free_k, f_scale_px):
    from scipy.optimize import least_squares

    W, H = base.image_size
    su, sv = base.camera.pixel_pitch_mm
    obj_all = spec.object_points()
    uv, obj, board = [], [], []
    for b, d in enumerate(dets):
        ok = np.all(np.isfinite(d.corners), axis=1)
        uv.append(d.corners[ok])
        obj.append(obj_all[ok])
        board.append(np.full(int(ok.sum()), b))
    uv, obj, board = np.concatenate(uv), np.concatenate(obj), np.concatenate(board)
    names = ["htf", "dx", "dz"] + [f"k{i}" for i in free_k]
    prob = _Problem(base, names, [0.0] * 4, uv, obj, board, len(dets))
    K = cv_res["K"]
    intr0 = [0.5 * (K[0, 0] * su + K[1, 1] * sv), (K[0, 2] - (W - 1) / 2) * su, ((H - 1) / 2 - K[1, 2]) * sv]
    intr0 += [0.0] * len(free_k)
    from scipy.spatial.transform import Rotation

    Rcv = Rotation.from_rotvec(np.array(cv_res["rvecs"])).as_matrix()
    R0 = np.einsum("ji,njk->nik", M_CV_FROM_CAM, Rcv)            # M^T R_cv
    t0 = np.array(cv_res["tvecs"]) @ M_CV_FROM_CAM               # M^T t_cv
    x0 = np.r_[intr0, Rotation.from_matrix(R0).as_rotvec().ravel(), t0.ravel()]
    lo = np.full(x0.size, -np.inf)
    hi = np.full(x0.size, np.inf)
    lo[0], hi[0] = 0.3 * x0[0], 3.0 * x0[0]
    lo[1:3], hi[1:3] = -19.0, 19.0
    lo[3:len(names)], hi[3:len(names)] = -1.0, 1.0
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    t_fit = time.perf_counter()
    sol = least_squares(prob.residuals, x0, jac=prob.jacobian, bounds=(lo, hi), method="trf",
                        loss="soft_l1", f_scale=f_scale_px, x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-10, max_nfev=200)
    t_fit = time.perf_counter() - t_fit
    x = sol.x
    intr, rv, tt = prob.split(x)
    geom = prob.calib(intr)
    calib = geom.calib
    r = prob.residuals(x, geom)
    res = r.reshape(-1, 2)
    J = prob.jacobian(x)
    m, n = J.shape
    s2 = float(r @ r) / max(m - n, 1)
    cov = s2 * np.linalg.pinv(J.T @ J)
    sig = np.sqrt(np.diag(cov))
    values = {nm: float(v) for nm, v in zip(names, intr)}
    sigma = {nm: float(s) for nm, s in zip(names, sig[:len(names)])}
    ki = [names.index(f"k{i}") for i in free_k]
    cov_k = cov[np.ix_(ki, ki)]
    # how a fixed k would trade against htf if it were freed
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
    poses = [(R, t) for R, t in zip(_rotations(rv), tt)]
    per = [float(np.sqrt(np.mean((res[board == b] ** 2).sum(1)))) for b in range(len(dets))]
    return {"calib": calib, "names": names, "values": values, "sigma": sigma, "cov_k": cov_k,
            "degeneracy": degeneracy, "rms_px": float(np.sqrt(np.mean((res ** 2).sum(1)))),
            "residuals": res, "uv": uv, "obs_board": board, "poses": poses, "per_image_rms": per,
            "timing": {"fit_s": t_fit, "nfev": int(sol.nfev), "njev": int(sol.njev or 0),
                       "projections": prob.n_calls, "calibration_builds_s": prob.t_calib,
                       "status": int(sol.status), "message": sol.message}}


# ---------------------------------------------------------------------------
# Against the renderer's truth
# ---------------------------------------------------------------------------

def compare_with_truth(fit: LensFit, truth: dict) -> dict:
    """Errors of a fit against a truth.json (catamap.chessboard): focal
    length, principal point, C(theta) over the mirror's angles, the ray
    angle over the mirror's pixels, and the detector's corner error."""
    from catamap.model.calibration import from_dict

    true = from_dict(truth["calibration"], "truth.json")
    fitted = fit.calib
    f_true, f_fit = true.camera.focal_mm, fitted.camera.focal_mm
    theta_max = theta_range_of_mirror(true)
    th = np.linspace(0.0, theta_max, 400)
    dC = lens_mod.correction_rad(th, fitted.lens.radial_correction) - lens_mod.correction_rad(
        th, true.lens.radial_correction)
    u, v = mirror_field(true, step=4)
    d_true = trace.camera_rays_from_pixel(true, u, v)
    d_fit = trace.camera_rays_from_pixel(fitted, u, v)
    ang = np.arccos(np.clip(np.sum(d_true * d_fit, axis=1), -1, 1))
    su, sv = true.camera.pixel_pitch_mm
    ddx = (fitted.camera.ccd_offset_mm[0] - true.camera.ccd_offset_mm[0]) / su
    ddz = (fitted.camera.ccd_offset_mm[1] - true.camera.ccd_offset_mm[1]) / sv
    # detector error: detected corners against the true corner pixels
    by_name = {b["file"]: np.asarray(b["corners_px"]) for b in truth["boards"]}
    det_err = []
    for i in fit.used:
        d = fit.detections[i]
        tc = by_name.get(d.path.name)
        if tc is None:
            continue
        ok = np.all(np.isfinite(d.corners), axis=1)
        dist = np.linalg.norm(d.corners[ok][:, None, :] - tc[None], axis=2)
        det_err.append(dist.min(axis=1))
    det_err = np.concatenate(det_err) if det_err else np.array([np.nan])
    sig_C = fit.correction_sigma(th)
    return {"focal_true_mm": f_true, "focal_fit_mm": f_fit, "focal_error_pct": 100 * (f_fit - f_true) / f_true,
            "focal_opencv_mm": fit.opencv["fx_mm"],
            "focal_opencv_error_pct": 100 * (fit.opencv["fx_mm"] - f_true) / f_true,
            "principal_point_error_px": (float(ddx), float(ddz)),
            "theta_max_rad": theta_max, "C_max_abs_error_rad": float(np.abs(dC).max()),
            "C_true_at_theta_max_rad": float(lens_mod.correction_rad(theta_max, true.lens.radial_correction)),
            "C_sigma_max_rad": float(sig_C.max()),
            "C_error_over_sigma_max": float(np.max(np.abs(dC[1:]) / np.maximum(sig_C[1:], 1e-300))),
            "ray_angle_error_max_rad": float(ang.max()), "ray_angle_error_rms_rad": float(np.sqrt(np.mean(ang ** 2))),
            "k_true": list(true.lens.radial_correction), "k_fit": list(fitted.lens.radial_correction),
            "rms_px": fit.rms_px, "rms_opencv_px": fit.opencv["rms_px"],
            "detector_rms_px": float(np.sqrt(np.mean(det_err ** 2))), "detector_max_px": float(det_err.max())}


# ---------------------------------------------------------------------------
# Report: text for the terminal, pictures and a self-contained HTML page
# ---------------------------------------------------------------------------

REFERENCE_LENSES = {"4 mm lens (MODEL.md)": (0.0, 0.0, 0.001, 0.0045), "6 mm lens (MODEL.md)": (0.0, 0.0, 0.0002, 0.00075)}


def corner_thetas(fit: LensFit) -> np.ndarray:
    """Sensor-side angle theta (radians) of every fitted corner's pixel."""
    d = trace.camera_rays_from_pixel(fit.calib, fit.observations[:, 0], fit.observations[:, 1])
    th_out = np.arccos(np.clip(d[:, 1], -1, 1))
    k0, k1, k2, k3 = fit.calib.lens.radial_correction
    return np.array([lens_mod.theta_in_from_out(t, k0, k1, k2, k3) for t in th_out])


def coverage(fit: LensFit, radius_px: float = 40.0) -> dict:
    """How much of the mirror's field the corners cover: the fraction of the
    mirror's pixels within ``radius_px`` of a corner, and the corners' largest
    angle against the mirror's."""
    from scipy.spatial import cKDTree

    u, v = mirror_field(fit.calib, step=4)
    tree = cKDTree(fit.observations)
    dist, _ = tree.query(np.c_[u, v], distance_upper_bound=radius_px)
    th = corner_thetas(fit)
    return {"fraction_within": float(np.isfinite(dist).mean()), "radius_px": radius_px,
            "corner_theta_max_rad": float(th.max()), "mirror_theta_max_rad": fit.theta_max_rad}


def summary_text(fit: LensFit, truth_cmp: dict | None = None) -> str:
    """What ``catamap lens`` prints."""
    v, s = fit.values, fit.sigma
    su, sv = fit.calib.camera.pixel_pitch_mm
    W, H = fit.calib.image_size
    cu = (W - 1) / 2 + v["dx"] / su * (1 if not fit.calib.camera.flip_horizontal else -1)
    cv_ = (H - 1) / 2 - v["dz"] / sv
    cov = coverage(fit)
    lines = [f"boards: {len(fit.used)} used of {len(fit.detections)} images, {fit.residuals.shape[0]} corners"]
    for name, reason in fit.rejected:
        lines.append(f"  rejected {name}: {reason}")
    lines += ["", "                      catamap lens model        OpenCV calibrateCamera",
              f"  RMS reprojection    {fit.rms_px:8.4f} px               {fit.opencv['rms_px']:8.4f} px",
              f"  focal length        {v['htf']:8.4f} mm (htf)         {fit.opencv['fx_mm']:8.4f} mm (fx * su),"
              f" fy * sv {fit.opencv['fy_mm']:.4f} mm",
              f"  principal point     ({cu:.2f}, {cv_:.2f}) px        ({_cv_u(fit.opencv['cx_px'], fit.calib):.2f}, "
              f"{fit.opencv['cy_px']:.2f}) px",
              f"  distortion          k = {', '.join(f'{k:.3g}' for k in fit.calib.lens.radial_correction)}"
              f"       k1 k2 p1 p2 k3 = {', '.join(f'{k:.3g}' for k in fit.opencv['dist'][:5])}",
              "", "fitted parameters (1 sigma from the Jacobian at the solution):"]
    for n in fit.names:
        lines.append(f"  {n:<4} = {v[n]: .6g} +- {s[n]:.2g} {PARAM_UNITS[n]}")
    for note in fit.fixed_notes:
        lines.append(f"  note: {note}")
    for k, d in fit.degeneracy.items():
        lines.append(f"  if {k} were freed: correlation with htf {d['corr_with_htf']:+.6f}, sigma(htf) "
                     f"{d['sigma_htf_mm']:.2g} -> {d['sigma_htf_if_free_mm']:.2g} mm")
    if len(fit.k_free) > 1:
        sd = np.sqrt(np.diag(fit.cov_k))
        corr = fit.cov_k / np.outer(sd, sd)
        pairs = [f"k{a}-k{b} {corr[i, j]:+.3f}" for i, a in enumerate(fit.k_free)
                 for j, b in enumerate(fit.k_free) if j > i]
        lines.append("  correlation of the fitted coefficients: " + ", ".join(pairs)
                     + " (C(theta) itself is known better than each coefficient)")
    th = fit.theta_max_rad
    lines += ["", f"C(theta) over the mirror's angles (0 to {math.degrees(th):.2f} deg): "
                  f"C(theta_max) = {lens_mod.correction_rad(th, fit.calib.lens.radial_correction):.3g} "
                  f"+- {float(fit.correction_sigma(th)):.2g} rad",
              f"coverage: corners reach theta = {math.degrees(cov['corner_theta_max_rad']):.2f} deg; "
              f"{100 * cov['fraction_within']:.1f} % of the mirror's pixels lie within {cov['radius_px']:.0f} px "
              f"of a corner",
              f"fit: {fit.timing['nfev']} evaluations, {fit.timing['fit_s']:.2f} s, of which building "
              f"calibrations {fit.timing['calibration_builds_s']:.2f} s"]
    if truth_cmp:
        t = truth_cmp
        lines += ["", "against the renderer's truth:",
                  f"  focal length       {t['focal_fit_mm']:.4f} mm vs {t['focal_true_mm']:.4f} mm: "
                  f"{t['focal_error_pct']:+.3f} %  (OpenCV {t['focal_opencv_error_pct']:+.3f} %)",
                  f"  C(theta)           max |error| {t['C_max_abs_error_rad']:.2e} rad over 0 to "
                  f"{math.degrees(t['theta_max_rad']):.2f} deg (C itself reaches {t['C_true_at_theta_max_rad']:.2e})",
                  f"  principal point    error ({t['principal_point_error_px'][0]:+.3f}, "
                  f"{t['principal_point_error_px'][1]:+.3f}) px",
                  f"  ray direction      max {t['ray_angle_error_max_rad']:.2e} rad, rms "
                  f"{t['ray_angle_error_rms_rad']:.2e} rad over the mirror's pixels",
                  f"  detector           corner error rms {t['detector_rms_px']:.4f} px, max {t['detector_max_px']:.3f} px",
                  f"  k true             {', '.join(f'{k:.4g}' for k in t['k_true'])}",
                  f"  k fitted           {', '.join(f'{k:.4g}' for k in t['k_fit'])}"]
    return "\n".join(lines)


def _nice_ticks(lo, hi, n=6):
    span = hi - lo
    if span <= 0:
        return np.array([lo])
    step = 10 ** math.floor(math.log10(span / n))
    for m in (1, 2, 2.5, 5, 10):
        if span / (m * step) <= n:
            step *= m
            break
    return np.arange(math.ceil(lo / step) * step, hi + 0.5 * step, step)


def plot_png(series, xlabel, ylabel, title, xlim=None, ylim=None, bands=(), vlines=(), size=(720, 420),
             xfmt="{:g}", yfmt="{:g}"):
    """A line plot drawn with OpenCV, RGB uint8 (H, W, 3).

    series: (x, y, (r, g, b), label); bands: (x, y_lo, y_hi, (r, g, b), label);
    vlines: (x, (r, g, b), label)."""
    import cv2

    Wp, Hp = size
    img = np.full((Hp, Wp, 3), 255, np.uint8)
    L, R, T, B = 78, 18, 34, 50
    xs = np.concatenate([np.asarray(s[0], float) for s in series] + [np.asarray(b[0], float) for b in bands])
    ys = np.concatenate([np.asarray(s[1], float) for s in series]
                        + [np.r_[np.asarray(b[1], float), np.asarray(b[2], float)] for b in bands])
    xlim = xlim or (float(np.nanmin(xs)), float(np.nanmax(xs)))
    if ylim is None:
        lo, hi = float(np.nanmin(ys)), float(np.nanmax(ys))
        pad = 0.06 * (hi - lo or 1.0)
        ylim = (lo - pad, hi + pad)

    def px(x, y):
        X = L + (np.asarray(x, float) - xlim[0]) / (xlim[1] - xlim[0]) * (Wp - L - R)
        Y = Hp - B - (np.asarray(y, float) - ylim[0]) / (ylim[1] - ylim[0]) * (Hp - T - B)
        return np.c_[X, Y]

    font = cv2.FONT_HERSHEY_SIMPLEX
    for tx in _nice_ticks(*xlim):
        (x0, _), = px([tx], [ylim[0]])
        cv2.line(img, (int(x0), T), (int(x0), Hp - B), (232, 232, 232), 1)
        lab = xfmt.format(tx)
        cv2.putText(img, lab, (int(x0) - 4 * len(lab), Hp - B + 16), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    for ty in _nice_ticks(*ylim):
        (_, y0), = px([xlim[0]], [ty])
        cv2.line(img, (L, int(y0)), (Wp - R, int(y0)), (232, 232, 232), 1)
        lab = yfmt.format(ty)
        cv2.putText(img, lab, (L - 8 - 7 * len(lab), int(y0) + 4), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, (L, T), (Wp - R, Hp - B), (90, 90, 90), 1)
    over = img.copy()
    for x, ylo, yhi, col, _ in bands:
        poly = np.r_[px(x, ylo), px(x, yhi)[::-1]]
        cv2.fillPoly(over, [np.round(poly * 16).astype(np.int32)], col, cv2.LINE_AA, shift=4)
    img = cv2.addWeighted(over, 0.35, img, 0.65, 0)
    for x, col, _ in vlines:
        (x0, _), = px([x], [ylim[0]])
        cv2.line(img, (int(x0), T), (int(x0), Hp - B), col, 1, cv2.LINE_AA)
    for x, y, col, _ in series:
        pts = px(x, y)
        ok = np.all(np.isfinite(pts), axis=1)
        cv2.polylines(img, [np.round(pts[ok] * 16).astype(np.int32)], False, col, 2, cv2.LINE_AA, shift=4)
    cv2.putText(img, title, (L, 22), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (L + (Wp - L - R) // 2 - 4 * len(xlabel), Hp - 12), font, 0.45, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, ylabel, (6, T - 8), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    # legend
    items = [(s[2], s[3]) for s in series if s[3]] + [(b[3], b[4]) for b in bands if b[4]] + \
            [(v[1], v[2]) for v in vlines if v[2]]
    for i, (col, lab) in enumerate(items):
        y0 = T + 16 + 16 * i
        cv2.line(img, (L + 12, y0 - 4), (L + 34, y0 - 4), col, 3)
        cv2.putText(img, lab, (L + 40, y0), font, 0.4, (20, 20, 20), 1, cv2.LINE_AA)
    return img


def _board_colour(j, n):
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((j / max(n, 1)) % 1.0, 0.85, 1.0)
    return int(255 * r), int(255 * g), int(255 * b)


def coverage_png(fit: LensFit) -> np.ndarray:
    """The image frame with every fitted corner (one colour per board), the
    mirror rim's image and the field it encloses, RGB uint8 (H, W, 3)."""
    import cv2

    from catamap.maps.analysis import rim_in_image

    W, H = fit.calib.image_size
    img = np.full((H, W, 3), 40, np.uint8)
    u, v = mirror_field(fit.calib, step=1)
    img[v, u] = (70, 70, 90)
    rim = rim_in_image(fit.calib)
    poly = np.round(np.c_[rim["u"], rim["v"]] * 16).astype(np.int32)
    cv2.polylines(img, [poly], True, (255, 220, 0), 1, cv2.LINE_AA, shift=4)
    n = len(fit.used)
    for j in range(n):
        col = _board_colour(j, n)
        for p in fit.observations[fit.obs_board == j]:
            cv2.circle(img, (int(round(p[0] * 16)), int(round(p[1] * 16))), 3 * 16, col, -1, cv2.LINE_AA, shift=4)
    cv2.putText(img, "corners (one colour per board); rim of the mirror in yellow, its field shaded",
                (8, H - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (230, 230, 230), 1, cv2.LINE_AA)
    return img


def residuals_png(fit: LensFit, scale: float = 200.0) -> np.ndarray:
    """Reprojection residual vectors, magnified ``scale`` times, RGB."""
    import cv2

    W, H = fit.calib.image_size
    img = np.full((H, W, 3), 255, np.uint8)
    n = len(fit.used)
    for j in range(n):
        col = _board_colour(j, n)
        sel = fit.obs_board == j
        for p, r in zip(fit.observations[sel], fit.residuals[sel]):
            a = (int(round(p[0])), int(round(p[1])))
            b = (int(round(p[0] + scale * r[0])), int(round(p[1] + scale * r[1])))
            cv2.line(img, a, b, col, 1, cv2.LINE_AA)
            cv2.circle(img, a, 1, (0, 0, 0), -1)
    cv2.putText(img, f"reprojection residuals x {scale:g} (model - detected)", (8, H - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def correction_png(fit: LensFit, truth_k=None) -> np.ndarray:
    """C(theta) fitted with its 2-sigma band over the mirror's angles, beside
    the reference lenses (and the truth when known), RGB."""
    th_max = fit.theta_max_rad
    th = np.linspace(0.0, th_max * 1.08, 300)
    deg = np.degrees(th)
    k = fit.calib.lens.radial_correction
    c = lens_mod.correction_rad(th, k) * 1e3
    sg = fit.correction_sigma(th) * 1e3
    series = [(deg, c, (200, 30, 30), "fitted C(theta)")]
    cols = [(120, 120, 120), (60, 140, 60)]
    for (name, kk), col in zip(REFERENCE_LENSES.items(), cols):
        series.append((deg, lens_mod.correction_rad(th, kk) * 1e3, col, name))
    if truth_k is not None:
        series.append((deg, lens_mod.correction_rad(th, truth_k) * 1e3, (30, 30, 200), "truth"))
    bands = [(deg, c - 2 * sg, c + 2 * sg, (230, 120, 120), "fit +- 2 sigma")]
    vlines = [(math.degrees(th_max), (255, 160, 0), "largest angle the mirror uses")]
    return plot_png(series, "theta (degrees from the lens axis)", "C (mrad)",
                    "radial correction C(theta) = k0 + k1 theta + k2 theta^2 + k3 theta^3",
                    bands=bands, vlines=vlines)


def _png_b64(img: np.ndarray) -> str:
    import base64

    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return base64.b64encode(buf.tobytes()).decode("ascii")


def report_html(fit: LensFit, truth_cmp: dict | None = None, truth_k=None, title: str = "catamap lens calibration") -> str:
    """A self-contained HTML report (PNG pictures embedded)."""
    import html

    esc = html.escape
    text = summary_text(fit, truth_cmp)
    rows = "".join(
        f"<tr><td>{esc(p['file'])}</td><td>{p['corners']}</td><td>{p['rms_px']:.4f}</td><td>{p['max_px']:.4f}</td>"
        f"<td>{p['edge_width_px']:.2f}</td></tr>" for p in fit.per_image)
    rej = "".join(f"<tr><td>{esc(n)}</td><td>{esc(r)}</td></tr>" for n, r in fit.rejected) or \
        "<tr><td colspan=2>none</td></tr>"
    prm = "".join(f"<tr><td>{n}</td><td>{fit.values[n]:.7g}</td><td>{fit.sigma[n]:.2g}</td><td>{PARAM_UNITS[n]}</td></tr>"
                  for n in fit.names)
    prm += "".join(f"<tr><td>{n}</td><td>0 (fixed)</td><td>-</td><td>{PARAM_UNITS[n]}</td></tr>" for n in fit.fixed)
    notes = "".join(f"<li>{esc(n)}</li>" for n in fit.fixed_notes)
    notes += "".join(f"<li>if {k} were freed: correlation with htf {d['corr_with_htf']:+.6f}; sigma(htf) would go from "
                     f"{d['sigma_htf_mm']:.2g} to {d['sigma_htf_if_free_mm']:.2g} mm; sigma({k}) {d['sigma_if_free']:.2g}</li>"
                     for k, d in fit.degeneracy.items())
    imgs = [("Coverage of the field of view", coverage_png(fit)),
            ("Radial correction over the angles the mirror uses", correction_png(fit, truth_k)),
            ("Residuals", residuals_png(fit))]
    figs = "".join(f"<h2>{esc(t)}</h2><img alt='{esc(t)}' src='data:image/png;base64,{_png_b64(im)}'>" for t, im in imgs)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>body{{font-family:sans-serif;max-width:980px;margin:1em auto;color:#222}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}}
td:first-child{{text-align:left}}pre{{background:#f4f4f4;padding:8px;overflow-x:auto}}img{{max-width:100%}}</style>
</head><body><h1>{esc(title)}</h1>
<p>Calibration base: {esc(str(fit.calib.source))}. Lens model of catamap (MODEL.md steps 1-3), fitted by robust
least squares; OpenCV's calibrateCamera (k1, k2, p1, p2, k3) on the same corners beside it.</p>
<pre>{esc(text)}</pre>
<h2>Parameters</h2><table><tr><th>parameter</th><th>value</th><th>1 sigma</th><th>unit</th></tr>{prm}</table>
<ul>{notes}</ul>
<h2>Per image</h2><table><tr><th>file</th><th>corners</th><th>RMS (px)</th><th>max (px)</th>
<th>edge width (px)</th></tr>{rows}</table>
<h2>Rejected images</h2><table><tr><th>file</th><th>reason</th></tr>{rej}</table>
{figs}
</body></html>
"""
