"""Chessboard corners in lens-calibration images.

``cv2.findChessboardCorners`` (``findChessboardCornersSB`` as a fallback)
gives the COLS x ROWS inner corners; ``cv2.cornerSubPix`` with a window
scaled to the corner spacing refines them.  Images are rejected with a
reason: no board found, blurred (OpenCV's edge-width estimate above a
limit), or too few usable corners.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catamap.synth.chessboard import BoardSpec
from catamap.util.fileio import InputError, read_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
MAX_EDGE_WIDTH_PX = 5.0   # OpenCV's sharpness estimate above this: blurred
MIN_CORNER_FRACTION = 0.5  # fewer usable corners than this fraction: rejected
# the fast check turns a failed search into a short one
_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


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
        """The image gave usable corners."""
        return self.corners is not None


def _find(gray, size):
    ok, c = cv2.findChessboardCorners(gray, size, flags=_FIND_FLAGS)
    if ok:
        return c.reshape(-1, 2)
    ok, c = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    return c.reshape(-1, 2) if ok else None


def detect_corners(gray: np.ndarray, spec: BoardSpec, path: Path | str = "<image>",
                   max_edge_px: float = MAX_EDGE_WIDTH_PX) -> Detection:
    """Inner corners of one grey (H, W) uint8 image, refined to sub-pixel
    precision; the Detection says why an image is rejected."""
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


def size_hint(paths: list[Path], spec: BoardSpec) -> str:
    """When no image holds the board: which other size is there, if any
    (a clause for an error message, or "")."""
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
            ok, _ = cv2.findChessboardCorners(gray, s, flags=_FIND_FLAGS)
            if ok:
                return (f"; {p.name} holds a {s[0]}x{s[1]} board (inner corners): "
                        f"the --board size {c}x{r} does not match")
    return ""


def detect_images(paths: list[Path], spec: BoardSpec, image_size: tuple[int, int],
                  max_edge_px: float = MAX_EDGE_WIDTH_PX) -> list[Detection]:
    """Detect every image; unreadable files and wrong sizes raise InputError."""
    grays = [(p, read_image(p, expected_size=image_size, grey=True)) for p in paths]
    return [detect_corners(g, spec, p, max_edge_px) for p, g in grays]

