"""The whole chain with other robots and people on the field.

A match field is never empty: other robots stand beside this one (often
touching it), people walk on the carpet, and the real NuBot frames show
people sitting on the lines. Each case is a random knock (MODEL.md's
ranges) at a random pose on a built-in field, rendered twice with the same
seed: once with the field empty and once with obstacles standing on it
(the scene's ``obstacles``: blocks that hide the lines behind them):

- ``robots``: one to four dark robots (450 to 520 mm wide, 700 to 800 mm
  tall) at 0.6 to 4 m;
- ``touching``: one robot against this one's body (5 to 40 mm of gap) and
  one or two more anywhere;
- ``people``: one to three people (350 to 450 mm wide, 1.6 to 1.8 m tall,
  any colour) at 0.8 to 3 m.

Each frame is calibrated as ``catamap calibrate FRAME --field F`` does,
with the reference as base (with ``--mirror-unknown`` as ``--mirror
unknown`` does: no base, the mirror's profile fitted). Per case: the verdict and the outcome against
the truth for the empty and the cluttered frame (half / res / bad as in
``bench/selfcal_stress.py``), their median map errors at 1, 2 and 3 m. Then
the verdict-against-outcome table of the cluttered frames and how many
outcomes got worse than the empty frame's.

    python bench/obstacles.py [--cases 12] [--seed 8] [--ways robots,touching,people] [--mirror-unknown]
                              [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selfcal_stress import REF, _pose, _print_table, _renderer, run_case  # noqa: E402

from catamap.model.presets import random_knock  # noqa: E402
from catamap.synth.field import BUILTIN_FIELDS, load_field  # noqa: E402
from catamap.synth.scene import load_scene  # noqa: E402

WAYS = ("robots", "touching", "people")
RANK = {"half": 0, "res": 1, "bad": 2, "error": 3}


def _block_at(pose, dist_mm, bearing_rad, size, height, rgb) -> dict:
    return {"x_mm": pose["x_mm"] + dist_mm * math.cos(bearing_rad),
            "y_mm": pose["y_mm"] + dist_mm * math.sin(bearing_rad),
            "size_mm": size, "height_mm": height, "rgb": rgb}


def _robot(rng, pose, dist_mm) -> dict:
    return _block_at(pose, dist_mm, rng.uniform(0, 2 * math.pi), float(rng.uniform(450, 520)),
                     float(rng.uniform(700, 800)), [int(c) for c in rng.integers(18, 45, 3)])


def obstacles(rng, way: str, pose: dict, robot_radius_mm: float) -> list:
    """The obstacles of ``way`` around a robot at ``pose``."""
    if way == "robots":
        return [_robot(rng, pose, float(rng.uniform(600, 4000))) for _ in range(int(rng.integers(1, 5)))]
    if way == "touching":
        size = float(rng.uniform(450, 520))
        # the block's face (not its corner) towards this robot, 5 to 40 mm from its body
        bearing = rng.choice([0.0, 0.5, 1.0, 1.5]) * math.pi + rng.uniform(-0.3, 0.3)
        gap = float(rng.uniform(5, 40))
        dist = (robot_radius_mm + gap + size / 2) / max(abs(math.cos(bearing)), abs(math.sin(bearing)))
        out = [_block_at(pose, dist, bearing, size, float(rng.uniform(700, 800)), [25, 25, 28])]
        return out + [_robot(rng, pose, float(rng.uniform(900, 4000))) for _ in range(int(rng.integers(1, 3)))]
    if way == "people":
        return [_block_at(pose, float(rng.uniform(800, 3000)), rng.uniform(0, 2 * math.pi),
                          float(rng.uniform(350, 450)), float(rng.uniform(1600, 1800)),
                          [int(c) for c in rng.integers(20, 230, 3)]) for _ in range(int(rng.integers(1, 4)))]
    raise ValueError(f"--ways: expected {', '.join(WAYS)}, got {way!r}")


def cases(n: int, seed: int, ways: list[str]):
    """(name, empty case, cluttered case) of selfcal_stress's run_case form."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        way = ways[k % len(ways)]
        field_name = BUILTIN_FIELDS[k % len(BUILTIN_FIELDS)]
        field = load_field(field_name)
        true = random_knock(REF, rng)
        pose = _pose(rng, field, "anywhere")
        scene = load_scene("knocked").replace(field=field_name, pose=pose, seed=int(rng.integers(1, 10_000)))
        obs = obstacles(rng, way, pose, scene.robot["radius_mm"])
        desc = f"{field_name}, {way} x{len(obs)} ({pose['x_mm']:.0f}, {pose['y_mm']:.0f}, {pose['heading_deg']:.0f})"
        name = f"case{k:02d}"
        yield (name, (f"{name}-empty", _renderer(true, scene, 1.0), field, desc),
               (f"{name}-{way}", _renderer(true, scene.replace(obstacles=obs), 1.0), field, desc))


def _near(r: dict) -> str:
    if r["verdict"] == "error":
        return f"error: {r['error'][:60]}"
    return " / ".join(f"{e['median_mm']:.1f}" for e in r["errors"][:3]) + f" ({r['errors'][0]['res_mm']:.1f})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("--ways", default=",".join(WAYS))
    ap.add_argument("--mirror-unknown", action="store_true",
                    help="calibrate as --mirror unknown does: no base, the mirror's profile fitted")
    ap.add_argument("--json", help="also write the results as JSON")
    args = ap.parse_args(argv)
    ways = args.ways.split(",")
    for w in ways:
        if w not in WAYS:
            ap.error(f"--ways: expected some of {', '.join(WAYS)}, got {w!r}")
    print("case      empty: verdict outcome, median mm at 1/2/3 m (res at 1 m) | cluttered: the same")
    pairs, cluttered = [], []
    for name, empty, busy in cases(args.cases, args.seed, ways):
        a, b = run_case(*empty, mirror_unknown=args.mirror_unknown), run_case(*busy, mirror_unknown=args.mirror_unknown)
        pairs.append((a, b))
        cluttered.append(b)
        print(f"{name}  {a['verdict']:8s} {a['outcome']:5s} {_near(a):28s} | {b['verdict']:8s} {b['outcome']:5s} "
              f"{_near(b):28s} {b['desc']}")
        if b["verdict"] != "good":
            print(f"{'':9s}   why: {'; '.join(b.get('reasons') or [b.get('error', '')])[:200]}")
        sys.stdout.flush()
    table = _print_table(cluttered)
    worse = sum(RANK[b["outcome"]] > RANK[a["outcome"]] for a, b in pairs)
    print(f"{worse} of {len(pairs)} outcomes worse than the empty field's")
    if args.json:
        Path(args.json).write_text(json.dumps({"pairs": pairs, "table": table}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
