"""The body's front in the image against the renderer's truth, on the stress
draws' renders and their grey copies.

    python bench/body_fronts.py [--seeds 13:34,4242:30]

For each render of ``bench/selfcal_stress.py``'s draws (seed:frames) and its
grey copy, :func:`catamap.detect.features.find_features` from the
reference calibration: whether a front was found, and the image heading's
error (deg) against the truth's ``heading_deg``.  Prints per frame and, per
look (colour, grey), how many fronts were found, the median error and how
many are more than a degree off.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from selfcal_stress import REF, _degraded, rendered_cases  # noqa: E402

from catamap.detect.features import find_features  # noqa: E402


def _error_deg(body: dict, truth_deg: float) -> float | None:
    if not body or not body.get("front_found"):
        return None
    return abs((float(body["heading_deg"]) - truth_deg + 180.0) % 360.0 - 180.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="13:34,4242:30", help="comma-separated seed:frames draws")
    args = ap.parse_args()
    errors = {"colour": [], "grey": []}
    for spec in args.seeds.split(","):
        seed, n = (int(x) for x in spec.split(":"))
        for name, make, _, desc in rendered_cases(n, seed):
            img, _, _, truth = make(full=True)
            for look, im in (("colour", img), ("grey", _degraded(img, "grey"))):
                e = _error_deg(find_features(im, REF).body, float(truth["heading_deg"]))
                errors[look].append(e)
                print(f"{seed}-{name} {look:6s} {'no front' if e is None else f'{e:7.3f} deg'}  {desc}", flush=True)
    for look, es in errors.items():
        found = [e for e in es if e is not None]
        med = statistics.median(found) if found else float("nan")
        print(f"{look}: {len(found)} of {len(es)} fronts found, median error {med:.3f} deg, "
              f"{sum(e > 1.0 for e in found)} more than 1 degree off")


if __name__ == "__main__":
    main()
