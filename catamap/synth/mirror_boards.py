"""Checkerboards seen through the mirror, with their true poses: the truth
that the board calibration (issue 14) is tested against.

People calibrate such a camera by holding a printed board around the
robot, below and around the mirror, tilted, at various azimuths.  Each
pose is drawn at random within those habits and kept only if every square
of the board is seen in the mirror, inside the image, unhidden by the
posts, the lens or the robot, and not tiny.

Each pixel is rendered from the one tracer: ``mirror_rays_from_pixel``
gives every sub-pixel's mirror hit H and reflected direction D; the ray
H + s D meets the board plane and reads the checker.  What the board does
not cover is the scene renderer's world (carpet, lines, room, robot top,
lens body, posts, the dark mount beyond the rim), shaded once per
calibration by :func:`catamap.synth.render.shading.shade`.  Pixels next to
a board edge are supersampled (jittered N x N); then vignetting, a
Gaussian blur, gamma encoding and sensor noise.

The true corner pixels are the exact inverse of the trace
(:func:`catamap.model.project_scene.pixel_from_scene_point`, Fermat's path
on the mirror).

Board frame (mm) as :class:`catamap.synth.chessboard.BoardSpec`: inner
corner (i, j) at (i s, j s, 0), listed row by row; a board point maps to
the camera frame by p = R [X, Y, 0] + t.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.project_scene import pixel_from_scene_point
from catamap.synth.chessboard import BoardError, BoardSpec
from catamap.synth.field import load_field
from catamap.synth.render.colour import GAMMA
from catamap.synth.render.labels import BODY, LENS, MOUNT, POST
from catamap.synth.render.shading import shade
from catamap.synth.render.world import World
from catamap.synth.scene import SceneError, load_scene
from catamap.util.fileio import read_tagged_json, write_png, write_text_atomic

# How people hold the board: its centre this far from the mirror axis
# (horizontal, mm), tilted this much away from facing the mirror (deg).
AXIS_DISTANCE_MM = (150.0, 600.0)
TILT_RANGE_DEG = (0.0, 40.0)
MIN_AXIS_CLEARANCE_MM = 80.0  # no board point nearer the axis: the posts and the camera are there
MIN_GROUND_CLEARANCE_MM = 10.0
MIN_SPACING_PX = 4.0  # adjacent corners nearer than this: the board is too small to calibrate from
BORDER_PX = 3.0
OCCLUDER_MARGIN_PX = 2  # squares this near a post, the lens or the robot's edge are refused
MAX_ATTEMPTS = 400  # random poses tried per kept board

MIRROR_REFLECTANCE = 0.9  # as the scene renderer's mirror
BOARD_LIGHT = (0.55, 0.85)  # linear irradiance on the board, drawn per board
BACK_REFLECTANCE = 0.45  # the unprinted back of the board
EXPOSURE = 1.0


@dataclass
class MirrorView:
    """What every pixel sees without a board, for one calibration.

    Attributes
    ----------
    calib : Calibration
    status : (H, W) uint8, 0 where the pixel's ray reflects on the mirror
    hit, direction : (H, W, 3) float64, mirror hit point (mm) and reflected unit direction, camera frame
    background : (H, W) float64, linear grey radiance of the scene (mirror reflectance included)
    hidden_beyond : (H, W) float64, distance along the reflected ray (mm) past which a board is hidden
        (0: posts, lens, mount; the robot top's distance; inf: nothing hides it)
    """

    calib: calib_mod.Calibration
    status: np.ndarray
    hit: np.ndarray
    direction: np.ndarray
    background: np.ndarray
    hidden_beyond: np.ndarray


def _grey(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB (..., 3) -> linear luminance (...), Rec. 709 weights."""
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def _scene_background(calib: calib_mod.Calibration, scene: str, U, V, st, H, D):
    """Linear grey background and hiding distance per pixel from the scene
    renderer's world (2 x 2 samples for the grey); a smooth noise and no
    occluders when the calibration does not fit the scene's robot."""
    Hh, Ww = U.shape
    try:
        sc = load_scene(scene)
        world = World(calib, sc, load_field(sc.field))
    except SceneError:
        rng = np.random.default_rng(7)
        bg = cv2.GaussianBlur(rng.random((Hh, Ww)), (0, 0), 12.0)
        bg = 0.08 + 0.25 * (bg - bg.min()) / max(np.ptp(bg), 1e-9)
        hidden = np.where(st == 0, np.inf, 0.0)
        return np.where(st == 0, MIRROR_REFLECTANCE * bg, 0.01), hidden
    grey = np.zeros(U.size)
    for du, dv in ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)):
        rgb, _, _ = shade(world, U.ravel() + du, V.ravel() + dv)
        grey += 0.25 * _grey(rgb)
    _, lab, _ = shade(world, U.ravel(), V.ravel(), want_rgb=False)
    lab = lab.reshape(Hh, Ww)
    hidden = np.full((Hh, Ww), np.inf)
    hidden[np.isin(lab, (MOUNT, POST, LENS))] = 0.0
    # the robot's top: the plane y = top_y of the camera frame, square to the mirror axis
    body = lab == BODY
    with np.errstate(divide="ignore", invalid="ignore"):
        hidden[body] = np.where(D[body, 1] < 0, (world.top_y - H[body, 1]) / D[body, 1], 0.0)
    return grey.reshape(Hh, Ww), hidden


