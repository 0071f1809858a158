"""Inner corners of a COLS x ROWS checkerboard seen in the mirror image.

The board is curved and often small in a catadioptric frame, so the grid
comes from saddle points grown by topology (saddles.py, grid.py); OpenCV's
finders are the fallback when that grid is short (docs/decisions.md has how
far each gets).  Corners are refined with cornerSubPix in a window fitted to
the local square size.  Each image gets a one-line verdict."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate.boards.grid import grow_grids
from catamap.calibrate.boards.saddles import detect_saddles, fit_saddles, to_unit_grey
from catamap.calibrate.boards.start import MIN_CORNERS
from catamap.util.fileio import InputError, read_image, read_json
from catamap.util.imagehead import image_size as header_size

MAX_SUBPIX_HALF_PX = 5      # half window cap: the curved board's edges bend inside larger windows
MIN_SUBPIX_HALF_PX = 2
SUBPIX_FRACTION = 0.4       # half window as a fraction of the nearest grid neighbour's distance
MAX_BEND = 1.0             # an OpenCV grid bending more than this (see _bend) is not a board
EDGE_MARGIN_PX = 3.0        # a corner this close to the image border cannot be refined
MAX_GIVEN_OFF_PX = 2.0      # a given corner further than this from the image's saddle is off the junction
MIN_GIVEN_KEPT = 0.5        # refining keeps a board when at least this share of its given corners is on junctions
_CHECK_MARGIN_PX = 24       # beyond the windows of cornerSubPix and the saddle fit, and their smoothing
_SUBPIX_CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.005)
_CV_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


@dataclass
class BoardCorners:
    """One image's board corners, or why there are none.

    corners_px is (N, 2) u, v px (0-based pixel centres), N = cols * rows,
    row-major in the grid's labelling, or None; board_mm (N, 2) is each
    corner's (X, Y) on the board, same order; reason is "found" or one line
    saying why not; image_size is (W, H) px."""

    file: str
    corners_px: np.ndarray | None
    board_mm: np.ndarray
    reason: str
    image_size: tuple[int, int]
    note: str = ""   # e.g. the grid seen was larger and a sub-grid was taken


def board_points_mm(cols: int, rows: int, square_mm: float) -> np.ndarray:
    """(rows * cols, 2) board positions: corner k = i * cols + j at (i * s, j * s) mm."""
    i, j = np.divmod(np.arange(rows * cols), cols)
    return np.stack([i * square_mm, j * square_mm], axis=1).astype(np.float64)


def _spacing(grid_xy: np.ndarray) -> np.ndarray:
    """(r, c) distance px from each grid corner to its nearest grid neighbour."""
    r, c = grid_xy.shape[:2]
    d = np.full((r, c), np.inf)
    if r > 1:
        dv = np.linalg.norm(np.diff(grid_xy, axis=0), axis=2)
        d[:-1] = np.minimum(d[:-1], dv)
        d[1:] = np.minimum(d[1:], dv)
    if c > 1:
        dh = np.linalg.norm(np.diff(grid_xy, axis=1), axis=2)
        d[:, :-1] = np.minimum(d[:, :-1], dh)
        d[:, 1:] = np.minimum(d[:, 1:], dh)
    return d


def refine_corners(grey_u8: np.ndarray, grid_xy: np.ndarray) -> np.ndarray:
    """Sub-pixel corners: cornerSubPix with each corner's half window set by its grid spacing.

    Parameters
    ----------
    grey_u8 : (H, W) uint8; grid_xy : (r, c, 2) approximate corners px.

    Returns
    -------
    (r, c, 2) float64 refined corners px.
    """
    half = np.clip(np.floor(SUBPIX_FRACTION * _spacing(grid_xy)), MIN_SUBPIX_HALF_PX, MAX_SUBPIX_HALF_PX)
    flat = grid_xy.reshape(-1, 2).astype(np.float32)
    hf = half.ravel().astype(int)
    out = flat.copy()
    for w in np.unique(hf):
        sel = hf == w
        pts = flat[sel].reshape(-1, 1, 2).copy()
        out[sel] = cv2.cornerSubPix(grey_u8, pts, (int(w), int(w)), (-1, -1), _SUBPIX_CRIT).reshape(-1, 2)
    moved = np.linalg.norm(out - flat, axis=1) > 0.5 * np.maximum(hf, 1)
    out[moved] = flat[moved]       # a corner dragged half a window away locked onto something else
    return out.reshape(grid_xy.shape).astype(np.float64)


def _to_u8(image: np.ndarray) -> np.ndarray:
    """uint8 grey (H, W) of a grey or colour image."""
    img = np.asarray(image)
    if img.dtype == np.uint8 and img.ndim == 2:
        return img
    return np.clip(to_unit_grey(img) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _orient(grid: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """The grid as (rows, cols), transposed if needed; None if its shape is another."""
    if grid.shape == (rows, cols):
        return grid
    if grid.shape == (cols, rows):
        return grid.T
    return None


def _opencv_grid(grey_u8: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """OpenCV's finders (classic, then the sector-based one): (rows, cols, 2) px or None."""
    try:
        ok, pts = cv2.findChessboardCorners(grey_u8, (cols, rows), _CV_FLAGS)
        if not ok:
            ok, pts = cv2.findChessboardCornersSB(grey_u8, (cols, rows), cv2.CALIB_CB_EXHAUSTIVE)
    except cv2.error:       # OpenCV's own limits (tiny images): no board from it
        return None
    if not ok or pts is None:
        return None
    g = pts.reshape(rows, cols, 2).astype(np.float64)
    return g if _bend(g) < MAX_BEND else None


