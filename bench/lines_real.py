"""Field-line pixels on frames catamap did not make, old detector against new.

Prints, per frame, for the legacy detector (the carpet must be green,
G - max(R, B) > 6, as at commit 47420a0) and the current one (the carpet's
colour learned from the frame): the recall, the off-line share, the count
and the time.

- The NuBot robot-1 frames (../shared/data/real): recall = share of the
  team's hand-picked white pixels (nubot-robot1-whites.txt, picked in frame
  a) within 1.5 px of a detected pixel, over all of them and over those the
  mask lets the detector see (the mask of find_features hides the lens and
  the robot, where the centre circle lies in this frame); off-line = share of
  detections more than 3 px from every white pixel (the whites are not
  exhaustive: look at the overlay, written with --overlay DIR).  Frame b is
  another view: its figures against frame a's whites are only indicative.
  The grey ring-mat frame (cnc-carpet-rings.png): the count only.
- The independent frames (../shared/data/independent): truth = msl2008's
  line centres projected through synthN.yaml at the pose of cases.json;
  recall = share of the pixels of the visible truth points (1 cm apart,
  inside the mask) within 1.5 px of a detection; off-line = share of detections whose
  ground point (traced with the true calibration) is more than 100 mm from
  every line centre.
- catamap renders (same measures with the renderer's truth): the reference
  green carpet, a teal carpet, the poor-light scene, JPEG at quality 70, the
  teal frame as grey (2-D and three equal channels), and shrunk to 461 px wide.

    python bench/lines_real.py [--overlay DIR]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from catamap.detect import lines as lines_mod
from catamap.detect.features import find_features
from catamap.detect.lines import LinePixels, detect_line_pixels
from catamap.detect.mask import mask_from_features
from catamap.model import calibration as calib_mod
from catamap.model import project
from catamap.synth import render
from catamap.synth.field import load_field, robot_from_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import read_image

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TEAL = [38, 96, 100]


def legacy_detect(image, mask):
    """The detector of commit 47420a0: ridges kept where the carpet on both
    sides is green (G - max(R, B) > 6)."""
    img, mask, u0, v0 = lines_mod._crop_to_mask(np.asarray(image), mask)
    H, W = img.shape[:2]
    rgb = img.astype(np.float32)
    L = lines_mod.luminance(img)
    ok = cv2.erode((mask > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    best, out = lines_mod._best_ridges(L, lines_mod.SCALES_PX, 6.0, ok, 0.0)
    vv, uu = np.nonzero((best > 0) & ok)
    nx, ny, sig = out["nx"][vv, uu], out["ny"][vv, uu], out["sigma"][vv, uu]
    uc, vc = uu + out["tu"][vv, uu], vv + out["tv"][vv, uu]
    keep = np.ones(uu.size, bool)
    if img.ndim == 3:
        green = rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2])
        chroma = rgb.max(axis=2) - rgb.min(axis=2)
        off = 2.2 * sig + 1.5
        lc = L[vv, uu]
        for sgn in (-1.0, 1.0):
            su = np.clip(np.rint(uc + sgn * off * nx), 0, W - 1).astype(int)
            sv = np.clip(np.rint(vc + sgn * off * ny), 0, H - 1).astype(int)
            keep &= (green[sv, su] > 6) & ok[sv, su] & (lc > L[sv, su] + 8)
        keep &= chroma[vv, uu] < 0.6 * lc + 20
    n = int(keep.sum())
    return LinePixels(uc[keep] + u0, vc[keep] + v0, best[vv, uu][keep], sig[keep],
                      np.c_[nx[keep], ny[keep]], np.ones(n))


def _timed(fn, image, mask):
    t0 = time.perf_counter()
    lp = fn(image, mask)
    return lp, (time.perf_counter() - t0) * 1000


def _mask_of(image):
    d = find_features(image).to_dict()
    return mask_from_features(d["image_size_px"], d)


def _overlay(path, image, mask, lp, truth_px=None):
    o = image.copy() if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    o = cv2.cvtColor(o, cv2.COLOR_RGB2BGR)
    o[mask == 0] //= 3
    if truth_px is not None:
        t = np.rint(truth_px).astype(int)
        o[t[:, 1], t[:, 0]] = (255, 128, 0)
    o[np.rint(lp.v_px).astype(int), np.rint(lp.u_px).astype(int)] = (0, 0, 255)
    cv2.imwrite(str(path), cv2.resize(o, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST))


def real_rows(overlay=None):
    """The NuBot frames against the team's whites."""
    whites = np.loadtxt(DATA / "real" / "nubot-robot1-whites.txt")
    rows = []
    for tag in ("a", "b"):
        img = read_image(DATA / "real" / f"nubot-robot1-field-{tag}.png")
        mask = _mask_of(img)
        seen = cv2.erode(mask, np.ones((5, 5), np.uint8))[whites[:, 1].astype(int), whites[:, 0].astype(int)] > 0
        for name, fn in (("legacy", legacy_detect), ("new", detect_line_pixels)):
            lp, ms = _timed(fn, img, mask)
            P = np.c_[lp.u_px, lp.v_px]
            dw = cKDTree(P).query(whites)[0] if len(P) else np.full(len(whites), np.inf)
            off = float((cKDTree(whites).query(P)[0] > 3).mean()) if len(P) else 0.0
            rows.append({"frame": f"nubot-{tag}", "detector": name, "recall": round(float((dw <= 1.5).mean()), 3),
                         "recall_in_mask": round(float((dw[seen] <= 1.5).mean()), 3),
                         "off_line": round(off, 3), "count": len(lp), "ms": round(ms, 1)})
            if overlay:
                _overlay(Path(overlay) / f"nubot-{tag}-{name}.png", img, mask, lp, whites if tag == "a" else None)
    # the grey ring-mat frame: no hand-picked truth, the count (and the overlay)
    img = read_image(DATA / "real" / "cnc-carpet-rings.png")
    mask = _mask_of(img)
    for name, fn in (("legacy", legacy_detect), ("new", detect_line_pixels)):
        lp, ms = _timed(fn, img, mask)
        rows.append({"frame": "cnc-rings-grey", "detector": name, "recall": float("nan"), "off_line": float("nan"),
                     "count": len(lp), "ms": round(ms, 1)})
        if overlay:
            _overlay(Path(overlay) / f"cnc-rings-{name}.png", img, mask, lp)
    return rows


