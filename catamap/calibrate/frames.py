"""Frames for the field fit from images: line pixels, their resolution, the
ridge offsets and the starting pose; and the fit over the best few starts."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

from catamap.calibrate.errors import StepError
from catamap.calibrate.field_fit import FIT_PARAMS, FitResult, Frame, fit_field
from catamap.calibrate.pose_search import search_pose
from catamap.calibrate.verdict import MAX_PRIOR_SIGMAS, line_recall, robust_residual
from catamap.detect.lines import LinePixels, detect_line_pixels, ridge_offsets_mm
from catamap.maps.distance_map import compute_map
from catamap.model.calibration import Calibration, CalibrationError
from catamap.synth.field import Field

# a start is kept at once when its fit leaves the median pixel this close to
# its line, shows this share of the lines in view, and needs no impossible knock
CONVERGED_MEDIAN_PX = 0.6
CONVERGED_RECALL = 0.85
JITTER_MM = 150.0
# a converged fit that leaves the median pixel farther than this from its line may sit in the basin
# beside the true one along the valley the rim leaves (the other starts are tried too): fits in the
# true basin leave 0.2 px at most on the stress draws (docs/decisions.md)
LOOSE_MEDIAN_PX = 0.3


def _on_the_ground(lines: LinePixels, calib: Calibration) -> tuple[LinePixels, np.ndarray]:
    """The line pixels that ``calib`` maps to the ground, with the map's
    resolution there (mm/px, at least 2)."""
    dmap = compute_map(calib)
    ui = np.clip(np.rint(lines.u_px).astype(int), 0, dmap.shape[1] - 1)
    vi = np.clip(np.rint(lines.v_px).astype(int), 0, dmap.shape[0] - 1)
    res = dmap.resolution_mm_per_px[vi, ui].astype(float)
    ok = np.isfinite(res) & (dmap.status[vi, ui] == 0)
    return lines.subset(np.nonzero(ok)[0]), np.maximum(res[ok], 2.0)


def prepare_frame(image: np.ndarray, calib: Calibration, mask: np.ndarray | None, field: Field,
                  rim: tuple | None = None, lens: tuple | None = None, max_points: int = 2000, seed: int = 0,
                  pose_hint: tuple | None = None, ridge_offsets: bool = True,
                  lines: LinePixels | None = None) -> tuple[Frame, LinePixels]:
    """Detect line pixels in one frame and find its starting pose.

    Parameters
    ----------
    image : (H, W, 3) uint8 or (H, W) array
    calib : Calibration
        Maps the pixels for the resolution, the pose search and the offsets.
    mask : (H, W) array or None
        Zero where the pixels do not see the ground.
    rim, lens : tuple, optional
        (u, v, radius) and (u, v) px from the features, kept as constraints.
    max_points : int
        At most this many line pixels (a seeded random subset).
    pose_hint : (x_mm, y_mm, heading_rad), optional
        The start instead of the pose search.
    ridge_offsets : bool
        Each pixel carries the ground offset from its mapped ridge to the
        painted line's centre (lines.ridge_offsets_mm, computed once with
        ``calib``); without it the lines' centres come out too near the robot.
    lines : LinePixels, optional
        The frame's line pixels, already found in ``image`` with ``mask``
        (several fits of one frame detect them once).

    Returns
    -------
    (Frame, LinePixels) : the frame and all the line pixels found.
    """
    lines = detect_line_pixels(image, mask) if lines is None else lines
    if len(lines) < 30:
        raise StepError("line pixels", f"only {len(lines)} field-line pixels found in the mirror image "
                                       "(at least 30 are needed): is there a field in view?")
    rng = np.random.default_rng(seed)
    if len(lines) > max_points:
        # balance near and far: keep far pixels (few, precious) preferentially
        keep = np.sort(rng.choice(len(lines), max_points, replace=False))
        lines_fit = lines.subset(keep)
    else:
        lines_fit = lines
    lines_fit, res = _on_the_ground(lines_fit, calib)
    if pose_hint is not None:
        cands = [(tuple(pose_hint), 0.0)]
    else:
        cands = search_pose(calib, lines_fit, field)
        if not cands:
            raise StepError("pose search", "no pose on the field explains the line pixels")
    off = ridge_offsets_mm(calib, lines_fit, field.line_width_mm) if ridge_offsets else None
    fr = Frame(u_px=lines_fit.u_px, v_px=lines_fit.v_px, res_mm_per_px=res, pose0=np.array(cands[0][0]),
               rim=rim, lens=lens, candidates=cands, offset_mm=off)
    return fr, lines


def calibrate_from_frames(base: Calibration, images: list, masks: list, field: Field, rims: list | None = None,
                          lenses: list | None = None, progress: Callable[[str, float], None] | None = None,
                          params: tuple = FIT_PARAMS,
                          pose_hints: list | None = None, candidates_to_try: int = 5,
                          other_starts: Iterable[Calibration] = ()) -> tuple[FitResult, list]:
    """Everything after the features: line pixels, pose search, the fit.

    Several frames (different poses) are fitted jointly; the first frame's
    best ``candidates_to_try`` poses are tried, until one converges (its
    median residual below CONVERGED_MEDIAN_PX, its line recall at least
    CONVERGED_RECALL, no impossible knock), then starts JITTER_MM about the
    best two, then the calibrations ``other_starts`` yields (from the best
    two candidates: other points of a valley the image leaves), also after
    a converged fit that leaves a median residual above LOOSE_MEDIAN_PX;
    the fit with the lowest :func:`candidate_score` is kept.
    ``rims``, ``lenses``, ``pose_hints``: per frame, as :func:`prepare_frame`
    takes them.  Returns (FitResult, per-frame LinePixels)."""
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
    # try the best few pose candidates of the first frame (the others keep
    # their best): the basin of the joint fit is the pose's; a fit that had
    # to push a parameter far beyond its prior sits in a wrong basin
    tried = [c for c, _ in frames[0].candidates[:candidates_to_try]] if frames[0].candidates else [frames[0].pose0]
    best, failure = _try_starts(base, frames, field, params, progress, tried, all_lines[0], masks[0])
    if not best[2]:
        # the fit's basin is narrower than the search's grid: near starts
        # about the best two candidates
        jitter = [(c[0] + dx, c[1] + dy, c[2]) for c in tried[:2] for dx in (-JITTER_MM, JITTER_MM)
                  for dy in (-JITTER_MM, JITTER_MM)]
        more, failure = _try_starts(base, frames, field, params, progress, jitter, all_lines[0], masks[0])
        best = min((b for b in (best, more) if b[1] is not None), key=lambda b: b[0], default=best)
    starts = iter(other_starts)     # made only when asked for: most frames converge before
    while not best[2] or (best[1] is not None and best[1].cost_px["median_px"] > LOOSE_MEDIAN_PX):
        start = next(starts, None)
        if start is None:
            break
        more, fail = _try_starts(start, frames, field, params, progress, tried[:2], all_lines[0], masks[0])
        failure = failure if fail is None else fail
        best = min((b for b in (best, more) if b[1] is not None), key=lambda b: b[0], default=best)
    if best[1] is None:
        raise StepError("field-line fit", f"diverged from every start: {failure.key} "
                        f"{str(failure).split(': ', 2)[-1]}; is {field.name} the field in view?")
    return best[1], all_lines


def _try_starts(base, frames, field, params, progress, starts, lines, mask):
    """Fit from each start for the first frame until one converges; returns
    ((score, FitResult or None, converged), the last CalibrationError)."""
    best, failure = (math.inf, None, False), None
    for start in starts:
        frames[0].pose0 = np.array(start)
        try:
            res = fit_field(base, frames, field, params=params, progress=progress)
        except CalibrationError as exc:     # this start's fit left the valid range: try the next
            failure = exc
            continue
        recall = line_recall(res.calib, res.poses[0], field, lines, mask)["recall"]
        score = candidate_score(res, recall)
        done = res.cost_px["median_px"] < CONVERGED_MEDIAN_PX and (recall or 0.0) >= CONVERGED_RECALL and score < 1
        if score < best[0]:
            best = (score, res, done)
        if done:
            break
    return best, failure


def candidate_score(res: FitResult, recall: float | None = None) -> float:
    """How well a fit from one start explains the image, lower is better:
    the mean bounded cost e^2 / (1 + e^2) of the line pixels (e in px), plus
    the share of the field's lines in view that the image does not show
    (1 - ``recall``, verdict.line_recall), plus 1 when a parameter moved
    more than MAX_PRIOR_SIGMAS prior spreads (such a fit has explained the
    lines with an impossible knock)."""
    robust = robust_residual(res)
    moves = [abs(p["value"] - p["start"]) / p["prior_sigma"] for p in res.params if p["prior_sigma"] > 0]
    missing = 1.0 - recall if recall is not None else 0.5
    return robust + missing + (1.0 if moves and max(moves) > MAX_PRIOR_SIGMAS else 0.0)
