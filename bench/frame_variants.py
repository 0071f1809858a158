"""The same frames, presented as other cameras would: does the calibration
depend on how the pixels are laid out?

A robot's image is its world relabelled: a camera mounted a quarter-turn
round, a sensor with fewer pixels, a lens whose centre sits elsewhere on the
sensor. None of these changes where any pixel looks on the ground, so a
calibration from the moved frame, read back through the same relabelling,
must give the same map as one from the original. Each frame here (the six
of ``../shared/data/independent/``, from a renderer that is not catamap's,
and catamap renders of random knocks) is moved by each transform, its true
map moved with it (nearest pixel, so the truth is not blurred), and
calibrated from the moved frame alone as ``catamap calibrate FRAME --field F``
does (the reference as base when the size is the reference's, else the
start from the frame), or with ``--mirror-unknown`` as ``--mirror unknown``
does.

Transforms: ``rot90`` and ``rot180`` (exact), ``rot25`` (25 degrees about
the image centre, bilinear), ``shift`` (24 px right, 16 px up, black
border), ``scale0.75`` and ``scale1.25`` (another sensor's pixel count,
area or bilinear resampling).

Per frame and transform: the verdict, the outcome against the moved truth
(half / res / bad as in bench/selfcal_stress.py), the median error at 1, 2
and 3 m, and the change of the 1 m error from the untransformed frame's.
Then the verdict-against-outcome table over all variants and the count of
frames whose outcome got worse than the original's.

    python bench/frame_variants.py [--renders 4] [--seed 21] [--only NAMES] [--ways rot90,...]
                                   [--mirror-unknown] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selfcal_stress import (  # noqa: E402
    RANGES_MM,
    REF,
    NoMirrorError,
    StepError,
    _print_table,
    base_for_frame,
    evaluate,
    find_features,
    independent_cases,
    outcome,
    pipeline,
    rendered_cases,
)

WAYS = ("none", "rot90", "rot180", "rot25", "shift", "scale0.75", "scale1.25")


def affine_for(way: str, size_px: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """The 2 x 3 matrix taking an original pixel centre (u, v) to the moved
    frame's, and the moved frame's (W, H)."""
    W, H = size_px
    if way == "none":
        return np.array([[1.0, 0, 0], [0, 1.0, 0]]), (W, H)
    if way == "rot90":      # a quarter-turn clockwise as the image is viewed: (u, v) -> (H-1-v, u)
        return np.array([[0, -1.0, H - 1.0], [1.0, 0, 0]]), (H, W)
    if way == "rot180":
        return np.array([[-1.0, 0, W - 1.0], [0, -1.0, H - 1.0]]), (W, H)
    if way == "rot25":
        return cv2.getRotationMatrix2D(((W - 1) / 2, (H - 1) / 2), 25.0, 1.0), (W, H)
    if way == "shift":
        return np.array([[1.0, 0, 24.0], [0, 1.0, -16.0]]), (W, H)
    if way.startswith("scale"):
        s = float(way[5:])
        Ws, Hs = int(round(W * s)), int(round(H * s))
        # pixel centres: the moved frame's pixel edges span the original's
        sx, sy = Ws / W, Hs / H
        return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5]]), (Ws, Hs)
    raise ValueError(f"--ways: unknown transform {way!r} (expected one of {', '.join(WAYS)})")


def moved(img, truth, way):
    """The frame and its true (x, y, status) maps moved by ``way``."""
    H, W = img.shape[:2]
    M, (W2, H2) = affine_for(way, (W, H))
    shrink = way.startswith("scale") and M[0, 0] < 1
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    if way.startswith("scale"):
        img2 = cv2.resize(img, (W2, H2), interpolation=interp)
    else:
        img2 = cv2.warpAffine(img, M, (W2, H2), flags=interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    x, y, status = truth
    near = dict(dsize=(W2, H2), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    x2 = cv2.warpAffine(x.astype(np.float32), M, borderValue=float("nan"), **near)
    y2 = cv2.warpAffine(y.astype(np.float32), M, borderValue=float("nan"), **near)
    s2 = cv2.warpAffine(status.astype(np.uint8), M, borderValue=255, **near)
    return img2, (x2.astype(np.float64), y2.astype(np.float64), s2)


def run_variant(name, make, field, way, mirror_unknown=False) -> dict:
    img, truth, _true = make()
    img, truth = moved(img, truth, way)
    t0 = time.perf_counter()
    row = {"frame": name, "way": way}
    try:
        size = (img.shape[1], img.shape[0])
        feats = None if size == tuple(REF.image_size) and not mirror_unknown else find_features(img, None)
        base = REF if feats is None else base_for_frame(size, feats)
        opts = pipeline.Options(fields=(field,), mirror_unknown=mirror_unknown)
        res = pipeline.calibrate(img, base, compute_map=False, options=opts, features_uncalibrated=feats)
    except (StepError, NoMirrorError) as exc:
        return {**row, "verdict": "error", "outcome": "error", "error": str(exc)[:160],
                "seconds": round(time.perf_counter() - t0, 1)}
    rows = evaluate.map_error_by_distance(res.calib, *truth, radii_mm=RANGES_MM[:3])
    return {**row, "verdict": res.verdict.status, "outcome": outcome(rows), "reasons": res.verdict.reasons,
            "seconds": round(time.perf_counter() - t0, 1),
            "median_mm": [round(r["median_mm"], 1) for r in rows],
            "res_mm": [round(r["resolution_mm_per_px"], 1) for r in rows]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", type=int, default=4, help="catamap renders beside the six independent frames")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--only", help="comma-separated frame names (indep0, render02, ...)")
    ap.add_argument("--ways", default=",".join(WAYS[1:]), help="comma-separated transforms (none comes first always)")
    ap.add_argument("--mirror-unknown", action="store_true",
                    help="calibrate as --mirror unknown does (no base, the mirror's profile fitted)")
    ap.add_argument("--json", help="also write the rows as JSON")
    args = ap.parse_args(argv)
    ways = ["none"] + [w for w in args.ways.split(",") if w and w != "none"]
    for w in ways:
        affine_for(w, (640, 480))
    only = set(args.only.split(",")) if args.only else None
    cases = list(independent_cases()) + list(rendered_cases(args.renders, args.seed))
    rank = {"half": 0, "res": 1, "bad": 2, "error": 3}
    results, worse = [], 0
    print("frame     transform  verdict   true   time   median mm at 1, 2, 3 m (resolution)        1 m change")
    for name, make, field, _desc in cases:
        if only is not None and name not in only:
            continue
        first = None
        for way in ways:
            r = run_variant(name, make, field, way, args.mirror_unknown)
            results.append(r)
            if way == "none":
                first = r
            if r["verdict"] == "error":
                print(f"{name:9s} {way:10s} error     {'':5s} {r['seconds']:5.1f}s  {r['error']}")
            else:
                errs = "  ".join(f"{m:6.1f} ({s:4.1f})" for m, s in zip(r["median_mm"], r["res_mm"]))
                d1 = (r["median_mm"][0] - first["median_mm"][0]) if first.get("median_mm") else math.nan
                print(f"{name:9s} {way:10s} {r['verdict']:9s} {r['outcome']:5s} {r['seconds']:5.1f}s  {errs}"
                      f"   {d1:+6.1f}")
                if r["verdict"] != "good":
                    print(f"{'':20s} why: {'; '.join(r['reasons'])[:160]}")
            if way != "none" and rank[r["outcome"]] > rank[first["outcome"]]:
                worse += 1
            sys.stdout.flush()
    _print_table(results)
    moved_rows = [r for r in results if r["way"] != "none"]
    print(f"{worse} of {len(moved_rows)} moved frames came out worse than their original "
          f"(half < res < bad < error)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
