"""Start-up benchmarks (see bench/run.py): the command as a user runs it, in
a fresh interpreter each time, against ``python -c "import numpy"`` (the
floor of any numpy program) in the same run.

``startup_version``, ``startup_help``: ``python -m catamap --version`` /
``--help``, which import neither numba nor OpenCV nor scipy.
``startup_trace_one_pixel``: ``python -m catamap trace reference 320 100``
(a few pixels: the kernels run as Python, catamap.cli.entry);
``startup_trace_one_pixel_compiled``: the same with ``NUMBA_DISABLE_JIT=0``,
the compiled kernels' cache warm (the warm-up run fills it).

``command_boards_corners_vmr`` / ``_mei``: ``catamap boards --corners`` on
the shared OCamCalib sets (camera and mirror unknown; target 5 s), against
the same command with ``CATAMAP_WORKERS=0`` (no worker process: the fits in
one process) in the same run.  ``command_calibrate_unknown_mirror``:
``catamap calibrate`` of independent frame 3 with ``--mirror unknown``
(target 5 s at 640 x 480), against the same baseline.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path


def _run(*args: str, env: dict | None = None, ok: tuple = (0,)):
    def go():
        # from a neutral directory: ``-m`` puts the working directory first on sys.path, before PYTHONPATH
        with tempfile.TemporaryDirectory() as out:
            rc = subprocess.run([sys.executable, *(a.replace("{out}", out) for a in args)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tempfile.gettempdir(),
                                env=None if env is None else {**os.environ, **env}).returncode
        if rc not in ok:
            raise RuntimeError(f"{' '.join(args)}: exit {rc}")
    return go


SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
ONE_PROCESS = {"CATAMAP_WORKERS": "0"}


def _commands() -> list[dict]:
    """The whole commands with their worker process, against one process (the same run)."""
    out = []
    for name in ("vmr", "mei"):
        corners = SHARED / "ocamcalib" / name / "corners.json"
        if corners.exists():
            cmd = ("-m", "catamap", "boards", "--corners", str(corners), "-o", "{out}/o.yaml")
            out.append({"name": f"command_boards_corners_{name}", "run": _run(*cmd, ok=(0, 3)), "target_ms": 5000.0,
                        "repeat": 5, "baseline": _run(*cmd, env=ONE_PROCESS, ok=(0, 3)),
                        "baseline_name": "the same, CATAMAP_WORKERS=0"})
    frame = SHARED / "independent" / "synth3.png"
    if frame.exists():
        cmd = ("-m", "catamap", "calibrate", str(frame), "--field", "msl2008", "--mirror", "unknown",
               "-o", "{out}/o.yaml")
        out.append({"name": "command_calibrate_unknown_mirror", "run": _run(*cmd, ok=(0, 3)), "target_ms": 5000.0,
                    "repeat": 5, "baseline": _run(*cmd, env=ONE_PROCESS, ok=(0, 3)),
                    "baseline_name": "the same, CATAMAP_WORKERS=0"})
    return out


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
] + _commands()
