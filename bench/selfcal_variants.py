"""Accuracy of the self-calibration variants that docs/selfcal.md and the
README quote beside bench_selfcal's single frames (accuracy only):

    python bench/selfcal_variants.py

- two frames of the knocked preset robot fitted jointly (the second at pose
  2500, 1500 mm, 120 degrees), against one;
- a rendered ring mat (rings at 1, 1.5, 2, 3, 4 m) around the knocked preset
  robot 89 mm off its centre: `catamap rings` from the reference
  calibration;
- a rendered ring mat (1, 1.5, 2, 2.5, 3, 4, 5 m) with no calibration given
  (`catamap rings --unknown-mirror`): the robot-frame map error, the
  distance from the rings' centre against the truth, and the error once
  rotated onto the truth about that centre (rings cannot give the azimuth).

One JSON line each: median (and 95th percentile) errors in mm at 1, 2, 3, 5 m.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from catamap.calibrate import evaluate, pipeline
from catamap.calibrate import rings as ringmat
from catamap.cli import main as cli
from catamap.detect.features import find_features
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import knocked_preset
from catamap.synth import render
from catamap.synth.field import field_from_robot, load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import write_png

RADII_MM = (1000, 2000, 3000, 5000)


def _mat(radii):
    return ("field: 1\nname: ring-mat\nlength_mm: 12000\nwidth_mm: 12000\nline_width_mm: 125\nborder_mm: 500\n"
            "circles:\n" + "".join(f"  - {{center_mm: [0, 0], outer_radius_mm: {r + 62.5}}}\n" for r in radii))


def _rows(calib, truth):
    return {f"{r['r_mm'] / 1000:.0f}m": [round(r["median_mm"], 1), round(r["p95_mm"], 1)]
            for r in evaluate.map_error_by_distance(calib, truth["x_mm"], truth["y_mm"], truth["status"])}


def two_frames():
    true, ref = knocked_preset(), calib_mod.reference()
    scene = load_scene("knocked")
    field = load_field(scene.field)
    a, truth = render.render(true, scene)
    b, _ = render.render(true, scene.replace(**{"pose.x_mm": 2500.0, "pose.y_mm": 1500.0, "pose.heading_deg": 120.0}))
    one = pipeline.calibrate(a, ref, compute_map=False, field_model=field)
    both = pipeline.calibrate(a, ref, compute_map=False, field_model=field, extra_images=[b])
    return {"variant": "two frames jointly (preset robot)", "one_frame_median_p95_mm": _rows(one.calib, truth),
            "two_frames_median_p95_mm": _rows(both.calib, truth)}


def mat_from_reference(tmp: Path):
    radii = (1000, 1500, 2000, 3000, 4000)
    (tmp / "mat.yaml").write_text(_mat(radii))
    scene = load_scene("knocked").replace(field=str(tmp / "mat.yaml"), **{"pose.x_mm": 80.0, "pose.y_mm": -40.0})
    img, truth = render.render(knocked_preset(), scene)
    write_png(tmp / "mat.png", img)
    calib_mod.reference().save(tmp / "ref.yaml")
    cli(["rings", str(tmp / "mat.png"), str(tmp / "ref.yaml"), "--radii-mm", ",".join(map(str, radii)),
         "-o", str(tmp / "rings.yaml")])
    return {"variant": "rendered ring mat, catamap rings from the reference calibration",
            "median_p95_mm": _rows(calib_mod.load(tmp / "rings.yaml"), truth)}


def mat_unknown_mirror(tmp: Path):
    radii = (1000, 1500, 2000, 2500, 3000, 4000, 5000)
    (tmp / "mat7.yaml").write_text(_mat(radii))
    scene = load_scene("knocked").replace(field=str(tmp / "mat7.yaml"), **{"pose.x_mm": 80.0, "pose.y_mm": -40.0})
    img, truth = render.render(knocked_preset(), scene)
    res = ringmat.calibrate_ring_mat(img, radii, find_features(img, None))
    vv, uu = np.nonzero(truth["status"] == 0)
    x, y, st = trace.ground_from_pixel(res.calib, uu.astype(float), vv.astype(float))
    Xe, Ye = field_from_robot(res.fit.poses[0], x, y)
    Ze = Xe + 1j * Ye
    Xt, Yt = field_from_robot(truth["pose"], truth["x_mm"][vv, uu], truth["y_mm"][vv, uu])
    Zt = Xt + 1j * Yt
    ok = (st == 0) & np.isfinite(Ze)
    rot = np.angle(np.sum(Zt[ok] * np.conj(Ze[ok])))
    Za = Ze * np.exp(1j * rot)
    r_true = np.hypot(truth["x_mm"][vv, uu], truth["y_mm"][vv, uu])
    out = {"variant": "rendered ring mat, catamap rings --unknown-mirror",
           "median_residual_px": round(res.fit.cost_px["median_px"], 3),
           "rotation_onto_truth_deg": round(float(np.degrees(rot)), 2),
           "robot_frame_map_median_p95_mm": _rows(res.calib, truth)}
    for key, err in (("range_from_rings_centre_median_mm", np.abs(np.abs(Ze) - np.abs(Zt))),
                     ("after_rotation_median_mm", np.abs(Za - Zt))):
        out[key] = {f"{R / 1000:.0f}m": round(float(np.median(err[ok & (np.abs(r_true - R) < 0.1 * R)])), 1)
                    for R in RADII_MM}
    return out


def main() -> None:
    print(json.dumps(two_frames()), flush=True)
    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(mat_from_reference(Path(d))), flush=True)
        print(json.dumps(mat_unknown_mirror(Path(d))), flush=True)


if __name__ == "__main__":
    sys.exit(main())