def mirror_view(calib: calib_mod.Calibration, scene: str = "reference") -> MirrorView:
    """Trace every pixel centre once and shade the scene behind the boards.

    Parameters
    ----------
    calib : Calibration
    scene : str
        The scene preset or file whose world shows where no board is.

    Returns
    -------
    MirrorView
    """
    W, H = calib.image_size
    V, U = np.mgrid[0:H, 0:W].astype(np.float64)
    st, hit, d = trace.mirror_rays_from_pixel(calib, U, V)
    bg, hidden = _scene_background(calib, scene, U, V, st, hit, d)
    # a hidden pixel hides its neighbours' squares too (the samples are not one point)
    k = 2 * OCCLUDER_MARGIN_PX + 1
    hidden = -cv2.dilate(-np.minimum(hidden, 1e9).astype(np.float32), np.ones((k, k), np.uint8)).astype(np.float64)
    return MirrorView(calib, st, hit, d, bg, hidden)


def pixel_from_scene_points(view: MirrorView, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels that see camera-frame points in the mirror, and how far along the reflected ray.

    The exact inverse of the trace (:func:`catamap.model.project_scene.pixel_from_scene_point`).

    Parameters
    ----------
    view : MirrorView
    X : (n, 3) float64, camera-frame points (mm)

    Returns
    -------
    u, v : (n,) float64, px (NaN where not seen in the mirror or outside the frame)
    dist : (n,) float64, mm from the mirror point to X (NaN where not seen)
    """
    X = np.asarray(X, np.float64).reshape(-1, 3)
    u, v, st, M = pixel_from_scene_point(view.calib, X, return_mirror=True)
    ok = st == 0
    nan = np.full(X.shape[0], np.nan)
    return np.where(ok, u, nan), np.where(ok, v, nan), np.where(ok, np.linalg.norm(X - M, axis=1), nan)


def _rotation(axis, angle) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about the unit ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _square_grid(spec: BoardSpec) -> np.ndarray:
    """Board points every half square over the squares' area, edges included: (n, 3) mm."""
    s = spec.square_mm
    xs = np.arange(-2, 2 * spec.cols + 1) * 0.5 * s
    ys = np.arange(-2, 2 * spec.rows + 1) * 0.5 * s
    gx, gy = np.meshgrid(xs, ys)
    return np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]


def _draw_pose(calib: calib_mod.Calibration, spec: BoardSpec, rng: np.random.Generator,
               level: tuple[float, float] = (0.0, 1.0)):
    """One random pose as people hold a board: centre around the robot below
    the mirror, facing the mirror within a tilt, any spin about its normal;
    its height within the ``level`` fraction of the range from the ground to
    the mirror's apex (strata cover the mirror from its centre to its rim)."""
    m = calib.mirror
    mcx, mcz = m.axis_offset_mm
    apex = m.apex_height_mm
    ground_y = apex - calib.ground.mirror_height_mm  # camera frame, on the axis
    rho = rng.uniform(*AXIS_DISTANCE_MM)
    phi = rng.uniform(0.0, 2 * math.pi)
    half = 0.5 * math.hypot((spec.cols + 1) * spec.square_mm, (spec.rows + 1) * spec.square_mm)
    lo, hi = ground_y + 0.5 * half, apex - 0.25 * half  # higher, its top half is above the mirror's horizon
    y = lo + (hi - lo) * rng.uniform(*level)
    C = np.array([mcx + rho * math.cos(phi), y, mcz + rho * math.sin(phi)])
    z = np.array([mcx, apex + 0.5 * m.rim_radius_mm, mcz]) - C  # towards the mirror
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R0 = np.stack([x, np.cross(z, x), z], axis=1)
    psi = rng.uniform(0.0, 2 * math.pi)
    tilt = math.radians(rng.uniform(*TILT_RANGE_DEG))
    R = _rotation(R0 @ [math.cos(psi), math.sin(psi), 0.0], tilt) @ R0 @ _rotation([0, 0, 1],
                                                                                  rng.uniform(0, 2 * math.pi))
    return R, C - R @ spec.centre()


