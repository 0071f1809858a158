"""Start-up benchmarks (see bench/run.py): the command as a user runs it, in
a fresh interpreter each time, against ``python -c "import numpy"`` (the
floor of any numpy program) in the same run.

``startup_version``, ``startup_help``: ``python -m catamap --version`` /
``--help``, which import neither numba nor OpenCV nor scipy.
``startup_trace_one_pixel``: ``python -m catamap trace reference 320 100``
(a few pixels: the kernels run as Python, catamap.cli.entry);
``startup_trace_one_pixel_compiled``: the same with ``NUMBA_DISABLE_JIT=0``,
the compiled kernels' cache warm (the warm-up run fills it).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile


def _run(*args: str, env: dict | None = None):
    def go():
        # from a neutral directory: ``-m`` puts the working directory first on sys.path, before PYTHONPATH
        subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       cwd=tempfile.gettempdir(), env=None if env is None else {**os.environ, **env})
    return go


_NUMPY = _run("-c", "import numpy")

BENCHMARKS = [
    {"name": "startup_version", "run": _run("-m", "catamap", "--version"), "repeat": 7,
     "baseline": _NUMPY, "baseline_name": "python -c 'import numpy'"},
    {"name": "startup_help", "run": _run("-m", "catamap", "--help"), "repeat": 7,
     "baseline": _NUMPY, "baseline_name": "python -c 'import numpy'"},
    {"name": "startup_trace_one_pixel", "run": _run("-m", "catamap", "trace", "reference", "320", "100"),
     "target_ms": 500.0, "repeat": 7, "baseline": _NUMPY, "baseline_name": "python -c 'import numpy'"},
    {"name": "startup_trace_one_pixel_compiled",
     "run": _run("-m", "catamap", "trace", "reference", "320", "100", env={"NUMBA_DISABLE_JIT": "0"}),
     "repeat": 7, "baseline": _NUMPY, "baseline_name": "python -c 'import numpy'"},
]
