"""OpenCV's ``cv2.omnidir.calibrate`` (Mei's unified central model) on given
board corners: the comparison anchor that ``catamap boards`` runs beside its
own fit of the physical model, on the same corners.

OpenCV always initialises the model itself (centre at the image centre,
xi = 1, the median focal length of the images' own estimates) and drops the
images whose start is more than 100 px off; an initial guess is not used
(CALIB_USE_GUESS is ignored by ``calibrate``).  Which flags and criteria are
used, and what they give on the shared OCamCalib sets, is in
docs/decisions.md ("OpenCV omnidir as the anchor of issue 14").
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from catamap.calibrate.errors import StepError

FLAGS = 0  # OpenCV's default: every intrinsic free (fx, fy, skew, centre, xi, k1, k2, p1, p2)
MAX_ITER = 300  # converged long before: 100 iterations already give the same figure on both shared sets
EPS = 1e-8  # OpenCV's "change" is relative to the whole vector (mm included): 1e-4 stops early
MIN_CORNERS = 6  # OpenCV's start solves a 6-unknown null space per image


class OmnidirError(StepError):
    """OpenCV's omnidir calibration cannot give a result on these corners
    (one line, exit 2 through the CLI's StepError handling)."""

    def __init__(self, message: str):
        super().__init__("OpenCV omnidir", message)


def _inputs(corners_px: list, board_mm: list, image_size: tuple) -> tuple[list, list, tuple[int, int]]:
    """The corners as OpenCV wants them (1 x N float64, 2 and 3 channels);
    raises OmnidirError on shapes, sizes or values it cannot use."""
    if len(corners_px) == 0:
        raise OmnidirError("no image with corners was given")
    if len(corners_px) != len(board_mm):
        raise OmnidirError(f"{len(corners_px)} corner sets but {len(board_mm)} board point sets")
    try:
        W, H = (int(image_size[0]), int(image_size[1]))
    except (TypeError, ValueError, IndexError):
        raise OmnidirError(f"image size {image_size!r} is not (width, height)") from None
    if W <= 0 or H <= 0:
        raise OmnidirError(f"image size {W} x {H} px is empty")
    objs, imgs = [], []
    for i, (c, b) in enumerate(zip(corners_px, board_mm)):
        c = np.asarray(c, np.float64)
        b = np.asarray(b, np.float64)
        if c.ndim != 2 or c.shape[1] != 2 or b.shape != c.shape:
            raise OmnidirError(f"image {i}: corners {c.shape} and board points {b.shape} are not both (N, 2)")
        if len(c) < MIN_CORNERS:
            raise OmnidirError(f"image {i}: {len(c)} corners, at least {MIN_CORNERS} are needed")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(b))):
            raise OmnidirError(f"image {i}: a corner or board point is not a finite number")
        objs.append(np.c_[b, np.zeros(len(b))].reshape(1, -1, 3))
        imgs.append(c.reshape(1, -1, 2))
    return objs, imgs, (W, H)


def _run(objs: list, imgs: list, size: tuple[int, int], flags: int, max_iter: int, eps: float) -> tuple:
    """cv2.omnidir.calibrate, its failures as one OmnidirError line."""
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, int(max_iter), float(eps))
    try:
        rms, K, xi, D, rvecs, tvecs, idx = cv2.omnidir.calibrate(objs, imgs, size, None, None, None,
                                                                 int(flags), criteria)
    except cv2.error as exc:
        msg = (getattr(exc, "err", None) or str(exc)).strip().splitlines()[-1]
        if "objectPoints.empty()" in msg:  # every image dropped at initialisation: nothing left to optimise
            raise OmnidirError(f"no image of the {len(objs)} given could be initialised (no board grid "
                               "that a central camera explains)") from None
        raise OmnidirError(f"cv2.omnidir.calibrate failed: {msg}") from None
    return float(rms), K, float(np.ravel(xi)[0]), np.ravel(D), rvecs, tvecs, [int(i) for i in np.ravel(idx)]


