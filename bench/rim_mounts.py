"""The mirror's rim whatever lies beyond it: the same frames with the mount
beyond the rim painted as other robots show it.

Real robots do not all have a black mount around the mirror: a grey or
silver holder, a housing lit from one side, a camera tube with texture.
Each frame here (the six of ``../shared/data/independent/``, catamap
renders of random knocks, and the real frames of ``../shared/data/real/``)
has every pixel beyond its rim (the truth's rim, 0.5 px out; on a real
frame the rim found on the frame as it is, 1 px out) painted: ``grey60``, ``grey120``,
``grey190`` (flat), ``gradient`` (60 to 200 across the frame: light from one
side) and ``texture`` (blurred noise, 40 to 200).  Then
``find_features(frame, None)`` (from the image alone, as ``catamap
calibrate`` with no base does) and ``find_features(frame, base)`` (with the
reference calibration as the first guess, where the size matches).

Per frame and way: the rim's centre and radius error (px), or the error.
Then how many were found within 2 px, found elsewhere (a silent wrong
circle), or not found.  With ``--calibrate``, the frames with a true map
(the independent frames and the renders) also go through the whole chain,
``catamap calibrate FRAME --field F --base reference``: the verdict and the
median map error at 1 and 2 m (and the resolution at 1 m).

    python bench/rim_mounts.py [--renders 6] [--seed 5] [--ways grey120,...] [--calibrate] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate import evaluate, pipeline
from catamap.calibrate.errors import StepError
from catamap.detect.errors import NoMirrorError
from catamap.detect.features import find_features
from catamap.maps.analysis import rim_in_image
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import read_image

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
REF = calib_mod.reference()
WAYS = ("none", "grey60", "grey120", "grey190", "gradient", "texture")
GOOD_PX = 2.0


def frames(n_renders: int, seed: int):
    """(name, image, (cu, cv, r) the rim, out-mask pad px, (true map, field) or None)."""
    for i in range(6):
        png = DATA / "independent" / f"synth{i}.png"
        if png.exists():
            true = calib_mod.load(DATA / "independent" / f"synth{i}.yaml")
            rim = rim_in_image(true)
            tm = compute_map(true)
            yield f"indep{i}", read_image(png), (*rim["center_px"], rim["radius_px"]), 0.5, \
                ((tm.x_mm, tm.y_mm, tm.status), load_field("msl2008"))
    rng = np.random.default_rng(seed)
    field = load_field(load_scene("knocked").field)
    for k in range(n_renders):
        img, truth = render.render(random_knock(REF, rng), "knocked")
        yield f"render{k:02d}", img, (*truth["rim_center_px"], truth["rim_radius_px"]), 0.5, \
            ((truth["x_mm"], truth["y_mm"], truth["status"]), field)
    for name in ("nubot-robot1-field-a", "nubot-robot1-field-b", "cnc-carpet-rings"):
        png = DATA / "real" / f"{name}.png"
        if png.exists():
            img = read_image(png)
            rim = find_features(img, None).rim
            yield name, img, (*rim["center_px"], rim["radius_px"]), 1.0, None


def painted(img: np.ndarray, circle, pad: float, way: str, rng: np.random.Generator) -> np.ndarray:
    """``img`` with every pixel beyond ``circle`` (+ ``pad`` px) painted ``way``."""
    if way == "none":
        return img
    H, W = img.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W]
    out = np.hypot(xx - circle[0], yy - circle[1]) > circle[2] + pad
    if way.startswith("grey"):
        fill = np.full((H, W), int(way[4:]), np.float32)
    elif way == "gradient":
        fill = 60.0 + 140.0 * xx / max(W - 1, 1)
    elif way == "texture":
        fill = cv2.GaussianBlur(rng.uniform(40, 200, (H, W)).astype(np.float32), (0, 0), 3)
    else:
        raise ValueError(f"unknown way {way!r}")
    im = img.copy()
    f8 = np.clip(fill, 0, 255).astype(np.uint8)
    if im.ndim == 2:
        im[out] = f8[out]
    else:
        im[out] = f8[out][:, None]
    return im


def run(img, circle, base) -> dict:
    try:
        rim = find_features(img, base).rim
    except NoMirrorError as exc:
        return {"found": False, "error": str(exc)[:120]}
    e = math.hypot(rim["center_px"][0] - circle[0], rim["center_px"][1] - circle[1])
    return {"found": True, "centre_px": round(e, 2), "radius_px": round(rim["radius_px"] - circle[2], 2)}


def calibrated(img, truth_map, field) -> dict:
    """The whole chain's verdict and median map errors at 1 and 2 m (mm)."""
    try:
        res = pipeline.calibrate(img, REF, compute_map=False, field_model=field)
    except (StepError, NoMirrorError) as exc:
        return {"verdict": "error", "error": str(exc)[:120]}
    e = evaluate.map_error_by_distance(res.calib, *truth_map, radii_mm=(1000.0, 2000.0))
    return {"verdict": res.verdict.status, "median_1m_mm": round(e[0]["median_mm"], 1),
            "median_2m_mm": round(e[1]["median_mm"], 1), "res_1m_mm": round(e[0]["resolution_mm_per_px"], 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--renders", type=int, default=6)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--ways", default=",".join(WAYS))
    ap.add_argument("--calibrate", action="store_true", help="also run the whole chain on frames with truth")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    ways = a.ways.split(",")
    rng = np.random.default_rng(1)
    rows, chain = [], []
    for name, img, circle, pad, truth in frames(a.renders, a.seed):
        size = (img.shape[1], img.shape[0])
        cells = []
        for way in ways:
            im = painted(img, circle, pad, way, rng)
            for guess, base in (("image", None), ("base", REF if size == tuple(REF.image_size) else None)):
                if guess == "base" and base is None:
                    continue
                r = dict(run(im, circle, base), frame=name, way=way, guess=guess)
                rows.append(r)
                cells.append(f"{way}/{guess}: " + (f"{r['centre_px']:.1f}/{r['radius_px']:+.1f}" if r["found"]
                                                   else "not found"))
            if a.calibrate and truth is not None:
                c = dict(calibrated(im, *truth), frame=name, way=way)
                chain.append(c)
                cells.append(f"{way}/chain: " + (c["verdict"] if c["verdict"] == "error" else
                                                 f"{c['verdict']} {c['median_1m_mm']}/{c['median_2m_mm']} "
                                                 f"({c['res_1m_mm']})"))
        print(f"{name:22s} " + " | ".join(cells), flush=True)
    good = sum(r["found"] and r["centre_px"] <= GOOD_PX and abs(r["radius_px"]) <= GOOD_PX for r in rows)
    wrong = sum(r["found"] and not (r["centre_px"] <= GOOD_PX and abs(r["radius_px"]) <= GOOD_PX) for r in rows)
    missing = sum(not r["found"] for r in rows)
    print(f"\n{len(rows)} runs: {good} within {GOOD_PX:g} px, {wrong} a wrong circle, {missing} not found")
    if chain:
        count = {v: sum(c["verdict"] == v for c in chain) for v in ("good", "doubtful", "error")}
        print(f"whole chain: {len(chain)} runs, {count['good']} good, {count['doubtful']} doubtful, "
              f"{count['error']} errors")
    if a.json:
        out = {"rows": rows, "chain": chain, "good": good, "wrong": wrong, "missing": missing}
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