def _bend(g: np.ndarray) -> float:
    """Largest second difference along either grid axis over the mean spacing:
    ~0.2-0.5 on a curved board in a mirror image, several for a scrambled grid."""
    out = 0.0
    for ax in (0, 1):
        if g.shape[ax] >= 3:
            step = np.linalg.norm(np.diff(g, axis=ax), axis=2).mean()
            out = max(out, float(np.linalg.norm(np.diff(g, 2, axis=ax), axis=2).max() / max(step, 1e-9)))
    return out


def _verdict_short(shape: tuple[int, int], cut: bool, cols: int, rows: int) -> str:
    """The reason for a (rows, cols)-shaped grid that is not COLS x ROWS (named in the given's orientation)."""
    r, c = shape
    if abs(r - c) and (r > c) != (rows > cols):
        r, c = c, r
    seen = f"found {c}x{r} corners, expected {cols}x{rows}"
    if cut:
        return f"{seen}: the board runs past the image edge"
    return f"{seen}: a wrong --board, or part of the board hidden, blurred or too small"


def find_board_corners(gray: np.ndarray, cols: int, rows: int, square_mm: float, *,
                       path: str = "<image>") -> BoardCorners:
    """The COLS x ROWS inner corners of a checkerboard in one image.

    Parameters
    ----------
    gray : (H, W) or (H, W, 3) image (uint8, or float in [0, 1]).
    cols, rows : inner corners of the board; square_mm : square side mm.
    path : the image's name, kept in the result.

    Returns
    -------
    BoardCorners; corners_px None with the reason when no such grid is seen.
    """
    img = np.asarray(gray)
    h, w = img.shape[:2]
    board = board_points_mm(cols, rows, square_mm)
    if cols < 2 or rows < 2:
        return BoardCorners(path, None, board, f"board {cols}x{rows}: need at least 2x2 inner corners", (w, h))
    if min(h, w) < 16:
        return BoardCorners(path, None, board, "no chessboard pattern", (w, h))
    u8 = _to_u8(img)
    grids = _saddle_grids(u8, cols * rows)
    reason = "no chessboard pattern"
    if grids:
        xy, score, grid, cut = grids[0]
        g = _orient(grid, cols, rows)
        if g is not None:
            return _finish(u8, xy[g], board, path)
        if grid.size > 9:      # a lone 3 x 3 seed is a checker-like patch, not a board
            reason = _verdict_short(grid.shape, cut, cols, rows)
        sub = _trim_to(grid, score, cols, rows)
        if sub is not None:
            out = _finish(u8, xy[sub], board, path)
            out.note = (f"the board shows {grid.shape[1]}x{grid.shape[0]} corners; "
                        f"the {cols}x{rows} sub-grid of strongest saddles taken")
            return out
    cvg = _opencv_grid(u8, cols, rows)
    if cvg is not None:
        return _finish(u8, cvg, board, path)
    return BoardCorners(path, None, board, reason, (w, h))


