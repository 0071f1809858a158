"""The whole chain on robots built otherwise than catamap's reference: a
lens housing that is black, not white; posts too thin to see (the mirror
held by a glass tube); both; a grey mount beyond the mirror's rim; a white
robot top; posts beyond the rim, seen in the mirror (1.6 rim radii from
the axis, 4 mm wide).

Each random knock (MODEL.md's ranges, the ``knocked`` scene) is rendered
as it is and with each build changed, and calibrated as ``catamap
calibrate FRAME --field F`` does with the reference as base.  Per knock and
build: the verdict, the median map error at 1 and 2 m against the truth
(with the resolution at 1 m), the rim's error (the larger of its centre's
and its radius's, px), the lens centre's error in the image (px;
on a black housing the mirror's centre shows the robot's dark top) and how
many posts were found.  Then, per build, how many runs were within half the
resolution at 1 m, within it, beyond it, and how many of those beyond it
exited 0 (good).

    python bench/robot_builds.py [--knocks 6] [--seed 3] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from catamap.calibrate import evaluate, pipeline
from catamap.calibrate.errors import StepError
from catamap.detect.errors import NoMirrorError
from catamap.model import calibration as calib_mod
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene

REF = calib_mod.reference()
DARK_LENS_RGB = [35, 35, 38]
THIN_POST_MM = 0.02
GREY_MOUNT_RGB = [120, 120, 120]
WHITE_TOP_RGB = [205, 205, 200]
MIRROR_POSTS = {"distance_mm": 1.6 * REF.mirror.rim_radius_mm, "width_mm": 4.0}


def builds(scene):
    """(name, scene) of each build."""
    dark = dict(scene.lens, rgb=DARK_LENS_RGB)
    thin = dict(scene.posts, width_mm=THIN_POST_MM)
    return [("as built", scene), ("black lens", scene.replace(lens=dark)),
            ("no posts", scene.replace(posts=thin)), ("both", scene.replace(lens=dark, posts=thin)),
            ("grey mount", scene.replace(mount_rgb=GREY_MOUNT_RGB)),
            ("white top", scene.replace(robot=dict(scene.robot, rgb=WHITE_TOP_RGB))),
            ("posts in mirror", scene.replace(posts=dict(scene.posts, **MIRROR_POSTS)))]


def run(img, truth, field) -> dict:
    try:
        res = pipeline.calibrate(img, REF, compute_map=False, field_model=field)
    except (StepError, NoMirrorError) as exc:
        return {"verdict": "error", "error": str(exc)[:120]}
    e = evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                       radii_mm=(1000.0, 2000.0))
    f = res.features
    lens = float(np.hypot(*(np.asarray(f.lens["center_px"]) - truth["lens_center_px"])))
    rim = max(float(np.hypot(*(np.asarray(f.rim["center_px"]) - truth["rim_center_px"]))),
              abs(float(f.rim["radius_px"]) - float(truth["rim_radius_px"])))
    return {"verdict": res.verdict.status, "rim_px": round(rim, 2), "median_1m_mm": round(e[0]["median_mm"], 1),
            "median_2m_mm": round(e[1]["median_mm"], 1), "res_1m_mm": round(e[0]["resolution_mm_per_px"], 1),
            "lens_px": round(lens, 1), "posts": len(f.posts or [])}


def outcome(r: dict) -> str:
    if r["verdict"] == "error":
        return "error"
    m, res = r["median_1m_mm"], r["res_1m_mm"]
    return "half" if m <= 0.5 * res else "res" if m <= res else "bad"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--knocks", type=int, default=6)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    scene = load_scene("knocked")
    field = load_field(scene.field)
    rng = np.random.default_rng(a.seed)
    rows = []
    for k in range(a.knocks):
        true = random_knock(REF, rng)
        cells = []
        for name, sc in builds(scene):
            img, truth = render.render(true, sc)
            r = dict(run(img, truth, field), knock=k, build=name)
            r["outcome"] = outcome(r)
            rows.append(r)
            cells.append(f"{name}: " + ("error" if r["verdict"] == "error" else
                                        f"{r['verdict']} {r['median_1m_mm']}/{r['median_2m_mm']} "
                                        f"({r['res_1m_mm']}) rim {r['rim_px']} lens {r['lens_px']} px, "
                                        f"{r['posts']} posts"))
        print(f"knock {k}: " + " | ".join(cells), flush=True)
    print()
    for name, _ in builds(scene):
        rs = [r for r in rows if r["build"] == name]
        n = {o: sum(r["outcome"] == o for r in rs) for o in ("half", "res", "bad", "error")}
        silent = sum(r["outcome"] == "bad" and r["verdict"] == "good" for r in rs)
        rims = [r["rim_px"] for r in rs if "rim_px" in r]
        print(f"{name:15s} half {n['half']}, within the resolution {n['res']}, beyond {n['bad']} "
              f"({silent} exit 0), errors {n['error']}; rim worst {max(rims, default=float('nan')):.2f} px")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
