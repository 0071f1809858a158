"""Chessboards seen through the bare lens (the mirror removed): the truth
that lens calibration is tested against.

The camera looks up along +Y; a printed chessboard with a white margin sits
70 to 100 mm above the lens, tilted, at poses that together cover the field
of view.  Each pixel is rendered by supersampling: the ray of every
sub-pixel (:func:`catamap.trace.camera_rays_from_pixel`, the one lens model)
is intersected with the board plane and reads the checker's reflectance;
then vignetting (cos^4 of the ray's angle), a Gaussian lens blur and sensor
noise are applied.  The true inner-corner pixels come from
:func:`catamap.model.project.pixel_from_camera_point`.

Board frame (mm): inner corner (i, j) at (i s, j s, 0), i < cols, j < rows,
listed row by row (index j * cols + i), as OpenCV lists object points.  The
checker squares span [-s, cols s] x [-s, rows s]; the paper adds the margin.
A camera point is X = R @ P_board + t.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.util.fileio import read_tagged_json, write_png, write_text_atomic

# Reflectances (0..1) and the level that white paper reaches at the centre.
PAPER_WHITE = 0.92
INK_BLACK = 0.06
BACKGROUND = 0.30
FULL_SCALE = 235.0  # 8-bit level of reflectance 1 on the axis

DISTANCE_RANGE_MM = (70.0, 100.0)
TILT_RANGE_DEG = (10.0, 35.0)


class BoardError(ValueError):
    """A board specification that cannot be used."""


@dataclass(frozen=True)
class BoardSpec:
    """A printed chessboard.  ``cols`` x ``rows`` counts inner corners."""

    cols: int
    rows: int
    square_mm: float
    margin_mm: float | None = None  # white paper around the squares (default: one square)

    @property
    def margin(self) -> float:
        """The white margin round the squares (mm): one square unless given."""
        return self.square_mm if self.margin_mm is None else self.margin_mm

    @property
    def n_corners(self) -> int:
        """Inner corners of the board."""
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, (cols * rows, 3) mm, row by row."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        return np.c_[i.ravel() * self.square_mm, j.ravel() * self.square_mm, np.zeros(i.size)]

    def centre(self) -> np.ndarray:
        """(3,) the middle of the inner corners, board frame (mm)."""
        return np.array([(self.cols - 1) * self.square_mm / 2, (self.rows - 1) * self.square_mm / 2, 0.0])

    def reflectance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance at board-frame points (mm); background off the paper."""
        s, m = self.square_mm, self.margin
        ix = np.floor(x / s)
        iy = np.floor(y / s)
        in_sq = (x >= -s) & (x < self.cols * s) & (y >= -s) & (y < self.rows * s)
        on_paper = (x >= -s - m) & (x < self.cols * s + m) & (y >= -s - m) & (y < self.rows * s + m)
        black = ((ix + iy) % 2 == 0) & in_sq  # the square at (-1, -1) is black
        out = np.where(on_paper, PAPER_WHITE, BACKGROUND)
        return np.where(black, INK_BLACK, out)

    def to_dict(self) -> dict:
        """The spec as written in truth.json."""
        return {"cols": self.cols, "rows": self.rows, "square_mm": self.square_mm, "margin_mm": self.margin}