def truth_row(frame, detector, truth_px, lp, ms):
    """Recall against truth points (N, 2) px, 1 cm apart on the lines' centres
    (share of their pixels within 1.5 px of a detection), and the off-line
    share of ``lp`` (detections more than 3 px from every truth point: a far
    line's pixel spans hundreds of mm, so the measure is in pixels)."""
    P = np.c_[lp.u_px, lp.v_px]
    recall = off = 0.0
    if len(P) and len(truth_px):
        # one truth point per pixel: points 1 cm apart crowd far lines' pixels
        recall = float((cKDTree(P).query(np.unique(np.rint(truth_px), axis=0))[0] <= 1.5).mean())
        off = float((cKDTree(truth_px).query(P)[0] > 3.0).mean())
    return {"frame": frame, "detector": detector, "recall": round(recall, 3), "off_line": round(off, 3),
            "count": len(lp), "ms": round(ms, 1)}


def _visible_truth(calib, pose, field, mask, step_mm=10.0):
    pf = field.sample_centre_points(step_mm)
    xr, yr = robot_from_field(pose, pf[:, 0], pf[:, 1])
    u, v, st = project.pixel_from_ground(calib, xr, yr)
    H, W = mask.shape
    ok = (st == 0) & (u >= 0) & (v >= 0) & (u <= W - 1) & (v <= H - 1)
    u, v = u[ok], v[ok]
    inner = cv2.erode(mask, np.ones((5, 5), np.uint8))
    seen = inner[np.rint(v).astype(int), np.rint(u).astype(int)] > 0
    return np.c_[u[seen], v[seen]]


