"""Overlays of the features for people to judge, written to docs/:

    python scripts/features_figures.py

- features-nubot-a.png, features-nubot-b.png: the NuBot frames (rim, lens
  hole, posts none), with the team's ROI circle in white for comparison;
- features-carpet.png: the CNC carpet frame (three posts, robot top);
- features-rendered-reference.png, features-rendered-knocked.png: rendered
  robots (renderer's reference scene; random knock seed 3, double noise)
  with the true rim in white.
Real frames come from ../shared/data/real and are skipped when absent.
Every picture is kept under ~300 KB (PNG, halved where needed).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT))

from catamap.calibrate import pipeline
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.model import calibration as calib_mod
from catamap.report.overlay import overlay  # noqa: E402
from catamap.util.fileio import read_image, write_png  # noqa: E402


def _small(img: np.ndarray, limit: int = 300_000) -> np.ndarray:
    ok, buf = cv2.imencode(".png", img)
    while buf.nbytes > limit:
        img = cv2.resize(img, None, fx=0.8, fy=0.8, interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".png", img)
    return img


def _save(name: str, rgb: np.ndarray) -> None:
    out = _small(rgb)
    write_png(DOCS / name, out)
    print(f"wrote docs/{name} ({(DOCS / name).stat().st_size // 1000} KB)")


def real_frames() -> None:
    if not REAL.exists():
        print(f"skipped the real frames: {REAL} not found")
        return
    for src, name in (("nubot-robot1-field-a.png", "features-nubot-a.png"),
                      ("nubot-robot1-field-b.png", "features-nubot-b.png"),
                      ("cnc-carpet-rings.png", "features-carpet.png")):
        img = read_image(REAL / src)
        f = find_features(img)
        d = f.to_dict()
        ov = overlay(img, f, mask_from_features(d["image_size_px"], d))
        if src.startswith("nubot"):
            # the team's ROI (centre col 249, row 235, radius 239) in white
            cv2.circle(ov, (249 * 16, 235 * 16), 239 * 16, (255, 255, 255), 1, cv2.LINE_AA, 4)
        _save(name, ov)


def rendered_frames() -> None:
    try:
        from catamap.model import presets as knock
        from catamap.synth import render
    except ModuleNotFoundError:
        print("skipped the rendered frames: catamap.render not built")
        return
    ref = calib_mod.reference()
    for name, c, scene, noise in (("features-rendered-reference.png", ref, "reference", 1.0),
                                  ("features-rendered-knocked.png", knock.random_knock(ref, 3), "knocked", 2.0)):
        img, truth = render.render(c, scene, noise_scale=noise)
        res = pipeline.calibrate(img, ref, compute_map=False)
        ov = overlay(img, res.features, res.mask)
        u, v = truth["rim_center_px"]
        cv2.circle(ov, (int(round(u * 16)), int(round(v * 16))), int(round(truth["rim_radius_px"] * 16)),
                   (255, 255, 255), 1, cv2.LINE_AA, 4)
        _save(name, ov)


if __name__ == "__main__":
    DOCS.mkdir(exist_ok=True)
    real_frames()
    rendered_frames()