def _pose_problem(view: MirrorView, spec: BoardSpec, R: np.ndarray, t: np.ndarray) -> str | None:
    """Why a pose cannot be used (None: it can): every half-square point of
    the squares must be above the ground, clear of the axis, seen in the
    mirror from the board's front, inside the image and unhidden; adjacent
    corners at least MIN_SPACING_PX apart."""
    calib = view.calib
    mcx, mcz = calib.mirror.axis_offset_mm
    P = _square_grid(spec) @ R.T + t
    if P[:, 1].min() < calib.mirror.apex_height_mm - calib.ground.mirror_height_mm + MIN_GROUND_CLEARANCE_MM:
        return "below the ground"
    if np.hypot(P[:, 0] - mcx, P[:, 2] - mcz).min() < MIN_AXIS_CLEARANCE_MM:
        return "too near the mirror axis"
    outer = P[_outer_index(spec)]
    why = _seen_problem(view, R, outer)  # the squares' corners first: most poses fail there, cheaply
    if why:
        return why
    u, v, _ = pixel_from_scene_points(view, outer[:4])
    side = np.hypot(np.diff(u[[0, 1, 3, 2, 0]]), np.diff(v[[0, 1, 3, 2, 0]]))
    if min(side[0] / (spec.cols + 1), side[1] / (spec.rows + 1)) < 0.5 * MIN_SPACING_PX:
        return "too small in the image"
    why = _seen_problem(view, R, P)
    if why:
        return why
    c = corners_px(view, spec, R, t)
    grid = c.reshape(spec.rows, spec.cols, 2)
    gaps = np.r_[np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel(), np.linalg.norm(np.diff(grid, axis=1),
                                                                                       axis=2).ravel()]
    if not np.all(np.isfinite(gaps)) or gaps.min() < MIN_SPACING_PX:
        return "too small in the image"
    return None