def _trim_to(grid: np.ndarray, score: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """A (rows, cols) sub-grid of a larger grid: border lines of the weakest
    mean saddle response dropped one at a time (extra lines come from the
    board's margin, where the squares meet its frame, not white paper).
    None when the grid is smaller than (rows, cols) either way round."""
    for g in (grid, grid.T):
        if g.shape[0] < rows or g.shape[1] < cols:
            continue
        while g.shape != (rows, cols):
            opts = []
            if g.shape[0] > rows:
                opts += [(score[g[0]].mean(), g[1:]), (score[g[-1]].mean(), g[:-1])]
            if g.shape[1] > cols:
                opts += [(score[g[:, 0]].mean(), g[:, 1:]), (score[g[:, -1]].mean(), g[:, :-1])]
            g = min(opts, key=lambda o: o[0])[1]
        return g
    return None


def _saddle_grids(u8: np.ndarray, limit: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]]:
    """Grids grown from the image's saddles: [(refined saddle xy (n, 2), score (n,), grid, cut)], largest first."""
    s = detect_saddles(u8)
    if len(s.xy) < 9:
        return []
    xy, _ = fit_saddles(u8, s.xy)    # the 5 x 5 fit: cornerSubPix's window would span the smallest squares
    blur = cv2.GaussianBlur(u8.astype(np.float32) / 255.0, (0, 0), 1.0)

    def refine(pts: np.ndarray) -> np.ndarray:
        q, ok = fit_saddles(u8, pts)
        return np.where(ok[:, None], q, np.nan)      # no saddle there: the gap stays open

    xy2, grids = grow_grids(xy, s.edges, s.contrast, s.score, blur, 4 * limit, refine)
    score = np.r_[s.score, np.zeros(len(xy2) - len(xy))]
    return [(xy2, score, g, cut) for g, cut in grids]


def _finish(u8: np.ndarray, grid_xy: np.ndarray, board: np.ndarray, path: str) -> BoardCorners:
    """Refine a (rows, cols, 2) grid and wrap it, or say why the corners are unusable."""
    h, w = u8.shape[:2]
    size = (w, h)
    flat = grid_xy.reshape(-1, 2)
    if (flat.min(axis=0) < EDGE_MARGIN_PX).any() or (flat.max(axis=0) > [w - 1 - EDGE_MARGIN_PX,
                                                                          h - 1 - EDGE_MARGIN_PX]).any():
        return BoardCorners(path, None, board, "board too close to the image edge", size)
    ref = refine_corners(u8, grid_xy).reshape(-1, 2)
    # the saddle of the smoothed image, from cornerSubPix's point (docs/decisions.md: closer to the truth)
    ref, _ = fit_saddles(u8, ref)
    return BoardCorners(path, ref, board, "found", size)


def _grid_shape(n: int, board_mm: np.ndarray) -> tuple[int, int]:
    """(rows, cols) of a row-major grid from its board positions: cols = the run of
    leading points on the line through the first two (either board axis first)."""
    b = np.asarray(board_mm, float)
    if n < 2:
        return 1, n
    step = b[1] - b[0]
    k = np.arange(n)[:, None]
    on = np.all(np.abs(b - (b[0] + k * step)) <= 1e-6 * (1 + np.abs(b).max()), axis=1)
    cols = int(np.argmin(on)) if not on.all() else n
    if cols < 1 or n % cols:
        return 1, n
    return n // cols, cols


