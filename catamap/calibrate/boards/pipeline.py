"""From board corners to a calibration: the base and the scale, the starts,
the fit, the mirror model's choice and the leave-one-out validation.

With a known mirror (``--base``) the fit starts from the base and frees its
optics.  With an unknown one the camera is unknown too: the base is the
reference robot at the frames' size with no lens correction, the pixels'
aspect is freed, the rim found in the frames fixes the scale, and the fit
screens a family of single-viewpoint mirrors for its start.  The conic and
the even asphere are both fitted; the asphere is kept only where its
leave-one-out error is lower, so the extra terms must predict boards they
did not see.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from catamap.calibrate.boards import basins, start
from catamap.calibrate.boards import fit as fit_mod
from catamap.calibrate.errors import StepError
from catamap.detect.errors import NoMirrorError
from catamap.detect.rim import find_rim
from catamap.maps.analysis import rim_in_image
from catamap.model import calibration as calib_mod
from catamap.model import project, project_scene, trace
from catamap.model.errors import CalibrationError
from catamap.model.geometry import Geometry
from catamap.util import workers

MAX_MEAN_PX = 1.0        # a fit whose mean error exceeds this is doubtful
MAX_LOO_RATIO = 1.5      # ... and one whose leave-one-out error exceeds this times its own
LOO_FLOOR_PX = 0.02      # ... (below this, left-out errors are the corners' rounding)
GUESS_RIM_FRACTION = 0.4  # rim radius / min(W, H) assumed when no rim is found
SAME_RIM_FRACTION = 0.02  # two frames' rims within this fraction of the radius (centre and radius) are one
LOO_ITERATIONS = 15     # Jacobians at most of each leave-one-out refit (from its Gauss-Newton start)
MAX_SMOOTHNESS = 0.5    # a fit whose boards' residuals are this correlated with their neighbours', at the median
NOTE_SMOOTHNESS = 0.6   # ... and a board this correlated is named in a note
SMOOTH_FLOOR_PX = 0.1   # ... when its mean error is above this (below, a tenth of the map's resolution)


@dataclass
class BoardsResult:
    """What :func:`calibrate_from_boards` gives."""

    fit: fit_mod.BoardFit
    setup: fit_mod.Setup
    validation: dict                     # mean_error_px, per_image_mean_px
    rim: dict | None                     # the rim found, or None
    models: list[dict]                   # each mirror model tried: name, mean_error_px, loo_mean_px
    doubts: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.doubts


def _rim_or_none(img: np.ndarray) -> dict | None:
    try:
        return find_rim(img)
    except NoMirrorError:
        return None


def _rim_of(images, k: int) -> dict | None:
    # the frame read here, on the rim's thread, when ``images`` reads on first use
    return _rim_or_none(images[k])


def _same_rim(a: dict, b: dict) -> bool:
    """Whether two frames' rims are one circle (the camera and mirror do not move between boards)."""
    r = max(a["radius_px"], b["radius_px"])
    du, dv = np.subtract(a["center_px"], b["center_px"])
    return math.hypot(du, dv) <= SAME_RIM_FRACTION * r and abs(a["radius_px"] - b["radius_px"]) <= SAME_RIM_FRACTION * r


def find_rim_circle(images: Sequence[np.ndarray]) -> dict | None:
    """The rim that two frames agree on (the first of the two), or the only
    frame's that shows one: {center_px, radius_px, file index}; None when
    no frame shows a rim, or no two that do agree.  Two frames at a time,
    on two threads (OpenCV's filters and remaps release the interpreter);
    ``images`` may read each frame on first use (on those threads)."""
    found = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        # a pair at a time: a frame searched beyond the pair that agrees is time lost
        for first in range(0, len(images), 2):
            pair = [pool.submit(_rim_of, images, k) for k in range(first, min(first + 2, len(images)))]
            for k, job in enumerate(pair, start=first):
                r = job.result()
                if r is None:
                    continue
                r = {"center_px": [float(c) for c in r["center_px"]], "radius_px": float(r["radius_px"]), "image": k}
                same = next((f for f in found if _same_rim(f, r)), None)
                if same is not None:
                    return same
                found.append(r)
    return found[0] if len(found) == 1 else None


