"""Write docs/montage.png: rendered scenes next to the real images in
../shared/data/real, each labelled, so anyone can judge how close the look is.

    python scripts/montage.py [--out docs/montage.png] [--real DIR]

Rendered: the reference, knocked, lab and poor-light presets (default
supersampling, seeds from the presets).  Real: the NuBot lab frames and the
Kassel calibration-mat frame, when the folder is present (skipped with a
note otherwise).  Every tile is scaled to the same height.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from catamap.fileio import read_image, write_bytes_atomic  # noqa: E402
from catamap.render import render  # noqa: E402
from catamap.scene import load_scene  # noqa: E402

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
    for name in RENDERED:
        scene = load_scene(name)
        img, _ = render(scene.calibration or "reference", scene)
        top.append(tile(img, f"rendered: {name}"))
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
