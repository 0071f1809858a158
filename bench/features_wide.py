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
from pathlib import Path

from catamap.calibrate import pipeline
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_features import feature_errors  # noqa: E402

TARGETS = {"rim_center_px": 0.3, "rim_radius_px": 0.3, "lens_center_px": 0.5, "post_angle_deg": 0.5,
           "heading_deg": 0.5, "heading_after_field_fit_deg": 0.5}


def main(n: int) -> None:
    ref = calib_mod.reference()
    field = load_field(load_scene("knocked").field)
    rows = []
    for seed in range(1, n + 1):
        img, truth = render.render(knock.random_knock(ref, seed), "knocked")
        e = {"seed": seed, **feature_errors(pipeline.calibrate(img, ref, compute_map=False), truth)}
        rf = pipeline.calibrate(img, ref, compute_map=False, field_model=field)
        e["heading_after_field_fit_deg"] = feature_errors(rf, truth)["heading_deg"]
        rows.append(e)
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in e.items()}), flush=True)
    summary = {k: {"within_target": int(sum(r[k] < t for r in rows)), "of": len(rows),
                   "worst": round(max(r[k] for r in rows), 4), "target": t} for k, t in TARGETS.items()}
    summary["mask_iou"] = {"lowest": round(min(r["mask_iou"] for r in rows), 4), "target": 0.98}
    print(json.dumps({"summary": summary}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