def match_to_reference(found: BoardCorners, ref: BoardCorners) -> np.ndarray:
    """Per-corner distances px between two detections of the same grid, in the
    labelling symmetry (identity, flips, 180 deg; transposes for a square
    grid) that brings them closest.

    Returns
    -------
    (N,) float64 px in ref's order; all NaN when either has no corners or the counts differ.
    """
    n = len(ref.board_mm)
    if found.corners_px is None or ref.corners_px is None or len(found.corners_px) != len(ref.corners_px):
        return np.full(n, np.nan)
    a = np.asarray(found.corners_px, float).reshape(*_grid_shape(len(found.corners_px), found.board_mm), 2)
    b = np.asarray(ref.corners_px, float)
    shape = _grid_shape(len(b), ref.board_mm)
    flips = [a, a[::-1], a[:, ::-1], a[::-1, ::-1]]
    cands = [c for c in flips + [c.transpose(1, 0, 2) for c in flips] if c.shape[:2] == shape]
    best = np.full(n, np.nan)
    for c in cands:
        d = np.linalg.norm(c.reshape(-1, 2) - b, axis=1)
        if np.isnan(best).all() or np.median(d) < np.median(best):
            best = d
    return best


@dataclass
class GivenCheck:
    """Given corners held against the image's junctions.

    refined_px (N, 2) px: each corner refined as catamap's own are (its
    given position where no saddle is found); on_junction (N,) bool: a
    saddle within :data:`MAX_GIVEN_OFF_PX`; offset_px (N,) given to refined."""

    refined_px: np.ndarray
    on_junction: np.ndarray
    offset_px: np.ndarray

    def summary(self) -> dict:
        on = self.on_junction
        return {"corners": int(on.size), "off_junction": int(np.sum(~on)),
                "median_offset_px": float(np.median(self.offset_px[on])) if on.any() else None}


def check_given_corners(grey: np.ndarray, corners_px: np.ndarray, board_mm: np.ndarray) -> GivenCheck:
    """Each given corner refined on the image (cornerSubPix, then the saddle
    fit, as :func:`find_board_corners` does) and tested for a junction there.

    Parameters
    ----------
    grey : (H, W) or (H, W, 3) image the corners were found in.
    corners_px : (N, 2) u, v px; board_mm : (N, 2) their board positions (row-major grid).
    """
    c = np.asarray(corners_px, np.float64)
    # the board's neighbourhood alone: the saddle fit smooths the whole image it is given
    h, w = np.shape(grey)[:2]
    lo = np.clip(np.floor(c.min(axis=0)) - _CHECK_MARGIN_PX, 0, [w, h]).astype(int)
    hi = np.clip(np.ceil(c.max(axis=0)) + _CHECK_MARGIN_PX + 1, 0, [w, h]).astype(int)
    u8 = _to_u8(np.asarray(grey)[lo[1]:hi[1], lo[0]:hi[0]])
    if min(u8.shape[:2]) < 2 * MAX_SUBPIX_HALF_PX + 5:      # cornerSubPix's least image
        return GivenCheck(c.copy(), np.zeros(len(c), bool), np.full(len(c), np.nan))
    grid = (c - lo).reshape(*_grid_shape(len(c), board_mm), 2)
    q, ok = fit_saddles(u8, refine_corners(u8, grid).reshape(-1, 2))
    q = q + lo
    off = np.linalg.norm(q - c, axis=1)
    return GivenCheck(q, ok & (off <= MAX_GIVEN_OFF_PX), off)


def refined_given(det: BoardCorners, check: GivenCheck) -> BoardCorners:
    """``det`` with its corners moved onto the image's junctions and those
    off a junction dropped; no corners (and why) when too few are left."""
    on = check.on_junction
    n, k = on.size, int(on.sum())
    if k < max(MIN_CORNERS, MIN_GIVEN_KEPT * n):
        return BoardCorners(det.file, None, det.board_mm,
                            f"only {k} of the {n} given corners lie on the image's junctions", det.image_size)
    note = f"{n - k} of the {n} given corners off the image's junctions, dropped" if k < n else ""
    return BoardCorners(det.file, check.refined_px[on], det.board_mm[on], "found", det.image_size, note)


