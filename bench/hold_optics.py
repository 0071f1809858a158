"""``calibrate --hold-optics`` on rendered frames with truth.

Each case is a knocked robot (the knocked preset, random knocks of MODEL.md's
ranges) on the knocked scene, rendered by catamap's renderer.  The base is
the TRUE calibration with what a knock or a new mounting moves reset to
nominal (hmf 680 mm, ground tilt 0, robot centre 0, spin 0), as the optics
from boards seen through the mirror would be.  The field-line fit runs once
with --hold-optics and once without; the bench prints the distance-map error
against the true map (median / 95th percentile, mm, at 1, 2, 3, 5 m) beside
half the resolution there, and the independent renderer's frames
(../shared/data/independent, their synthN.yaml as the optics' truth) the same
way when the data is there, also with their true heading given (--heading-deg),
which takes the spin off the body's front.

Environment: CATAMAP_BENCH_KNOCKS (random knocks, default 4).
"""

import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate import evaluate, pipeline
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model.mounting import turned_about_axis
from catamap.model.presets import knocked_preset, random_knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene

N_RANDOM = int(os.environ.get("CATAMAP_BENCH_KNOCKS", "4"))
SCENE = load_scene("knocked")
REF = calib_mod.reference()
INDEPENDENT = Path(__file__).resolve().parents[2] / "shared" / "data" / "independent"
MOUNTING = {"ground.mirror_height_mm": 680.0, "ground.tilt_deg": [0.0, 0.0], "robot.center_offset_mm": [0.0, 0.0]}


def optics_base(true: calib_mod.Calibration) -> calib_mod.Calibration:
    """The true calibration with the mounting (ground, robot centre) reset to nominal and the camera and
    mirror turned about the axis by minus the true spin: optics from boards know the spin only up to such
    a turn (catamap.model.mounting)."""
    return turned_about_axis(true.with_values(MOUNTING), -true.camera.ccd_rotation_deg[0])


def run_case(img: np.ndarray, truth_xy: tuple, true: calib_mod.Calibration, field,
             heading_deg: float | None = None) -> dict:
    """Both runs on one frame: {"held" | "free": {"rows": map errors, "ms": time}}."""
    base = optics_base(true)
    out = {}
    for name, hold in (("held", True), ("free", False)):
        t0 = time.perf_counter()
        res = pipeline.calibrate(img, base, compute_map=False,
                                 options=pipeline.Options(fields=(field,), hold_optics=hold,
                                                          heading_deg=heading_deg))
        ms = (time.perf_counter() - t0) * 1000
        rows = evaluate.map_error_by_distance(res.calib, *truth_xy)
        out[name] = {"rows": rows, "ms": ms, "verdict_ok": res.verdict.ok,
                     "hmf": res.calib.ground.mirror_height_mm, "true_hmf": true.ground.mirror_height_mm}
    return out


def rendered_cases():
    """(name, image, (x, y, status) truth, true calibration, field) of catamap's own renders."""
    rng = np.random.default_rng(2026)
    trues = [("preset", knocked_preset())] + [(f"random{k}", random_knock(REF, rng)) for k in range(N_RANDOM)]
    field = load_field(SCENE.field)
    for name, true in trues:
        img, t = render.render(true, SCENE)
        yield name, img, (t["x_mm"], t["y_mm"], t["status"]), true, field, None


def independent_cases():
    """The independent renderer's frames: their true calibration's map is the truth; each
    once with the spin from the body, once with the true heading given (cases.json)."""
    if not (INDEPENDENT / "cases.json").exists():
        print(f"no {INDEPENDENT}: the independent frames are skipped")
        return
    cases = json.loads((INDEPENDENT / "cases.json").read_text())
    field = load_field("msl2008")
    for png in sorted(INDEPENDENT.glob("*.png")):
        yml = INDEPENDENT / (png.stem + ".yaml")
        if not yml.exists():
            continue
        true = calib_mod.load(yml)
        m = compute_map(true)
        img = cv2.cvtColor(cv2.imread(str(png), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        yield f"independent/{png.stem}", img, (m.x_mm, m.y_mm, m.status), true, field, None
        yield f"independent/{png.stem}+heading", img, (m.x_mm, m.y_mm, m.status), true, field, \
            cases[png.stem]["pose"][2]


def _line(name, res):
    cells = []
    for key in ("held", "free"):
        cells.append(" ".join(f"{r['median_mm']:5.1f}/{r['p95_mm']:5.1f}" for r in res[key]["rows"]))
    half = " ".join(f"{0.5 * r['resolution_mm_per_px']:5.1f}" for r in res["held"]["rows"])
    return f"{name:<22} held {cells[0]} | free {cells[1]} | half res {half}"


def main():
    out = {}
    print("median/p95 mm at 1, 2, 3, 5 m; --hold-optics (held) and without (free), the same base")
    for gen in (rendered_cases(), independent_cases()):
        for name, img, truth, true, field, heading in gen:
            res = run_case(img, truth, true, field, heading)
            out[name] = res
            print(_line(name, res), flush=True)
    meets = {k: {key: all(r["median_mm"] < 0.5 * r["resolution_mm_per_px"] for r in v[key]["rows"][:3])
                 for key in ("held", "free")} for k, v in out.items()}
    print(json.dumps({"median_below_half_resolution_1_2_3m": meets}, indent=1))


if __name__ == "__main__":
    main()
