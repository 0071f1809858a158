"""Which basin the board fit ends in: the starts screened, the runner-up
start, and the sensor tilt's sign flips, before the final fit at the
corners' own robust spread.

The competing solves are independent, so they are shared with the worker
process (:mod:`catamap.util.workers`). Each runs on a problem of its own,
whichever process runs it, so the result does not depend on where it ran.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from catamap.calibrate.boards import solver, start
from catamap.calibrate.boards.fit import (
    F_SCALE_PX,
    MIN_F_SCALE_PX,
    Board,
    BoardFit,
    Setup,
    _Problem,
    _result,
    _solve,
    _x0,
    units_of,
)
from catamap.calibrate.errors import StepError
from catamap.model import calibration as calib_mod
from catamap.model.geometry import geometry
from catamap.util import workers

TILT_KEYS = ("camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]")
FLIP_ITERATIONS = 30   # each flip's Jacobians before the costs are compared (the winner is finished)
FLIP_ABOVE_DEG = 0.3   # a smaller tilt's flip starts where the fit already is
OFFSET_KEYS = ("camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]", "mirror.axis_offset_mm[0]",
               "mirror.axis_offset_mm[1]")
SCREENED = 4          # starts whose focal length is refined before the best are fitted in full
CLOSE_START = 1.5     # a runner-up start within this factor of the best screening cost is fitted too
FAR_START = 10.0      # a start whose apex is beyond this many rim radii is at the telecentric end of the valley


def solve_from(setup: Setup, calib: calib_mod.Calibration, boards: list[Board], x0: np.ndarray,
               max_nfev: int, stop=None) -> solver.Solution:
    """The fit of ``boards`` from ``x0`` (at most ``max_nfev`` Jacobians,
    the first fit's loss knee) on a problem of its own (``stop``: see
    :func:`solver.levenberg_marquardt`)."""
    return _solve(setup.problem(calib, boards), x0, max_nfev=max_nfev, f_scale=F_SCALE_PX, stop=stop)


def _posed(calib, detections) -> list[Board]:
    boards = []
    g = geometry(calib)     # once for all the boards (its cache key is the calibration's text)
    for d in detections:
        p = start.initial_pose(g, d.corners_px, d.board_mm)
        if p is not None:
            boards.append(Board(d.file, np.asarray(d.corners_px, float), p.board_mm, p.R, p.t_mm,
                                error_px=p.error_px))
    return boards


def _screen(starts, detections, progress) -> list[tuple[float, calib_mod.Calibration, list[Board]]]:
    """Each start with its boards posed and the focal length refined with
    the poses: (cost, calibration, boards), best first."""
    posed = []
    for c in starts:
        boards = _posed(c, detections)
        if len(boards) >= max(3, len(detections) // 2):
            posed.append((float(np.median([p.error_px for p in boards])), c, boards))
    # the focal length is refined with the poses for the few starts whose poses reproject best,
    # and for the best of each end of the valley
    posed.sort(key=lambda o: o[0])
    picked = posed[:SCREENED] + [next(o for o in posed if _far(o[1]) == end) for end in (False, True)
                                 if any(_far(o[1]) == end for o in posed)]
    picked = [o for k, o in enumerate(picked) if not any(o is q for q in picked[:k])]
    out = []
    for k, (_, c, boards) in enumerate(picked):
        prob = _Problem(c, boards, ["camera.focal_mm"], [], None, True)
        res = _solve(prob, _x0(c, prob.names, boards), max_nfev=8)
        for b, (R, t) in zip(boards, prob.poses(res.x)):
            b.R, b.t_mm = R, t.copy()
        out.append((float(res.cost) / max(1, len(boards)), prob.calib(res.x), boards))
        if progress:
            progress(f"start {k + 1} of the {len(starts)} screened: cost {out[-1][0]:.1f}")
    if not out:
        raise StepError("board fit", "no start of the model explains the corners of enough boards")
    out.sort(key=lambda o: o[0])
    return out


def _far(c: calib_mod.Calibration) -> bool:
    """Whether a start sits at the valley's telecentric end (a distant pinhole, a long focal length)."""
    return c.mirror.apex_height_mm > FAR_START * c.mirror.rim_radius_mm


def _other_end(ranked: list) -> list:
    """The best screened start at the other end of the valley from the best
    start's, unless it is the runner-up ([] when there is none within
    CLOSE_START of the best's cost): a short screen cannot rank along the
    valley, so it is fitted in full."""
    other = [r for r in ranked[2:] if _far(r[1]) != _far(ranked[0][1]) and _far(r[1]) != _far(ranked[1][1])]
    return [r for r in other[:1] if r[0] <= CLOSE_START * ranked[0][0]]


def _as_setup_mirror(setup: Setup, c: calib_mod.Calibration) -> calib_mod.Calibration:
    """A start with its mirror in the setup's form."""
    prof = setup.base.mirror.profile
    if prof == "asphere":
        return c if c.mirror.profile == "asphere" else start.as_asphere(start.conic_part(c))
    return start.conic_part(c) if prof == "conic" and c.mirror.profile != "conic" else c