def detect_board_images(paths: list[Path], cols: int, rows: int, square_mm: float, *,
                        progress: Callable[[int, int, BoardCorners], None] | None = None) -> list[BoardCorners]:
    """Board corners in each image file (grey or colour, any format cv2 reads).

    Parameters
    ----------
    paths : image files; cols, rows : inner corners; square_mm : square side mm.
    progress : called as progress(i, n, result) after image i (0-based) of n.

    Returns
    -------
    One BoardCorners per path, in order (file = the path as given).

    Raises
    ------
    InputError naming the file when one cannot be read as an image.
    """
    out = []
    n = len(paths)
    for i, p in enumerate(paths):
        grey = read_image(p, grey=True)
        res = find_board_corners(grey, cols, rows, square_mm, path=str(p))
        out.append(res)
        if progress is not None:
            progress(i, n, res)
    return out


def _json_fail(path: Path, key: str, msg: str) -> InputError:
    return InputError(f"{path}: {key}: {msg}")


def _json_points(path: Path, key: str, value, n: int | None) -> np.ndarray:
    """An (n, 2) float array from a JSON list of [a, b] pairs, or an InputError naming the key."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _json_fail(path, key, "expected a list of [x, y] numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and len(arr) != n) or not np.isfinite(arr).all():
        want = f"{n} " if n is not None else ""
        raise _json_fail(path, key, f"expected {want}finite [x, y] pairs, got shape {arr.shape}")
    return arr


def _json_image_size(path: Path, img: Path, key: str) -> tuple[int, int]:
    """(W, H) from the image file's header, or an InputError naming it."""
    try:
        size = header_size(img.read_bytes())
    except OSError:
        raise _json_fail(path, key, f"image {img} not found (paths are relative to the json's folder)") from None
    if size is None:
        raise _json_fail(path, key, f"{img} is not a readable image")
    return size


def load_corners_json(path: Path) -> tuple[tuple[int, int], float, list[BoardCorners]]:
    """Corners from another tool, in the shared corners.json format.

    Parameters
    ----------
    path : the json file: {"board": {"inner_corners": [cols, rows], "square_mm": s},
        "images": {file: {"corners_px": [[u, v], ...] or null, "board_mm": [[X, Y], ...]}}}.

    Returns
    -------
    ((cols, rows), square_mm, detections), image files resolved relative to the json's folder.

    Raises
    ------
    InputError naming the file and the key for a missing or malformed entry or a missing image.
    """
    path = Path(path)
    data = read_json(path)
    try:
        cols, rows = (int(v) for v in data["board"]["inner_corners"])
        square = float(data["board"]["square_mm"])
        images = data["images"]
    except (KeyError, TypeError, ValueError) as exc:
        raise _json_fail(path, "board / images", f"expected board.inner_corners [cols, rows], "
                         f"board.square_mm and images ({exc!r})") from None
    if cols < 2 or rows < 2 or not square > 0 or not isinstance(images, dict) or not images:
        raise _json_fail(path, "board", "expected at least 2x2 inner corners, square_mm > 0 and some images")
    out = []
    for name, entry in images.items():
        key = f"images.{name}"
        if not isinstance(entry, dict):
            raise _json_fail(path, key, "expected an object with corners_px and board_mm")
        img = path.parent / name
        size = _json_image_size(path, img, key)
        board = (_json_points(path, key + ".board_mm", entry["board_mm"], cols * rows) if "board_mm" in entry
                 else board_points_mm(cols, rows, square))
        raw = entry.get("corners_px", None)
        if raw is None:
            out.append(BoardCorners(str(img), None, board, "no corners in the json", size))
            continue
        pts = _json_points(path, key + ".corners_px", raw, cols * rows)
        outside = np.flatnonzero((pts < -0.5).any(axis=1) | (pts > np.array(size) - 0.5).any(axis=1))
        if outside.size:
            k = int(outside[0])
            raise _json_fail(path, key + ".corners_px", f"corner {k} at ({pts[k, 0]:g}, {pts[k, 1]:g}) lies outside "
                             f"the {size[0]} x {size[1]} image (u = column, v = row, 0-based pixel centres)")
        out.append(BoardCorners(str(img), pts, board, "found", size))
    return (cols, rows), square, out
