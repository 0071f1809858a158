"""catamap benchmarks: one JSON object per line on stdout.

Every ``bench/bench_*.py`` module exposes ``BENCHMARKS``, a list of dicts
``{"name": str, "run": callable, "baseline": callable | None,
"baseline_name": str, "target_ms": float | None, "repeat": int}``.  Each
benchmark and its baseline are timed in the same run (after one warm-up
call that also triggers compilation), and the median over ``repeat`` runs
is printed with the min and max.

    python bench/run.py            # all
    python bench/run.py map        # only names containing "map"
    python bench/run.py --threads 1 map   # the compiled kernels on one thread

Beside the wall-clock figures each record holds ``cpu_median_ms``, the
process's CPU time per run (all its threads): on a machine shared with other
work it is the steadier figure, and with ``--threads 1`` it is the work itself.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(fn, repeat: int) -> tuple[list[float], list[float]]:
    """Wall-clock and CPU times (ms) of ``repeat`` runs after a warm-up."""
    fn()  # warm-up: compilation, caches
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    return wall, cpu


def load_benchmarks():
    sys.path.insert(0, str(HERE))
    for path in sorted(HERE.glob("bench_*.py")):
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        yield from mod.BENCHMARKS


def main(argv: list[str]) -> int:
    argv = list(argv)
    if argv[:1] == ["--threads"]:
        import numba  # deferred: only this option needs it before the benchmarks load

        numba.set_num_threads(int(argv[1]))
        argv = argv[2:]
    pattern = argv[0] if argv else ""
    for b in load_benchmarks():
        if pattern not in b["name"]:
            continue
        repeat = max(5, int(b.get("repeat", 7)))
        ts, cs = timed(b["run"], repeat)
        rec = {"name": b["name"], "median_ms": round(statistics.median(ts), 3),
               "min_ms": round(min(ts), 3), "max_ms": round(max(ts), 3), "runs": repeat,
               "cpu_median_ms": round(statistics.median(cs), 3)}
        if b.get("target_ms") is not None:
            rec["target_ms"] = b["target_ms"]
            rec["meets_target"] = rec["median_ms"] < b["target_ms"]
        if b.get("baseline") is not None:
            tb, cb = timed(b["baseline"], max(5, int(b.get("baseline_repeat", repeat))))
            rec["baseline"] = b.get("baseline_name", "baseline")
            rec["baseline_median_ms"] = round(statistics.median(tb), 3)
            rec["speedup"] = round(rec["baseline_median_ms"] / rec["median_ms"], 2)
            rec["baseline_cpu_median_ms"] = round(statistics.median(cb), 3)
            rec["cpu_speedup"] = round(rec["baseline_cpu_median_ms"] / max(rec["cpu_median_ms"], 1e-6), 2)
        for k, v in (b.get("extra") or (lambda: {}))().items():
            rec[k] = v
        print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