def fit_boards(setup: Setup, detections: list, *, starts: list[calib_mod.Calibration] | None = None,
               progress: Callable[[str], None] | None = None) -> BoardFit:
    """Fit the optics and each board's pose to the corners.

    Parameters
    ----------
    setup : Setup
        From :func:`catamap.calibrate.boards.fit.make_setup`.
    detections : list
        Objects with ``file``, ``corners_px`` ((N, 2) px, or None: skipped)
        and ``board_mm`` ((N, 2) mm).
    starts : list of Calibration, optional
        Starts to screen (e.g. :func:`start.single_viewpoint_family`);
        default: the setup's base.
    progress : callable(str), optional

    Returns
    -------
    BoardFit
    """
    t0 = time.perf_counter()
    found = [d for d in detections if d.corners_px is not None]
    if len(found) < 3:
        raise StepError("board fit", f"{len(found)} boards found; at least 3 are needed")
    starts = [_as_setup_mirror(setup, c) for c in (starts or [setup.base])]
    ranked = _screen(starts, found, progress)
    # the runner-up start is fitted too when its screening cost is close: a short fit beside the
    # best's, finished only if it is ahead by then
    close = [r for r in ranked[:2] if r[0] <= CLOSE_START * ranked[0][0]]
    close += _other_end(ranked) if len(close) == 2 else []
    batch = workers.Batch()
    for k, (_, c, boards) in enumerate(close):
        batch.add(solve_from, setup, c, boards, _x0(c, setup.names, boards), FLIP_ITERATIONS if k == 1 else 200)
    finish = []

    def ahead() -> bool | None:
        # None while the best start's fit is out (or failed there); then whether the runner-up's short fit beat it
        if not (batch.done(0) and batch.done(1)):
            return None
        try:
            return batch.value(1).cost < batch.value(0).cost
        except Exception:       # noqa: BLE001 - the worker's failure is gathered (and rerun) after
            return None

    def finish_runner_up() -> None:
        # while the worker fits the best start, the runner-up is finished in case it is ahead
        # (abandoned as soon as it is seen not to be: the same result as finishing it afterwards)
        if not batch.done(1):
            return
        c, boards = close[1][1:]
        res = solve_from(setup, c, boards, batch.value(1).x, 200, stop=lambda: ahead() is False)
        if ahead() is not False:
            finish.append(res)

    best = None
    for k, ((cost0, c, boards), res) in enumerate(zip(close, batch.gather(
            idle=finish_runner_up if len(close) > 1 else None))):
        if k == 1 and res.cost < best[2].cost:
            res = finish[0] if finish else solve_from(setup, c, boards, res.x, 200)
        if progress:
            progress(f"fit from a start of cost {cost0:.1f}: cost {res.cost:.2f}")
        if best is None or res.cost < best[2].cost:
            best = (c, boards, res)
    c, boards, res = _tilt_flips(setup, *best, progress)
    # the loss's knee at the corners' own robust spread (MAD), and the fit again from there
    prob = setup.problem(c, boards)
    r = prob.corner_residuals(res.x).ravel()
    setup.f_scale_px = float(max(MIN_F_SCALE_PX, 1.4826 * np.median(np.abs(r - np.median(r)))))
    res = _solve(prob, res.x, max_nfev=100, f_scale=setup.f_scale_px)
    return _result(setup, prob, res, t0)


def _tilt_flips(setup: Setup, c: calib_mod.Calibration, boards: list[Board], res: solver.Solution, progress):
    """The fit again from the sensor tilt's sign flips: a tilt and the
    opposite tilt with the mirror-axis and CCD offsets moved can reproject
    boards almost alike (two basins; seen on renders), so the lowest of
    the four is kept.  Returns (calibration, boards, solution)."""
    idx = [setup.names.index(k) for k in TILT_KEYS if k in setup.names]
    if not idx or not setup.flip_tilts or max(abs(res.x[i]) for i in idx) < FLIP_ABOVE_DEG:
        return c, boards, res
    units = units_of(setup.names, c)
    # the offsets that went with the first tilt start again from the base's
    reset = [setup.names.index(k) for k in OFFSET_KEYS if k in setup.names]
    flips = ((-1, 1), (1, -1), (-1, -1))[:3 if len(idx) == 2 else 1]
    batch = workers.Batch()
    for signs in flips:
        x0 = res.x.copy()
        for i, sgn in zip(idx, signs):
            x0[i] *= sgn
        for i in reset:
            x0[i] = float(setup.base.get(setup.names[i])) / units[i]
        batch.add(solve_from, setup, c, boards, x0, FLIP_ITERATIONS)
    best = res
    for signs, r2 in zip(flips, batch.gather()):
        if progress:
            progress(f"sensor tilt flipped {signs}: cost {r2.cost:.3f} (against {best.cost:.3f}), "
                     f"tilt {[round(float(r2.x[i]), 2) for i in idx]}")
        if r2.cost < best.cost:
            best = r2
    if best is not res:      # a flip won: finish it
        best = solve_from(setup, c, boards, best.x, 200)
    return c, boards, best