def omnidir_calibrate(corners_px: list[np.ndarray], board_mm: list[np.ndarray], image_size: tuple[int, int],
                      flags: int = FLAGS, max_iter: int = MAX_ITER, eps: float = EPS) -> dict:
    """OpenCV's omnidir calibration (Mei's unified model) of the given corners.

    Parameters
    ----------
    corners_px : list of (N_i, 2) float arrays
        Detected corners per image, px (u = column, v = row, 0-based pixel centres).
    board_mm : list of (N_i, 2) float arrays
        The same corners' (X, Y) on the board plane Z = 0, mm, in the same order.
    image_size : (int, int)
        (W, H) px.
    flags : int
        ``cv2.omnidir.CALIB_*`` flags; by default all intrinsics are free.
    max_iter, eps : int, float
        OpenCV's termination criteria (iterations, relative change).

    Returns
    -------
    dict
        ``rms_px`` (the RMS of |reprojected - detected| over all corners of the
        images used, recomputed with cv2.omnidir.projectPoints),
        ``rms_opencv_px`` (the RMS OpenCV returns), ``mean_error_px`` (mean
        over those corners of the distance), ``per_image_mean_px`` (per image,
        None where dropped), ``per_image_used`` (bool per image: OpenCV drops
        the images it cannot initialise), ``n_used``, ``K`` (3 x 3 list, px),
        ``xi``, ``D`` ([k1, k2, p1, p2]), ``residuals_px`` (per image an (N_i, 2)
        array reprojected - detected, px, or None), ``rvecs`` and ``tvecs_mm``
        (the boards' poses in OpenCV's camera frame, lists or None), ``flags``,
        ``criteria`` ([max_iter, eps]) and ``time_s``.

    Raises
    ------
    OmnidirError
        Unusable input, or OpenCV could not calibrate (one line).
    """
    objs, imgs, size = _inputs(corners_px, board_mm, image_size)
    t0 = time.perf_counter()
    rms_cv, K, xi, D, rvecs, tvecs, idx = _run(objs, imgs, size, flags, max_iter, eps)
    elapsed = time.perf_counter() - t0
    n = len(objs)
    residuals: list = [None] * n
    poses: list = [(None, None)] * n
    for k, i in enumerate(idx):
        p, _ = cv2.omnidir.projectPoints(objs[i], rvecs[k], tvecs[k], K, xi, D)
        residuals[i] = p.reshape(-1, 2) - imgs[i].reshape(-1, 2)
        poses[i] = (np.ravel(rvecs[k]).tolist(), np.ravel(tvecs[k]).tolist())
    used = [r is not None for r in residuals]
    if not any(used):
        raise OmnidirError(f"no image of the {n} given could be initialised")
    dist = np.concatenate([np.linalg.norm(r, axis=1) for r in residuals if r is not None])
    if not (np.all(np.isfinite(dist)) and np.isfinite(rms_cv) and np.all(np.isfinite(K))):
        raise OmnidirError("the optimisation diverged (a reprojection or parameter is not finite)")
    return {"rms_px": float(np.sqrt(np.mean(dist ** 2))), "rms_opencv_px": rms_cv,
            "mean_error_px": float(dist.mean()),
            "per_image_mean_px": [float(np.linalg.norm(r, axis=1).mean()) if r is not None else None
                                  for r in residuals],
            "per_image_used": used, "n_used": int(sum(used)),
            "K": np.asarray(K, float).tolist(), "xi": xi, "D": [float(d) for d in D],
            "residuals_px": residuals, "rvecs": [p[0] for p in poses], "tvecs_mm": [p[1] for p in poses],
            "flags": int(flags), "criteria": [int(max_iter), float(eps)], "time_s": elapsed}


def omnidir_report_entry(corners_px: list[np.ndarray], board_mm: list[np.ndarray],
                         image_size: tuple[int, int]) -> dict:
    """REPORT.json's ``opencv_omnidir``: :func:`omnidir_calibrate`'s figures
    as plain JSON values, or ``{"error": one line}`` when OpenCV cannot
    calibrate (the comparison must not stop the boards fit).

    Returns
    -------
    dict
        ``rms_px``, ``rms_opencv_px``, ``mean_error_px``, ``per_image_mean_px``
        (None where dropped), ``per_image_used``, ``K``, ``xi``, ``D``, ``flags``,
        ``criteria``, ``time_s``; or ``error``.
    """
    try:
        r = omnidir_calibrate(corners_px, board_mm, image_size)
    except OmnidirError as exc:
        return {"error": str(exc)}
    keys = ("rms_px", "rms_opencv_px", "mean_error_px", "per_image_mean_px", "per_image_used", "n_used",
            "K", "xi", "D", "flags", "criteria", "time_s")
    return {k: r[k] for k in keys}
