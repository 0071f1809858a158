"""The features and the heading on many random knocks, beyond the bench's
eight (accuracy only, no timing):

    python bench/features_wide.py [N]      # knocks 1..N (default 40)

Each knock (catamap.knock.random_knock(reference, seed), the ``knocked``
scene, default noise) goes through the automatic mode and through the
automatic mode with the field-line fit; per knock one JSON line with the
errors against the renderer's truth, then a summary line: how many knocks
meet each of issue 4's targets and the worst error.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from catamap import autocal, calib as calib_mod, knock, render
from catamap.field import load_field

TARGETS = {"rim_center_px": 0.3, "rim_radius_px": 0.3, "lens_center_px": 0.5, "post_angle_deg": 0.5,
           "heading_deg": 0.5, "heading_after_field_fit_deg": 0.5}


def _angle(a):
    return abs((a + 180.0) % 360.0 - 180.0)


def main(n: int) -> None:
    ref = calib_mod.reference()
    field = load_field(render.load_scene("knocked").field)
    rows = []
    for seed in range(1, n + 1):
        img, truth = render.render(knock.random_knock(ref, seed), "knocked")
        res = autocal.calibrate(img, ref, compute_map=False)
        d = autocal.features_dict(res.features, res.parameters)
        e = {"seed": seed,
             "rim_center_px": float(np.hypot(*(np.array(d["rim"]["center_px"]) - truth["rim_center_px"]))),
             "rim_radius_px": abs(d["rim"]["radius_px"] - truth["rim_radius_px"]),
             "lens_center_px": float(np.hypot(*(np.array(d["lens"]["center_px"]) - truth["lens_center_px"]))),
             "heading_deg": _angle(d["body"]["heading_deg"] - truth["heading_deg"])}
        got = np.sort([p["angle_deg"] for p in d["posts"]])
        want = np.sort(truth["post_angles_deg"])
        e["post_angle_deg"] = float(np.max(np.abs((got - want + 180) % 360 - 180))) if got.size == want.size \
            else float("inf")
        m, tm = res.mask, truth["mask"]
        e["mask_iou"] = float(((m == 1) & (tm == 1)).sum() / ((m == 1) | (tm == 1)).sum())
        rf = autocal.calibrate(img, ref, compute_map=False, field_model=field)
        df = autocal.features_dict(rf.features, rf.parameters)
        e["heading_after_field_fit_deg"] = _angle(df["body"]["heading_deg"] - truth["heading_deg"])
        rows.append(e)
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in e.items()}), flush=True)
    summary = {k: {"within_target": int(sum(r[k] < t for r in rows)), "of": len(rows),
                   "worst": round(max(r[k] for r in rows), 4), "target": t} for k, t in TARGETS.items()}
    summary["mask_iou"] = {"lowest": round(min(r["mask_iou"] for r in rows), 4), "target": 0.98}
    print(json.dumps({"summary": summary}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
