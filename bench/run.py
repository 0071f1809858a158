"""catamap benchmarks: one JSON object per line on stdout.

Every ``bench/bench_*.py`` module exposes ``BENCHMARKS``, a list of dicts
``{"name": str, "run": callable, "baseline": callable | None,
"baseline_name": str, "target_ms": float | None, "repeat": int}``.  Each
benchmark and its baseline are timed in the same run (after one warm-up
call that also triggers compilation), and the median over ``repeat`` runs
is printed with the min and max.

    python bench/run.py            # all
    python bench/run.py map        # only names containing "map"
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(fn, repeat: int) -> list[float]:
    fn()  # warm-up: compilation, caches
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1000.0)
    return out


def load_benchmarks():
    sys.path.insert(0, str(HERE))
    for path in sorted(HERE.glob("bench_*.py")):
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        yield from mod.BENCHMARKS


def main(argv: list[str]) -> int:
    pattern = argv[0] if argv else ""
    for b in load_benchmarks():
        if pattern not in b["name"]:
            continue
        repeat = max(5, int(b.get("repeat", 7)))
        ts = timed(b["run"], repeat)
        rec = {"name": b["name"], "median_ms": round(statistics.median(ts), 3),
               "min_ms": round(min(ts), 3), "max_ms": round(max(ts), 3), "runs": repeat}
        if b.get("target_ms") is not None:
            rec["target_ms"] = b["target_ms"]
            rec["meets_target"] = rec["median_ms"] < b["target_ms"]
        if b.get("baseline") is not None:
            tb = timed(b["baseline"], max(5, int(b.get("baseline_repeat", repeat))))
            rec["baseline"] = b.get("baseline_name", "baseline")
            rec["baseline_median_ms"] = round(statistics.median(tb), 3)
            rec["speedup"] = round(rec["baseline_median_ms"] / rec["median_ms"], 2)
        for k, v in (b.get("extra") or (lambda: {}))().items():
            rec[k] = v
        print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
