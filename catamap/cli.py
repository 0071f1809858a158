"""The ``catamap`` command.  Each group of subcommands lives in its own
module under ``catamap.commands`` with a ``register(subparsers)`` function."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from catamap import __version__
from catamap.calibrate.errors import StepError
from catamap.commands.errors import CommandError
from catamap.model.calibration import CalibrationError
from catamap.util.fileio import InputError

# In the order they are listed by ``catamap --help``.
COMMAND_MODULES = ("core", "render", "features", "lenscal", "views", "selfcal", "app")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="catamap",
        description="Distance maps for catadioptric robot cameras by back-propagation ray tracing.")
    parser.add_argument("--version", action="version", version=f"catamap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"catamap.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # an option refused (exit 2) or --help: a status, for callers of main() too
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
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
    return 0 if rc is None else int(rc)


if __name__ == "__main__":
    sys.exit(main())