def _both_detectors(name, img, mask, truth_px, overlay=None) -> list:
    """The legacy and the new detector on one frame against its truth pixels
    (rows of :func:`truth_row`), the new one's overlay if asked."""
    rows = []
    for det, fn in (("legacy", legacy_detect), ("new", detect_line_pixels)):
        lp, ms = _timed(fn, img, mask)
        rows.append(truth_row(name, det, truth_px, lp, ms))
        if overlay and det == "new":
            _overlay(Path(overlay) / f"{name}.png", img, mask, lp, truth_px)
    return rows


def independent_rows(overlay=None):
    """The six frames of the independent renderer against projected truth."""
    cases = json.loads((DATA / "independent" / "cases.json").read_text())
    field = load_field("msl2008")
    rows = []
    for name in sorted(cases):
        img = read_image(DATA / "independent" / f"{name}.png")
        calib = calib_mod.load(DATA / "independent" / f"{name}.yaml")
        x, y, h = cases[name]["pose"]
        pose = (x, y, np.radians(h))
        mask = _mask_of(img)
        truth_px = _visible_truth(calib, pose, field, mask)
        rows += _both_detectors(name, img, mask, truth_px, overlay)
    return rows


def rendered_frames():
    """(name, image, truth, scale) of catamap renders; ``scale`` < 1 for a
    frame shrunk after rendering (its truth is in the full frame's pixels)."""
    ref = calib_mod.reference()
    teal = load_scene("reference").replace(**{"carpet.rgb": TEAL})
    out = []
    img, tr = render.render(ref, "reference", line_step_mm=10.0)
    out.append(("render-green", img, tr, 1.0))
    img, tr = render.render(ref, teal, line_step_mm=10.0)
    out.append(("render-teal", img, tr, 1.0))
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    out.append(("render-teal-grey2d", grey, tr, 1.0))
    out.append(("render-teal-grey3ch", np.repeat(grey[..., None], 3, axis=2), tr, 1.0))
    small = cv2.resize(img, (461, int(round(img.shape[0] * 461 / img.shape[1]))), interpolation=cv2.INTER_AREA)
    out.append(("render-teal-461px", small, tr, 461 / img.shape[1]))
    jp = load_scene("reference").replace(**{"carpet.rgb": TEAL, "jpeg_quality": 70})
    img, tr = render.render(ref, jp, line_step_mm=10.0)
    out.append(("render-teal-jpeg70", img, tr, 1.0))
    img, tr = render.render(None, "poor-light", line_step_mm=10.0)
    out.append(("render-poor-light", img, tr, 1.0))
    return out


def rendered_rows(overlay=None):
    """catamap's renders against the renderer's truth."""
    rows = []
    for name, img, tr, scale in rendered_frames():
        mask = tr["mask"]
        # truth in this frame's pixels (pixel centres scale about -0.5)
        truth_px = (tr["line_points_px"] + 0.5) * scale - 0.5
        if scale != 1.0:
            mask = cv2.resize(mask, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
        rows += _both_detectors(name, img, mask, truth_px, overlay)
    return rows


def main(argv: list[str]) -> int:
    overlay = None
    if "--overlay" in argv:
        overlay = argv[argv.index("--overlay") + 1]
        Path(overlay).mkdir(parents=True, exist_ok=True)
    groups = [rendered_rows]
    if DATA.is_dir():
        groups = [real_rows, independent_rows, rendered_rows]
    else:
        print(f"# {DATA} not found: the real and independent frames are skipped")
    print(f"{'frame':22s} {'detector':8s} {'recall':>7s} {'in-mask':>7s} {'off-line':>8s} {'count':>6s} {'ms':>7s}")
    for group in groups:
        for r in group(overlay):
            seen = r.get("recall_in_mask", float("nan"))
            print(f"{r['frame']:22s} {r['detector']:8s} {r['recall']:7.3f} {seen:7.3f} {r['off_line']:8.3f}"
                  f" {r['count']:6d} {r['ms']:7.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
