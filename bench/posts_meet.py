"""Where the posts' images meet, against where each model of them puts it.

For each frame: how the posts are read (``detect.posts.posts_seen``:
"direct", "mirror" or neither), the largest distance from the found meeting
point to a post's centre line (``rim_lens.posts_miss_px``, px), and, where
the frame has a true calibration, the distance (px) from the found point to
the point predicted through the truth by the model of posts seen in the
mirror (``rim_lens.mirror_posts_meet``) and by the model of posts seen
directly (the image of the axis's direction).

Frames: the six of ``../shared/data/independent/`` (another renderer, posts
beyond the rim), the real CNC robot's frame of ``../shared/data/real/`` (no
truth: its distance from the found lens centre instead), and ``--frames``
catamap renders of ``bench/selfcal_stress.py``'s draw ``--seed``, once with
the posts as built (seen directly) and once with ``--posts-in-mirror``'s.

    python bench/posts_meet.py [--frames 34] [--seed 13]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import selfcal_stress  # noqa: E402  (the stress bench's draws)

from catamap.calibrate import rim_lens  # noqa: E402
from catamap.detect.features import find_features  # noqa: E402
from catamap.detect.posts import posts_seen  # noqa: E402
from catamap.model import calibration as calib_mod  # noqa: E402
from catamap.util.fileio import read_image  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def row(name: str, img: np.ndarray, true: calib_mod.Calibration | None) -> dict:
    f = find_features(img, calib_mod.reference() if true is not None else None)
    kind = posts_seen(f.posts)
    vp = rim_lens.posts_vanishing_point(f.posts or [])
    out = {"frame": name, "posts": len(f.posts or []), "seen": kind, "miss_px": None, "to_mirror_px": None,
           "to_direct_px": None, "to_lens_px": None}
    if vp is None:
        return out
    out["miss_px"] = rim_lens.posts_miss_px(f.posts, vp)
    out["to_lens_px"] = math.dist(vp, f.lens["center_px"])
    if true is not None:
        meet = rim_lens.mirror_posts_meet(true, rim_lens.mirror_post_azimuths(true, f.posts))
        direct = rim_lens.predict_rim_lens(true, with_vanishing=True)[5:7]
        out["to_mirror_px"] = None if meet is None else math.dist(vp, meet)
        out["to_direct_px"] = math.dist(vp, direct)
    return out


def frames(n: int, seed: int):
    for i in range(6):
        png = DATA / "independent" / f"synth{i}.png"
        if png.exists():
            yield f"indep{i}", read_image(png), calib_mod.load(str(png.with_suffix(".yaml")))
    cnc = DATA / "real" / "cnc-carpet-rings.png"
    if cnc.exists():
        yield "cnc", read_image(cnc), None
    for mirror in (False, True):
        for name, make, _field, _desc in selfcal_stress.rendered_cases(n, seed, posts_in_mirror=mirror):
            img, _truth, true = make()
            yield name + ("-in-mirror" if mirror else ""), img, true


def _fmt(x) -> str:
    return "    -" if x is None else f"{x:5.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=34, help="catamap renders of each kind")
    ap.add_argument("--seed", type=int, default=13)
    a = ap.parse_args(argv)
    print("frame               posts seen    miss px  to mirror-model px  to direct-model px  to lens centre px")
    rows = []
    for name, img, true in frames(a.frames, a.seed):
        r = row(name, img, true)
        rows.append(r)
        print(f"{name:20s} {r['posts']:4d} {str(r['seen']):7s} {_fmt(r['miss_px'])}  {_fmt(r['to_mirror_px']):>18s}  "
              f"{_fmt(r['to_direct_px']):>18s}  {_fmt(r['to_lens_px']):>17s}")
    print()
    for label, sel in (("independent", lambda r: r["frame"].startswith("indep")),
                       ("renders, posts as built",
                        lambda r: r["frame"].startswith("render") and "mirror" not in r["frame"]),
                       ("renders, posts in the mirror", lambda r: r["frame"].endswith("-in-mirror"))):
        rs = [r for r in rows if sel(r)]
        if not rs:
            continue
        kinds = {k: sum(r["seen"] == k for r in rs) for k in ("direct", "mirror", None)}
        miss = [r["miss_px"] for r in rs if r["miss_px"] is not None]
        right = [r["to_mirror_px"] if r["seen"] == "mirror" else r["to_direct_px"] for r in rs
                 if r["seen"] is not None and r["to_direct_px"] is not None]
        print(f"{label}: {len(rs)} frames, read direct {kinds['direct']} / mirror {kinds['mirror']} / neither "
              f"{kinds[None]}; lines' miss at most {max(miss, default=float('nan')):.2f} px; the found point from "
              f"the read kind's prediction at most {max((x for x in right if x is not None), default=float('nan')):.2f}"
              " px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
