"""``--field auto``: which of the built-in fields the robot stands on.

Every candidate field is screened by the pose search (the bounded chamfer
cost of the mapped line pixels at the best pose on a coarse grid); the best
few are fitted, and the one whose fit leaves the lowest robust residual
wins.  The robust residual is the mean bounded cost ``e^2 / (1 + e^2)`` of
the line pixels' distances ``e`` (image pixels) to the fitted field's
lines: 0 when every pixel lies on a line, 1 when none does, so fields of
different sizes compare on the same pixels.  The runner-up and the margin
are reported; a small margin is a note in the verdict.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from catamap.calibrate.field_fit import FitResult
from catamap.calibrate.pose_search import search_pose
from catamap.calibrate.verdict import robust_residual
from catamap.detect.lines import LinePixels
from catamap.model.calibration import Calibration
from catamap.synth.field import BUILTIN_FIELDS, Field, load_field
from catamap.util import workers

AMBIGUOUS_MARGIN = 0.02    # robust residuals closer than this: the fields are hard to tell apart here
FITTED = 2                 # the screen's best this many fields are fitted


def builtin_fields() -> list[Field]:
    """Every built-in field model (catamap.synth.field.BUILTIN_FIELDS)."""
    return [load_field(name) for name in BUILTIN_FIELDS]


def screen_fields(calib: Calibration, lines: LinePixels, fields: Sequence[Field]) -> list[tuple[float, Field]]:
    """(pose-search cost per point, field) for each field, best first; a
    field where no pose is found comes last with cost inf."""
    scored = []
    for f in fields:
        cands = search_pose(calib, lines, f, top=1)
        scored.append((cands[0][1] if cands else float("inf"), f))
    return sorted(scored, key=lambda sf: sf[0])


def choose_field(fields: Sequence[Field], fit_one: Callable[[Field], tuple[object, FitResult]],
                 screen: Callable[[Sequence[Field]], list[tuple[float, Field]]] | None = None,
                 fitted: int = FITTED,
                 fit_all: Callable[[list[Field]], list] | None = None) -> tuple[Field, object, dict]:
    """Fit the best-screened fields and keep the one with the lowest robust residual.

    Parameters
    ----------
    fields : the candidate field models
    fit_one : callable(field) -> (anything, FitResult): the calibration's
        field-line fit on one field (its first item is returned for the winner)
    screen : callable(fields) -> [(cost, field)], best first, optional
        (:func:`screen_fields` bound to a calibration and line pixels);
        without it every field is fitted
    fitted : how many of the screened fields are fitted
    fit_all : callable(fields) -> [fit_one's result, or the message of the
        ValueError that stopped it (:func:`catamap.util.workers.value_or_message`)],
        optional: all of them at once (the fits shared with the worker
        process); default fit_one on each

    Returns
    -------
    (Field, fit_one's first item for it, record)
        The record has ``tried`` (name, screen cost, robust residual or
        None when not fitted), ``best``, ``runner_up``, ``margin`` and
        ``ambiguous``.
    """
    order = screen(fields) if screen is not None else [(float("nan"), f) for f in fields]
    chosen = [f for k, (_, f) in enumerate(order) if k < fitted or screen is None]
    got_all = fit_all(chosen) if fit_all is not None else [workers.value_or_message(fit_one, f) for f in chosen]
    fits = {id(f): got for f, got in zip(chosen, got_all)}
    results = []
    tried = []
    for cost, f in order:
        row = {"field": f.name, "screen_cost": None if not np.isfinite(cost) else round(float(cost), 4),
               "robust_residual": None}
        if id(f) in fits:
            got = fits[id(f)]
            if isinstance(got, str):            # this field explains nothing: not the one
                row["error"] = got
            else:
                out, fit = got
                row["robust_residual"] = round(robust_residual(fit), 4)
                results.append((row["robust_residual"], f, out))
        tried.append(row)
    if not results:
        raise ValueError("none of the fields " + ", ".join(f.name for f in fields) + " explains the line pixels")
    results.sort(key=lambda r: r[0])
    best = results[0]
    record = {"tried": tried, "best": best[1].name,
              "runner_up": results[1][1].name if len(results) > 1 else None,
              "margin": round(results[1][0] - best[0], 4) if len(results) > 1 else None}
    record["ambiguous"] = record["margin"] is not None and record["margin"] < AMBIGUOUS_MARGIN
    return best[1], best[2], record