def unknown_base(image_size: tuple[int, int], rim: dict | None,
                 rim_radius_mm: float | None = None) -> calib_mod.Calibration:
    """The base of an unknown camera and mirror: the reference robot at this
    image size, no lens correction, the image centre at the rim's centre."""
    W, H = image_size
    base = calib_mod.reference()
    su = base.camera.pixel_pitch_mm[0]
    values = {"camera.image_size_px": [int(W), int(H)], "lens.radial_correction": [0.0, 0.0, 0.0, 0.0]}
    if rim is not None:
        cu, cv = rim["center_px"]
        values["camera.ccd_offset_mm[0]"] = (cu - (W - 1) / 2) * su
        values["camera.ccd_offset_mm[1]"] = -(cv - (H - 1) / 2) * su
    if rim_radius_mm is not None:
        values["mirror.rim_radius_mm"] = float(rim_radius_mm)
    return base.with_values(values)


def _warm_worker() -> None:
    # the kernels' first calls load their compiled code: the fits' projections and the poses' rays
    g = Geometry(calib_mod.reference(), exact_lens=True)
    mirror = project_scene.pixel_from_scene_point(g, np.array([[500.0, 300.0, 200.0]]), return_mirror=True)[3]
    project.pixel_from_camera_point(g, mirror)
    trace.mirror_rays_from_pixel(g, np.array([300.0]), np.array([200.0]))


def left_out_errors(setup: fit_mod.Setup, fit: fit_mod.BoardFit, i: int, x0: np.ndarray,
                    max_nfev: int = LOO_ITERATIONS) -> np.ndarray | None:
    """Board ``i`` left out: the model fitted on the others from ``x0``
    (:func:`fit.removal_steps`), then only that board's pose; its corners'
    errors (px), or None when its pose fails."""
    keep = [k for k in range(len(fit.boards)) if k != i]
    sub = fit_mod.refit(setup, fit, keep, max_nfev=max_nfev, x0=x0)
    b = fit.boards[i]
    posed = fit_mod.fit_pose(sub.calib, b.corners_px, b.board_mm, setup.f_scale_px)
    return None if posed is None else np.hypot(*posed.residuals_px.T)


def queue_leave_one_out(setup: fit_mod.Setup, fit: fit_mod.BoardFit, batch: workers.Batch,
                        max_nfev: int = LOO_ITERATIONS) -> Callable[[], dict]:
    """:func:`leave_one_out`'s refits queued in ``batch`` (shared with the
    worker process); returns the function that gives its result once
    ``batch.gather()`` has run."""
    starts = fit_mod.removal_steps(setup, fit)
    index = [batch.add(left_out_errors, setup, fit, i, starts[i], max_nfev) for i in range(len(fit.boards))]

    def result() -> dict:
        errs = [batch.value(k) for k in index]
        seen = [e for e in errs if e is not None]
        mean = float(np.concatenate(seen).mean()) if seen else float("nan")
        return {"mean_error_px": mean, "per_image_mean_px": [None if e is None else float(e.mean()) for e in errs]}

    return result


def leave_one_out(setup: fit_mod.Setup, fit: fit_mod.BoardFit, max_nfev: int = LOO_ITERATIONS) -> dict:
    """Each board in turn left out (:func:`left_out_errors`).  Returns
    mean_error_px (over all its corners) and per_image_mean_px (None for a
    board whose pose failed)."""
    batch = workers.Batch()
    result = queue_leave_one_out(setup, fit, batch, max_nfev)
    batch.gather()
    return result()


def _fit_model(mirror: str, base, dets, rim_circle, starts, hold, free, progress, flip_tilts=True,
               rim_radius_known=True):
    setup = fit_mod.make_setup(base, mirror=mirror, rim_circle=rim_circle, hold=hold, free=free,
                               rim_radius_known=rim_radius_known)
    setup.flip_tilts = flip_tilts
    f = basins.fit_boards(setup, dets, starts=starts, progress=progress)
    return setup, f


