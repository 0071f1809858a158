"""Write docs/montage.png: rendered scenes next to the real images in
../shared/data/real, each labelled, so anyone can judge how close the look is.

    python scripts/montage.py [--out docs/montage.png] [--real DIR]

Rendered: the reference, knocked, lab and poor-light presets (default
supersampling, seeds from the presets).  Real: the NuBot lab frames and the
Kassel calibration-mat frame, when the folder is present (skipped with a
note otherwise).  Every tile is scaled to the same height.  Prints, per rendered scene, the
render time (4 samples a pixel, truth included), the number of line-centre
truth points, their largest distance from a field line when traced back
through the core model, the share of unmasked pixels, the rim radius, the
heading and the posts' angular widths.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from catamap.model.trace import ground_from_pixel  # noqa: E402
from catamap.synth.field import field_from_robot, load_field  # noqa: E402
from catamap.synth.render import render, resolve_calibration  # noqa: E402
from catamap.synth.scene import load_scene  # noqa: E402
from catamap.util.fileio import read_image, write_bytes_atomic  # noqa: E402

TILE_H = 185
RENDERED = ("reference", "knocked", "lab", "poor-light")
REAL = (("nubot-robot1-field-a.png", "real: NuBot lab field"),
        ("nubot-robot1-field-b.png", "real: NuBot lab field (b)"),
        ("cnc-carpet-rings.png", "real: Kassel ring mat"))


def tile(img: np.ndarray, label: str) -> np.ndarray:
    h, w = img.shape[:2]
    t = cv2.resize(img, (int(round(w * TILE_H / h)), TILE_H), interpolation=cv2.INTER_AREA)
    cv2.rectangle(t, (0, 0), (t.shape[1], 20), (0, 0, 0), -1)
    cv2.putText(t, label, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return t


def line_error_mm(calib, truth) -> float:
    """Largest distance from a line (mm) of the line-centre truth points,
    traced back through the core model from their truth pixels."""
    f = load_field(truth["field_name"])
    uv = truth["line_points_px"]
    x, y, st = ground_from_pixel(calib, uv[:, 0], uv[:, 1])
    X, Y = field_from_robot(truth["pose"], x, y)
    return float(np.max(f.distance_to_lines(X, Y)))


def row(tiles, width):
    out = np.zeros((TILE_H, width, 3), np.uint8)
    x = 0
    for t in tiles:
        out[:, x:x + t.shape[1]] = t
        x += t.shape[1] + 4
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "montage.png"))
    ap.add_argument("--real", default=str(ROOT.parent / "shared" / "data" / "real"))
    args = ap.parse_args(argv)
    top = []
    print(f"{'scene':<11} {'time_s':>6} {'line_pts':>8} {'max_err_mm':>10} {'mask_%':>6} "
          f"{'rim_px':>7} {'heading':>7}  post widths (deg)")
    for name in RENDERED:
        scene = load_scene(name)
        calib = resolve_calibration(scene.calibration or "reference")
        t0 = time.perf_counter()
        img, truth = render(calib, scene)
        dt = time.perf_counter() - t0
        top.append(tile(img, f"rendered: {name}"))
        print(f"{name:<11} {dt:>6.2f} {len(truth['line_points_px']):>8} {line_error_mm(calib, truth):>10.2e} "
              f"{100 * truth['mask'].mean():>6.1f} {truth['rim_radius_px']:>7.2f} {truth['heading_deg']:>7.2f}  "
              + " ".join(f"{w:.2f}" for w in truth["post_widths_deg"]))
    bottom = []
    real = Path(args.real)
    for fname, label in REAL:
        p = real / fname
        if p.exists():
            bottom.append(tile(read_image(p), label))
    if not bottom:
        print(f"note: no real images at {real}; the montage shows rendered scenes only")
    width = max(sum(t.shape[1] + 4 for t in r) for r in (top, bottom) if r)
    rows = [row(top, width)] + ([row(bottom, width)] if bottom else [])
    montage = np.vstack([np.vstack([r, np.zeros((4, width, 3), np.uint8)]) for r in rows])
    # PNG at maximum compression; the colours are reduced to 5 bits a channel
    # so the file stays small (docs pictures: under ~300 KB)
    small = (montage & 0xF8) | (montage >> 5)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    write_bytes_atomic(args.out, buf.tobytes())
    print(f"wrote {args.out} ({montage.shape[1]} x {montage.shape[0]} px, "
          f"{Path(args.out).stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
