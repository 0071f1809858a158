"""The ``catamap`` command.  Each group of subcommands lives in its own
module under ``catamap.commands`` with a ``register(subparsers)`` function.

Start-up: only the module of the command being run is imported (numba,
OpenCV and scipy load with it); ``--version``, ``--help`` and the command
list come from :data:`COMMANDS`, a table that a test keeps equal to what
the modules register.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import os
import sys
import warnings
from collections.abc import Iterable

from catamap import __version__

# In the order they are listed by ``catamap --help``.
COMMAND_MODULES = ("core", "demo", "render", "features", "lenscal", "boards", "views", "selfcal", "app")

# command -> (its module, its one-line help), in listing order
COMMANDS: dict[str, tuple[str, str]] = {
    "map": ("core", "compute the per-pixel distance map of a calibration"),
    "info": ("core", "summarise a distance map file"),
    "trace": ("core", "ground points (robot frame) of pixels"),
    "project": ("core", "pixels of robot-frame ground points"),
    "analyse": ("core", "resolution, rim, horizon and sensitivity of a calibration"),
    "demo": ("demo", "the whole chain on the built-in reference robot"),
    "render": ("render", "render a synthetic camera image of a scene, with ground truth"),
    "render-boards": ("render", "render checkerboards seen through the mirror, with their true poses"),
    "features": ("features", "mirror rim, lens centre, robot body and heading, posts and mask of a frame"),
    "calibrate": ("features", "full automatic mode: features, parameters, map and report from one frame"),
    "render-chessboard": ("lenscal", "render chessboards seen through the bare lens (mirror removed), "
                                     "with their truth"),
    "lens": ("lenscal", "calibrate the lens (htf, principal point, C(theta)) from chessboard images"),
    "boards": ("boards", "calibrate the optics from checkerboards seen through the mirror"),
    "birdseye": ("views", "the camera image re-projected onto the ground, seen from above"),
    "grid": ("views", "a ground grid (and field lines) drawn over the camera image"),
    "check": ("selfcal", "errors of a calibration at measured floor points (POINTS.csv: u, v, x_mm, y_mm)"),
    "fit-points": ("selfcal", "fit the calibration to measured floor points"),
    "rings": ("selfcal", "calibrate from an image of a mat of concentric rings around the robot"),
    "drift": ("selfcal", "has the calibration moved? (from ordinary match frames)"),
    "app": ("app", "interactive calibration tool in the browser (local web server)"),
}


def build_parser(modules: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser.

    Parameters
    ----------
    modules : iterable of str, optional
        The command modules to import and register for real; the other
        commands are listed from :data:`COMMANDS` without importing anything.
        None (the default): all of them.
    """
    real = set(COMMAND_MODULES if modules is None else modules)
    parser = argparse.ArgumentParser(
        prog="catamap",
        description="Distance maps for catadioptric robot cameras by back-propagation ray tracing.",
        epilog="environment: CATAMAP_WORKERS=0 keeps the fits in this one process (by default their "
               "independent solves are shared with a worker process on another core, with the same results); "
               "CATAMAP_TRACEBACK=1 prints the traceback of an internal error.")
    parser.add_argument("--version", action="version", version=f"catamap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        if name in real:
            importlib.import_module(f"catamap.commands.{name}").register(sub)
            continue
        for command, (module, help_text) in COMMANDS.items():
            if module == name:
                sub.add_parser(command, help=help_text)
    return parser


def _command_module(argv: list[str]) -> list[str]:
    """The module of the command named in ``argv`` (the first word that is
    not an option: the top level has no options with values), or none."""
    for word in argv:
        if not word.startswith("-"):
            return [COMMANDS[word][0]] if word in COMMANDS else []
    return []


# `catamap trace` on a handful of pixels runs its kernels as Python: loading
# the compiled ones costs about 0.45 s (numba's first call), running them as
# Python a few milliseconds (docs/decisions.md)
INTERPRETED_BELOW = 64


def _interpreted(argv: list[str]) -> bool:
    """Whether ``argv`` is a trace of fewer than INTERPRETED_BELOW pixels."""
    words = [w for w in argv if not w.startswith("--")]
    return bool(words) and words[0] == "trace" and len(words) - 2 < 2 * INTERPRETED_BELOW


def entry() -> int:
    """The console entry point: :func:`main` on this process's arguments,
    with the kernels run as Python for a small trace.  Only before numba is
    imported, and only here: a process that goes on to other work (a test
    session, a library user) must keep its compiled kernels."""
    argv = sys.argv[1:]
    atexit.register(_skip_teardown)
    if _interpreted(argv) and "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_DISABLE_JIT", "1")
        # the compiled kernels divide by zero silently (error_model="numpy") and test the result
        warnings.filterwarnings("ignore", category=RuntimeWarning)
    else:
        from catamap.util import workers  # deferred: start-up time (it imports nothing heavy)

        workers.enable()    # a worker process on the other core where a command has independent fits
    _STATUS[0] = 1      # what an exception out of main gets (as Python would give it)
    try:
        rc = main(argv)
    except SystemExit as exc:
        _STATUS[0] = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        raise
    _STATUS[0] = rc
    return rc


_STATUS = [0]


def _skip_teardown() -> None:
    """Leave with the command's status once the exit handlers have run (the
    worker joined, multiprocessing's semaphores released), without the
    interpreter's tear-down of numba's, OpenMP's and the modules' state:
    up to half a second of a command.  Registered before any
    other handler, so it runs after all of them."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed or broken pipe: nothing more can be said there
            pass
    os._exit(_STATUS[0])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser(_command_module(argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # an option refused (exit 2) or --help: a status, for callers of main() too
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    # the command's module has loaded these already
    from catamap.calibrate.errors import StepError  # deferred: start-up time
    from catamap.commands.errors import CommandError  # deferred: start-up time
    from catamap.model.errors import CalibrationError  # deferred: start-up time
    from catamap.util.fileio import InputError  # deferred: start-up time
    try:
        rc = args.func(args)
    except (CalibrationError, InputError, CommandError, StepError) as exc:
        print(f"catamap: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("catamap: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `catamap info m.npz | head`: the reader left, not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    except (MemoryError, RecursionError) as exc:  # last resort: the limits should refuse such input first
        print(f"catamap: error: out of {'memory' if isinstance(exc, MemoryError) else 'stack'} "
              f"({type(exc).__name__}); the input is past catamap's limits (README, Limits)", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug of ours: one line, not a traceback (CATAMAP_TRACEBACK=1 shows it)
        if os.environ.get("CATAMAP_TRACEBACK"):
            raise
        print(f"catamap: internal error: {type(exc).__name__}: {exc} (a bug: please report the command "
              f"line; CATAMAP_TRACEBACK=1 shows where)", file=sys.stderr)
        return 2
    return 0 if rc is None else int(rc)


if __name__ == "__main__":
    sys.exit(main())