def parse_board(text: str) -> tuple[int, int]:
    """'8x5' -> (8, 5): inner corners per row and per column."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", str(text))
    if not m:
        raise BoardError(f"--board: expected COLSxROWS inner corners such as 8x5, got {text!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 3 or rows < 3:
        raise BoardError(f"--board: expected at least 3 x 3 inner corners, got {text!r}")
    return cols, rows


def builtin_or_load(name: str) -> calib_mod.Calibration:
    """A calibration file, or ``reference`` (the reference robot) or ``6mm``
    (the reference with the chapter's 6 mm lens: htf 6.77 mm, C(theta) =
    0.0002 theta^2 + 0.00075 theta^3)."""
    if name == "reference":
        return calib_mod.reference()
    if name == "6mm":
        return six_mm()
    return calib_mod.load(name)


def six_mm() -> calib_mod.Calibration:
    """The reference robot with the 6 mm lens of MODEL.md."""
    c = calib_mod.reference().with_values({"camera.focal_mm": 6.77,
                                           "lens.radial_correction": [0.0, 0.0, 0.0002, 0.00075]})
    return dataclasses.replace(c, source="<reference robot, 6 mm lens>")


def corners_px(calib: calib_mod.Calibration, spec: BoardSpec, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """True inner-corner pixels (cols * rows, 2) of a board at pose (R, t)."""
    X = spec.object_points() @ np.asarray(R).T + np.asarray(t)
    u, v = project.pixel_from_camera_point(calib, X)
    return np.c_[u, v]


def _outline(spec: BoardSpec, pad: float, n: int = 12) -> np.ndarray:
    """Points on the rectangle of the squares grown by ``pad`` mm (board frame)."""
    s = spec.square_mm
    x0, x1 = -s - pad, spec.cols * s + pad
    y0, y1 = -s - pad, spec.rows * s + pad
    a = np.linspace(0, 1, n, endpoint=False)
    xs = np.r_[x0 + a * (x1 - x0), np.full(n, x1), x1 - a * (x1 - x0), np.full(n, x0)]
    ys = np.r_[np.full(n, y0), y0 + a * (y1 - y0), np.full(n, y1), y1 - a * (y1 - y0)]
    return np.c_[xs, ys, np.zeros_like(xs)]


def _frame_facing(d: np.ndarray) -> np.ndarray:
    """Rotation whose board z axis points back along the line of sight d
    (towards the lens), board x as near +X as possible."""
    z = -d / np.linalg.norm(d)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _axis_angle(axis, angle) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def target_positions(count: int) -> np.ndarray:
    """Where the boards aim, in normalised image coordinates [-1, 1]^2:
    the four corners, the centre, the four edge middles, then a
    low-discrepancy sequence pushed outwards, so that any count covers the
    whole field and its outer angles."""
    fixed = [(-1, -1), (1, -1), (1, 1), (-1, 1), (0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]
    pts = [np.array(p, float) for p in fixed[:count]]
    g = 1.32471795724474602596  # plastic number: the R2 sequence
    k = 1
    while len(pts) < count:
        p = np.array([(0.5 + k / g) % 1.0, (0.5 + k / g ** 2) % 1.0]) * 2 - 1
        pts.append(np.sign(p) * np.sqrt(np.abs(p)))
        k += 1
    return np.array(pts)


def random_poses(calib: calib_mod.Calibration, spec: BoardSpec, count: int, rng: np.random.Generator,
                 distance_mm: tuple[float, float] = DISTANCE_RANGE_MM, tilt_deg: tuple[float, float] = TILT_RANGE_DEG,
                 border_px: float = 3.0) -> list[dict]:
    """Board poses whose squares plus half the white margin lie inside the
    image, each pushed as far towards its target position as it fits.

    Returns dicts with R (3 x 3), t (3,) mm and target_px (2,)."""
    W, H = calib.image_size
    cu, cv = (W - 1) / 2, (H - 1) / 2
    outline = _outline(spec, 0.5 * spec.margin)
    poses = []
    for target in target_positions(count):
        for _attempt in range(400):
            dist = rng.uniform(*distance_mm)
            tilt = math.radians(rng.uniform(*tilt_deg))
            psi = rng.uniform(0, 2 * math.pi)
            # squares near the image axes (a quarter turn at random, +-20 deg):
            # a board aligned with the frame reaches further into its corners
            spin = math.radians(90.0 * rng.integers(4) + rng.uniform(-20.0, 20.0))
            placed = None
            for lam in np.linspace(1.0, 0.0, 41):
                pu, pv = cu + lam * target[0] * cu, cv + lam * target[1] * cv
                d = trace.camera_rays_from_pixel(calib, pu, pv)
                R0 = _frame_facing(d)
                axis = R0 @ np.array([math.cos(psi), math.sin(psi), 0.0])
                R = _axis_angle(axis, tilt) @ R0 @ _axis_angle([0, 0, 1], spin)
                t = dist * d - R @ spec.centre()
                X = outline @ R.T + t
                if np.any(X[:, 1] <= 1.0):
                    continue
                u, v = project.pixel_from_camera_point(calib, X)
                if (np.all(np.isfinite(u)) and u.min() >= border_px and u.max() <= W - 1 - border_px
                        and v.min() >= border_px and v.max() <= H - 1 - border_px):
                    placed = {"R": R, "t": t, "target_px": (float(pu), float(pv))}
                    break
            if placed is not None:
                poses.append(placed)
                break
        else:
            raise BoardError(f"a {spec.cols}x{spec.rows} board of {spec.square_mm} mm squares does not fit "
                             f"in the {W} x {H} image at {distance_mm[0]:.0f} to {distance_mm[1]:.0f} mm; "
                             f"use smaller squares")
    return poses


def _reflectance_along(spec: BoardSpec, R, t, d):
    """Reflectance seen along unit rays d (..., 3) from the pinhole: the
    board where the ray meets its plane in front of the lens, else the
    background."""
    n = R[:, 2]
    nd = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ t) / nd
    P = (s[..., None] * d - t) @ R  # board frame: R^T (s d - t)
    refl = spec.reflectance(P[..., 0], P[..., 1])
    return np.where(s > 0, refl, BACKGROUND)


def render_board(calib: calib_mod.Calibration, spec: BoardSpec, R: np.ndarray, t: np.ndarray,
                 rng: np.random.Generator, supersample: int = 8, blur_px: float = 0.7,
                 noise: float = 2.0) -> np.ndarray:
    """One 8-bit grey image (H, W) of the board at pose (R, t).

    supersample : sub-pixels per axis (a box filter over the pixel), used
        where an edge may pass (elsewhere the pixel is uniform)
    blur_px : sigma of the Gaussian lens blur, pixels (0: none)
    noise : sigma of the additive sensor noise, 8-bit levels
    """
    W, H = calib.image_size
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    V, U = np.mgrid[0:H, 0:W].astype(np.float64)
    d0 = trace.camera_rays_from_pixel(calib, U, V)
    acc = _reflectance_along(spec, R, t, d0)
    # Only pixels next to a colour change can hold an edge (every feature
    # of the board spans many pixels): supersample those, N x N stratified
    # (jittered) sub-pixels, so that straight edges do not alias into a bias.
    change = np.zeros((H, W), bool)
    dh = acc[:, 1:] != acc[:, :-1]
    dv = acc[1:, :] != acc[:-1, :]
    change[:, 1:] |= dh
    change[:, :-1] |= dh
    change[1:, :] |= dv
    change[:-1, :] |= dv
    change = cv2.dilate(change.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    ev, eu = np.nonzero(change)
    if supersample > 1 and eu.size:
        n = supersample
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a, b = a.ravel(), b.ravel()
        su = eu[:, None] + (a[None, :] + rng.random((eu.size, n * n))) / n - 0.5
        sv = ev[:, None] + (b[None, :] + rng.random((eu.size, n * n))) / n - 0.5
        d = trace.camera_rays_from_pixel(calib, su, sv)
        acc[ev, eu] = _reflectance_along(spec, R, t, d).mean(axis=1)
    # natural vignetting, cos^4 of the ray's angle from the lens axis
    img = acc * d0[..., 1] ** 4 * FULL_SCALE
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_set(calib: calib_mod.Calibration, spec: BoardSpec, count: int = 15, seed: int = 0, noise: float = 2.0,
               supersample: int = 8, blur_px: float = 0.7) -> tuple[list[np.ndarray], dict]:
    """Render ``count`` boards; return the images and the truth document."""
    rng = np.random.default_rng(seed)
    poses = random_poses(calib, spec, count, rng)
    images, boards = [], []
    for k, p in enumerate(poses):
        images.append(render_board(calib, spec, p["R"], p["t"], rng, supersample, blur_px, noise))
        boards.append({"file": f"board_{k:02d}.png", "R": p["R"].tolist(), "t_mm": p["t"].tolist(),
                       "target_px": list(p["target_px"]),
                       "corners_px": corners_px(calib, spec, p["R"], p["t"]).tolist()})
    truth = {"catamap_chessboards": 1, "calibration": calib.to_dict(), "source": calib.source,
             "board": spec.to_dict(),
             "render": {"seed": seed, "noise_levels": noise, "supersample": supersample, "blur_px": blur_px,
                        "distance_mm": list(DISTANCE_RANGE_MM), "tilt_deg": list(TILT_RANGE_DEG)},
             "boards": boards}
    return images, truth


def write_set(folder: str | Path, images: list[np.ndarray], truth: dict) -> list[Path]:
    """Write board_NN.png and truth.json (each atomically)."""
    folder = Path(folder)
    written = []
    for img, b in zip(images, truth["boards"]):
        write_png(folder / b["file"], img)
        written.append(folder / b["file"])
    write_text_atomic(folder / "truth.json", json.dumps(truth, indent=1) + "\n")
    written.append(folder / "truth.json")
    return written


def load_truth(path: str | Path) -> dict:
    """Read a truth.json written by :func:`write_set`."""
    return read_tagged_json(path, "catamap_chessboards", "render-chessboard")