def calibrate_from_boards(detections: list, images: list[np.ndarray] | None, *,
                          base: calib_mod.Calibration | None = None, mirror_unknown: bool = False,
                          rim_radius_mm: float | None = None,
                          progress: Callable[[str], None] | None = None) -> BoardsResult:
    """Calibrate the optics from board corners.

    Parameters
    ----------
    detections : list
        Objects with ``file``, ``corners_px`` ((N, 2) or None), ``board_mm``
        and ``image_size`` ((W, H) px).
    images : sequence of ndarray, optional
        The frames (for the rim); None when only corners are given.
    base : Calibration, optional
        A known robot: its optics start the fit and its mirror is held
        unless ``mirror_unknown``.  None: camera and mirror unknown.
    rim_radius_mm : float, optional
        The mirror's rim radius, which fixes an unknown mirror's scale.
    progress : callable(str), optional
    """
    found = [d for d in detections if d.corners_px is not None]
    if len(found) < 3:
        raise StepError("boards", f"a board was found in {len(found)} of {len(detections)} images; "
                                  "at least 3 are needed")
    sizes = {tuple(d.image_size) for d in found}
    if len(sizes) != 1:
        raise StepError("boards", f"the images are not all of one size: {sorted(sizes)}")
    size = sizes.pop()
    unknown = mirror_unknown or base is None
    workers.warm(_warm_worker)    # its start-up beside the rim's search and the first fit
    rim = find_rim_circle(images) if images else None     # on both cores
    rim_circle = (*rim["center_px"], rim["radius_px"]) if rim else None
    free: tuple = ()
    rim_radius_known = rim_radius_mm is not None or base is not None     # given, or the base's
    if base is None:
        base = unknown_base(size, rim, rim_radius_mm)
        free = fit_mod.UNKNOWN_CAMERA
    elif tuple(base.image_size) != size:
        raise StepError("boards", f"the base calibration is for {base.image_size[0]} x {base.image_size[1]} px "
                                  f"images, the boards' images are {size[0]} x {size[1]} px")
    elif rim_radius_mm is not None:
        base = base.with_values({"mirror.rim_radius_mm": float(rim_radius_mm)})
    if not unknown:
        setup, f = _fit_model("known", base, found, rim_circle, None, (), free, progress)
        return _finish(setup, f, rim, [], progress)
    rim_px = rim["radius_px"] if rim else GUESS_RIM_FRACTION * min(size)
    starts = start.single_viewpoint_family(start.conic_part(base), rim_px)
    setup, f, loo, models = _fit_unknown_mirror(base, found, rim_circle, starts, free, progress,
                                                rim_radius_known)
    if rim is not None and not rim_radius_known:
        _rim_onto_circle(f, rim["radius_px"])
    return _finish(setup, f, rim, models, progress, loo=loo)


def _rim_image_px(calib: calib_mod.Calibration, rim_mm: float) -> float:
    """The radius px of the circle at which the mirror's edge at ``rim_mm`` images (NaN beyond the profile's domain)."""
    try:
        return float(rim_in_image(calib.with_values({"mirror.rim_radius_mm": float(rim_mm)}), n=72)["radius_px"])
    except CalibrationError:
        return math.nan


def _rim_onto_circle(f: fit_mod.BoardFit, radius_px: float) -> None:
    """The fitted mirror's rim radius (mm) set where the rim seen images (a
    scale held by the vertex radius leaves the rim's own radius free): the
    map's edge is then the image's."""
    c = f.calib
    rims = c.mirror.rim_radius_mm * np.geomspace(0.2, 3.0, 40)
    px = np.array([_rim_image_px(c, r) for r in rims])
    ok = np.isfinite(px)
    cross = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(px[:-1] - radius_px) != np.sign(px[1:] - radius_px)))
    if not cross.size:
        f.notes.append(f"the rim seen ({radius_px:.1f} px) is not where the fitted mirror can image its edge: "
                       f"its rim radius stays {c.mirror.rim_radius_mm:g} mm")
        return
    i = int(cross[0])
    r = float(rims[i] + (radius_px - px[i]) * (rims[i + 1] - rims[i]) / (px[i + 1] - px[i]))
    for _ in range(3):      # secant steps from the bracket
        p = _rim_image_px(c, r) - radius_px
        slope = (_rim_image_px(c, r * 1.001) - radius_px - p) / (r * 0.001)
        r -= p / slope if slope else 0.0
    try:
        if not (math.isfinite(r) and r > 0.0):
            raise CalibrationError(c.source, "mirror.rim_radius_mm", "a radius > 0")
        f.calib = c.with_values({"mirror.rim_radius_mm": r})
    except CalibrationError as e:
        f.notes.append(f"the rim radius that images on the rim seen ({r:.2f} mm) is outside the mirror: {e}")
        return
    f.notes.append(f"the mirror's rim radius {r:.2f} mm: where the fitted mirror images the rim seen "
                   f"({radius_px:.1f} px)")