def _outer_index(spec: BoardSpec) -> np.ndarray:
    """Indices in :func:`_square_grid` of the squares' four corners and their centre."""
    nx, ny = 2 * spec.cols + 3, 2 * spec.rows + 3
    return np.array([0, nx - 1, (ny - 1) * nx, ny * nx - 1, (ny // 2) * nx + nx // 2])


def _seen_problem(view: MirrorView, R: np.ndarray, P: np.ndarray) -> str | None:
    """Why camera-frame board points P (n, 3) are not all usable in the image (None: they are)."""
    W, H = view.calib.image_size
    u, v, s = pixel_from_scene_points(view, P)
    if not np.all(np.isfinite(u)):
        return "not all in the mirror"
    if u.min() < BORDER_PX or v.min() < BORDER_PX or u.max() > W - 1 - BORDER_PX or v.max() > H - 1 - BORDER_PX:
        return "not all inside the image"
    iu, iv = np.rint(u).astype(int), np.rint(v).astype(int)
    if np.any(view.hidden_beyond[iv, iu] <= s):
        return "hidden by the posts, the lens or the robot"
    _, D = view.hit[iv, iu], view.direction[iv, iu]
    if np.any(D @ R[:, 2] >= 0):
        return "seen from its back"
    return None


def corners_px(view: MirrorView, spec: BoardSpec, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """True inner-corner pixels of a board at pose (R, t), seen in the mirror.

    Returns
    -------
    (cols * rows, 2) float64, (u, v) px, row by row as ``spec.object_points``; NaN where not seen
    """
    X = spec.object_points() @ np.asarray(R).T + np.asarray(t)
    u, v, _ = pixel_from_scene_points(view, X)
    return np.c_[u, v]


def random_poses(view: MirrorView, spec: BoardSpec, count: int, rng: np.random.Generator,
                 progress: Callable[[str], None] | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` random board poses that every check of :func:`_pose_problem` passes.

    Returns
    -------
    list of (R (3, 3), t (3,) mm)

    Raises
    ------
    BoardError
        No usable pose in MAX_ATTEMPTS tries (the board too big or too small for this camera).
    """
    poses = []
    strata = rng.permutation(count)
    for k in range(count):
        reasons: dict[str, int] = {}
        for attempt in range(MAX_ATTEMPTS):
            # one height stratum per board; the whole range once half the tries failed there
            level = (strata[k] / count, (strata[k] + 1) / count) if attempt < MAX_ATTEMPTS // 2 else (0.0, 1.0)
            R, t = _draw_pose(view.calib, spec, rng, level)
            why = _pose_problem(view, spec, R, t)
            if why is None:
                poses.append((R, t))
                break
            reasons[why] = reasons.get(why, 0) + 1
        else:
            common = max(reasons, key=reasons.get)
            raise BoardError(f"no pose of a {spec.cols}x{spec.rows} board of {spec.square_mm:g} mm squares is "
                             f"seen whole in the mirror of {view.calib.source} after {MAX_ATTEMPTS} tries "
                             f"(mostly: {common}); use another board size")
        if progress:
            progress(f"pose {k + 1}/{count}")
    return poses


def _board_along(spec: BoardSpec, R, t, light, H, D, hidden):
    """Linear radiance reflected rays (n, 3) from mirror hits H meet on the
    board (mirror reflectance included), and whether they meet it at all
    (unhidden, on the paper): (n,) float64, (n,) bool."""
    n = R[:, 2]
    nd = D @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((t - H) @ n) / nd
        P = (H + s[:, None] * D - t) @ R  # board frame: R^T (H + s D - t)
    m = spec.margin
    sq = spec.square_mm
    on = ((s > 0) & (s < hidden) & (P[:, 0] >= -sq - m) & (P[:, 0] < spec.cols * sq + m)
          & (P[:, 1] >= -sq - m) & (P[:, 1] < spec.rows * sq + m))
    refl = np.where(nd < 0, spec.reflectance(P[:, 0], P[:, 1]), BACK_REFLECTANCE)
    return MIRROR_REFLECTANCE * light * refl, on


def _edges(values: np.ndarray) -> np.ndarray:
    """Pixels next to a change of ``values`` (H, W), grown by one pixel: (H, W) bool."""
    change = np.zeros(values.shape, bool)
    dh = values[:, 1:] != values[:, :-1]
    dv = values[1:, :] != values[:-1, :]
    change[:, 1:] |= dh
    change[:, :-1] |= dh
    change[1:, :] |= dv
    change[:-1, :] |= dv
    return cv2.dilate(change.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def render_board(view: MirrorView, spec: BoardSpec, R: np.ndarray, t: np.ndarray, rng: np.random.Generator,
                 supersample: int = 6, blur_px: float = 0.7, noise: float = 2.0) -> np.ndarray:
    """One 8-bit grey image (H, W) of the board at pose (R, t) seen in the mirror.

    Parameters
    ----------
    view : MirrorView
    spec : BoardSpec
    R : (3, 3), t : (3,) mm, the pose (p = R [X, Y, 0] + t, camera frame)
    rng : the generator of the sub-pixel jitter, the light and the noise
    supersample : jittered sub-pixels per axis where a board edge may pass
    blur_px : sigma of the Gaussian lens blur, px (0: none)
    noise : sigma of the additive sensor noise, 8-bit levels

    Returns
    -------
    (H, W) uint8
    """
    calib = view.calib
    Hh, Ww = view.status.shape
    R, t = np.asarray(R, float), np.asarray(t, float)
    light = rng.uniform(*BOARD_LIGHT)
    ok = view.status.ravel() == 0
    hit, dirc = view.hit.reshape(-1, 3), view.direction.reshape(-1, 3)
    hidden = view.hidden_beyond.ravel()
    img = view.background.ravel().copy()
    val, on = _board_along(spec, R, t, light, hit[ok], dirc[ok], hidden[ok])
    img[np.nonzero(ok)[0][on]] = val[on]
    code = np.full(img.size, -1.0)
    code[np.nonzero(ok)[0][on]] = val[on]
    # only pixels next to a change on the board can hold a board edge: supersample those
    ev, eu = np.nonzero(_edges(code.reshape(Hh, Ww)))
    if supersample > 1 and eu.size:
        k = supersample
        a, b = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
        su = eu[:, None] + (a.ravel()[None, :] + rng.random((eu.size, k * k))) / k - 0.5
        sv = ev[:, None] + (b.ravel()[None, :] + rng.random((eu.size, k * k))) / k - 0.5
        st, Hs, Ds = trace.mirror_rays_from_pixel(calib, su.ravel(), sv.ravel())
        pix = np.repeat(ev * Ww + eu, k * k)
        val, on = _board_along(spec, R, t, light, Hs, Ds, hidden[pix])
        sub = np.where(on & (st == 0), val, view.background.ravel()[pix])
        img[ev * Ww + eu] = sub.reshape(-1, k * k).mean(axis=1)
    img = img.reshape(Hh, Ww) * EXPOSURE * _vignetting(calib)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    enc = 255.0 * np.clip(img, 0, 1) ** (1.0 / GAMMA)
    if noise > 0:
        enc = enc + rng.normal(0.0, noise, enc.shape)
    return np.clip(np.rint(enc), 0, 255).astype(np.uint8)


def _vignetting(calib: calib_mod.Calibration) -> np.ndarray:
    """Natural vignetting, cos^4 of each pixel's lens ray from the lens axis: (H, W)."""
    W, H = calib.image_size
    V, U = np.mgrid[0:H, 0:W].astype(np.float64)
    return trace.camera_rays_from_pixel(calib, U, V)[..., 1] ** 4


def _stderr(msg: str) -> None:
    print(f"render-boards: {msg}", file=sys.stderr, flush=True)


def render_set(calib: calib_mod.Calibration, spec: BoardSpec, count: int = 15, seed: int = 0, noise: float = 2.0,
               supersample: int = 6, blur_px: float = 0.7, scene: str = "reference",
               progress: Callable[[str], None] | None = _stderr) -> tuple[list[np.ndarray], dict]:
    """Render ``count`` boards seen through the mirror; return the images and the truth.

    Parameters
    ----------
    calib : Calibration
    spec : BoardSpec
    count : number of images
    seed : the seed of everything random (same seed, same images)
    noise, supersample, blur_px : as :func:`render_board`
    scene : the scene whose world is seen around the boards
    progress : called with one line per step (None: quiet)

    Returns
    -------
    images : list of (H, W) uint8
    truth : dict, the document of truth.json (see :func:`write_set`)
    """
    rng = np.random.default_rng(seed)
    view = mirror_view(calib, scene)
    poses = random_poses(view, spec, count, rng, progress)
    images, entries = [], []
    board_mm = spec.object_points()[:, :2]
    for k, (R, t) in enumerate(poses):
        images.append(render_board(view, spec, R, t, rng, supersample, blur_px, noise))
        entries.append({"file": f"board_{k:02d}.png", "R": R.tolist(), "t_mm": t.tolist(),
                        "corners_px": corners_px(view, spec, R, t).tolist(), "board_mm": board_mm.tolist()})
        if progress:
            progress(f"rendered {k + 1}/{count}")
    truth = {"catamap_mirror_boards": 1, "calibration": calib.to_dict(), "source": calib.source,
             "board": spec.to_dict(),
             "render": {"seed": seed, "noise_levels": noise, "supersample": supersample, "blur_px": blur_px,
                        "scene": scene, "axis_distance_mm": list(AXIS_DISTANCE_MM),
                        "tilt_deg": list(TILT_RANGE_DEG)},
             "images": entries}
    return images, truth


def corners_document(truth: dict) -> dict:
    """The truth's corners in the format of ``ocamcalib/*/corners.json``."""
    b = truth["board"]
    return {"board": {"inner_corners": [b["cols"], b["rows"]], "square_mm": b["square_mm"]},
            "convention": "u = column, v = row, 0-based pixel centres; board_mm = the corner's (X, Y) on the "
                          "board plane",
            "source": f"catamap render-boards of {truth['source']} (true corners)",
            "images": {e["file"]: {"corners_px": e["corners_px"], "board_mm": e["board_mm"]}
                       for e in truth["images"]}}


def write_set(folder: str | Path, images: list[np.ndarray], truth: dict) -> list[Path]:
    """Write board_NN.png, truth.json and corners.json (each atomically)."""
    folder = Path(folder)
    written = []
    for img, e in zip(images, truth["images"]):
        write_png(folder / e["file"], img)
        written.append(folder / e["file"])
    for name, doc in (("truth.json", truth), ("corners.json", corners_document(truth))):
        write_text_atomic(folder / name, json.dumps(doc, indent=1) + "\n")
        written.append(folder / name)
    return written


def load_truth(path: str | Path) -> dict:
    """Read a truth.json written by :func:`write_set`."""
    return read_tagged_json(path, "catamap_mirror_boards", "render-boards")
