"""What the independent renderer's robot top shows: its body read through
each frame's true calibration.

For each frame of ``../shared/data/independent/`` the features are found
through the true calibration, the robot-centre offset is zeroed, and the
body outline is read on the robot-top plane at the top's true depth (190 mm
below the mirror apex, per the data README) as catamap reads it
(``calibrate.body_plane.body_on_plane``): the circle's centre (mm), which
would be the true offset if the top were centred on the robot centre, and
the front's heading (deg), which would be 0 at the true spin.  Then:

- the centre against the true offset and the ground tilt's lever,
  h tan(tilt) with h = hmf - 190 mm: a least-squares fit
  centre = a * (-h tan tau_x, h tan tau_z) + b * offset + c;
- the front's heading against each knocked value: the correlation over
  the frames, and its ratio to ``ground.tilt_deg[1]``;
- the spin read from the front through the true calibration at the true
  depth and at the assumed 250 mm.

    python bench/independent_top.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from catamap.calibrate.body_plane import alpha_from_body, body_on_plane, post_exclusion
from catamap.detect.features import find_features
from catamap.model import calibration as calib_mod
from catamap.util.fileio import read_image

INDEPENDENT = Path(__file__).resolve().parents[2] / "shared" / "data" / "independent"
APEX_TO_TOP_MM = 190.0


def read_frame(i: int) -> dict:
    true = calib_mod.load(INDEPENDENT / f"synth{i}.yaml")
    feats = find_features(read_image(INDEPENDENT / f"synth{i}.png"), true)
    top = APEX_TO_TOP_MM - true.mirror.apex_height_mm
    ex = post_exclusion(feats)
    zeroed = true.with_values({"robot.center_offset_mm": [0.0, 0.0]})
    bp = body_on_plane(zeroed, feats.body["outline_px"], top, ex)
    spins = {}
    for depth in (top, 250.0):
        al = alpha_from_body(zeroed.with_values({"camera.ccd_rotation_deg[0]": 0.0}), feats.body["outline_px"], 4,
                             depth, ex)
        spins[depth] = None if al is None else al[0] - true.camera.ccd_rotation_deg[0]
    h = true.ground.mirror_height_mm - APEX_TO_TOP_MM
    tx, tz = (h * math.tan(math.radians(a)) for a in true.ground.tilt_deg)
    return {"frame": i, "true": true, "top_mm": top, "centre": (bp["cx"], bp["cy"]),
            "front_deg": (bp["front_deg"] + 180.0) % 360.0 - 180.0, "lever": (-tx, tz),
            "spin_err_true_depth": spins[top], "spin_err_250": spins[250.0]}


def main() -> int:
    if not INDEPENDENT.is_dir():
        print(f"no {INDEPENDENT}")
        return 1
    rows = [read_frame(i) for i in range(6) if (INDEPENDENT / f"synth{i}.png").exists()]
    print("frame  top mm  body centre mm     true offset mm     front deg  spin error deg (true depth / 250 mm)")
    for r in rows:
        off = r["true"].robot.center_offset_mm
        print(f"{r['frame']:5d}  {r['top_mm']:6.1f}  ({r['centre'][0]:6.1f}, {r['centre'][1]:6.1f})  "
              f"({off[0]:6.1f}, {off[1]:6.1f})  {r['front_deg']:9.3f}  "
              f"{r['spin_err_true_depth']:+.3f} / {r['spin_err_250']:+.3f}")
    knocked = [r for r in rows if any(r["lever"]) or any(r["true"].robot.center_offset_mm)]
    A, y = [], []
    for r in knocked:
        off = r["true"].robot.center_offset_mm
        A += [[r["lever"][0], off[0], 1.0, 0.0], [r["lever"][1], off[1], 0.0, 1.0]]
        y += [r["centre"][0], r["centre"][1]]
    sol, res, *_ = np.linalg.lstsq(np.array(A), np.array(y), rcond=None)
    rms = math.sqrt(float(res[0]) / len(y)) if len(res) else float("nan")
    print(f"\ncentre = {sol[0]:.3f} x lever + {sol[1]:.3f} x true offset + ({sol[2]:.2f}, {sol[3]:.2f}) mm, "
          f"residual {rms:.2f} mm over {len(knocked)} frames")
    front = np.array([r["front_deg"] for r in rows])
    print("front heading's correlation with each knocked value over the frames:")
    values = {
        "camera.ccd_rotation_deg[0..2]": [r["true"].camera.ccd_rotation_deg for r in rows],
        "ground.tilt_deg[0..1]": [r["true"].ground.tilt_deg for r in rows],
        "mirror.axis_offset_mm[0..1]": [r["true"].mirror.axis_offset_mm for r in rows],
        "camera.ccd_offset_mm[0..1]": [r["true"].camera.ccd_offset_mm for r in rows],
    }
    for name, vals in values.items():
        v = np.array(vals, float)
        cors = [float(np.corrcoef(v[:, j], front)[0, 1]) for j in range(v.shape[1])]
        print(f"  {name:30s} " + "  ".join(f"{c:+.3f}" for c in cors))
    tz = np.array([r["true"].ground.tilt_deg[1] for r in knocked])
    ratio = np.array([r["front_deg"] for r in knocked]) / tz
    print(f"front heading / ground.tilt_deg[1] on the knocked frames: {ratio.min():.2f} to {ratio.max():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