def _fit_unknown_mirror(base, found, rim_circle, starts, free, progress, rim_radius_known=True):
    """The conic and the asphere, each fitted from ``starts`` (an asphere
    started from the conic's solution can follow the conic along its valley
    into the wrong basin), then the one whose left-out boards reproject
    best.  Returns (setup, fit, loo, models)."""
    # the asphere goes to the other core while this one fits the conic; then
    # the conic's left-out refits, shared, and the asphere's once it is in
    batch = workers.Batch()
    other = batch.add(_fit_model, "asphere", base, found, rim_circle, starts, (), free, None,
                      rim_radius_known=rim_radius_known)
    conic = _fit_model("conic", base, found, rim_circle, starts, (), free, progress,
                       rim_radius_known=rim_radius_known)
    fits = {"conic": (*conic, queue_leave_one_out(*conic, batch))}

    def queue_asphere() -> None:
        if "asphere" in fits:
            return
        try:
            asphere = batch.value(other)    # waits on the worker: nothing else is left here
        except Exception:       # noqa: BLE001 - the worker's failure: gathered (and rerun here) below
            return
        fits["asphere"] = (*asphere, queue_leave_one_out(*asphere, batch))

    batch.gather(idle=queue_asphere)
    if "asphere" not in fits:       # no worker: the asphere was fitted here, after the conic's refits
        queue_asphere()
        batch.gather()
    models, best = [], None
    for mirror in ("conic", "asphere"):
        setup, f, loo_of = fits[mirror]
        loo = loo_of()
        models.append({"mirror": mirror, "mean_error_px": f.mean_error_px, "loo_mean_px": loo["mean_error_px"]})
        if progress:
            progress(f"{mirror} mirror: mean error {f.mean_error_px:.3f} px, left out {loo['mean_error_px']:.3f} px")
        if best is None or loo["mean_error_px"] < best[2]["mean_error_px"]:
            best = (setup, f, loo)
    return (*best, models)


def residual_smoothness(board: fit_mod.Board) -> float:
    """How much a board's residuals (after their mean) are shared with
    its grid neighbours': the sum of the products over neighbouring corner
    pairs (along rows and columns) over their mean square.  Corner noise
    gives about 0 (slightly below, after the fit); residuals that vary
    smoothly across the board (a model that does not fit it, or a grid off
    the junctions) approach 1.  NaN for a board with no neighbours."""
    r = board.residuals_px - board.residuals_px.mean(axis=0)
    # the square: the smallest spacing between corners' X (rounding in a corners file ignored)
    gaps = np.diff(np.unique(board.board_mm[:, 0]))
    gaps = gaps[gaps > 1e-3 * max(float(np.ptp(board.board_mm)), 1e-9)]
    step = float(gaps.min()) if gaps.size else 1.0
    grid = {tuple(k): i for i, k in enumerate(np.round(board.board_mm / step).astype(int))}
    pairs = np.array([(i, grid[(c + dc, rw + dr)]) for (c, rw), i in grid.items()
                      for dc, dr in ((1, 0), (0, 1)) if (c + dc, rw + dr) in grid]).reshape(-1, 2)
    if not len(pairs):
        return math.nan
    a, b = r[pairs[:, 0]], r[pairs[:, 1]]
    return float(np.sum(a * b) / max(0.5 * float(np.sum(a * a + b * b)), 1e-300))


def _mean_px(board: fit_mod.Board) -> float:
    return float(np.hypot(*board.residuals_px.T).mean())


def _finish(setup, f, rim, models, progress, loo=None) -> BoardsResult:
    if loo is None:
        loo = leave_one_out(setup, f)
    doubts = []
    smooth = [residual_smoothness(b) if _mean_px(b) > SMOOTH_FLOOR_PX else math.nan for b in f.boards]
    seen = [v for v in smooth if math.isfinite(v)]
    if f.mean_error_px > SMOOTH_FLOOR_PX and seen and float(np.median(seen)) > MAX_SMOOTHNESS:
        doubts.append(f"the residuals vary smoothly across the boards (their neighbour correlation is "
                      f"{float(np.median(seen)):.2f} at the median; corner noise gives about 0): the model does not "
                      "explain the corners (a wrong basin: give the images, for the rim, or a closer --base)")
    named = [f"{Path(b.file).name} ({s:.2f})" for b, s in zip(f.boards, smooth) if s > NOTE_SMOOTHNESS]
    if named:
        f.notes.append("residuals smooth across these boards (neighbour correlation): their corners may be off "
                       "the junctions, or the model not fit them: " + ", ".join(named))
    if not f.mean_error_px <= MAX_MEAN_PX:
        doubts.append(f"mean reprojection error {f.mean_error_px:.2f} px is above {MAX_MEAN_PX:g} px")
    if not loo["mean_error_px"] <= max(MAX_LOO_RATIO * f.mean_error_px, LOO_FLOOR_PX):
        doubts.append(f"left-out boards reproject with {loo['mean_error_px']:.3f} px, more than "
                      f"{MAX_LOO_RATIO:g} x the fitted {f.mean_error_px:.3f} px: the model fits noise")
    return BoardsResult(f, setup, loo, rim, models, doubts)
