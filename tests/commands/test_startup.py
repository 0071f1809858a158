"""Start-up: ``--version`` and ``--help`` list the commands from cli.COMMANDS
without importing numba, OpenCV or scipy, and that table says what the
command modules register."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from catamap import cli

HEAVY = ("numba", "cv2", "scipy")


def _registered():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return [(a.dest, cli.COMMANDS.get(a.dest, ("?",))[0], a.help) for a in sub._choices_actions]


def test_the_table_is_what_the_modules_register():
    table = [(name, module, help_text) for name, (module, help_text) in cli.COMMANDS.items()]
    assert _registered() == table


def test_stub_parser_lists_the_same_commands():
    light = cli.build_parser(modules=[])
    full = cli.build_parser()
    assert light.format_help() == full.format_help()


def _modules_after(args):
    code = ("import sys\nfrom catamap.cli import main\n"
            f"try:\n    main({args!r})\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sorted(sys.modules)), file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(r.stderr.split())


def test_version_and_help_import_nothing_heavy():
    for args in (["--version"], ["--help"], []):
        loaded = _modules_after(args)
        assert not [m for m in HEAVY if m in loaded], args


def test_a_command_loads_only_what_it_needs():
    loaded = _modules_after(["trace", "--help"])
    assert "catamap.commands.core" in loaded
    assert "catamap.commands.views" not in loaded and "catamap.synth.render" not in loaded


def test_the_exit_without_tear_down_keeps_the_status_and_the_output(tmp_path):
    """The console entry leaves by os._exit after the exit handlers: the
    status is the command's and what it printed reaches a file (buffered)
    and a pipe; a command whose worker ran leaves no process behind and no
    warning of leaked semaphores."""
    out = tmp_path / "out.txt"
    with out.open("w") as f:
        r = subprocess.run([sys.executable, "-m", "catamap", "--version"], stdout=f, stderr=subprocess.PIPE,
                           text=True, cwd=tmp_path)
    assert r.returncode == 0 and out.read_text().startswith("catamap ")
    r = subprocess.run([sys.executable, "-m", "catamap", "info", str(tmp_path / "missing.npz")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "missing.npz" in r.stderr
    # an exception out of main keeps Python's status for it, a SystemExit its own
    for body, want in (("raise RuntimeError('a bug')", 1), ("sys.exit(4)", 4)):
        code = (f"import sys\nimport catamap.cli as C\ndef fake(argv):\n    {body}\n"
                "C.main = fake\nsys.argv = ['catamap', '--version']\nsys.exit(C.entry())")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == want, (body, r.returncode, r.stderr)
    # the boards' fit shares its solves with the worker process
    corners = Path(__file__).resolve().parents[3] / "shared" / "data" / "ocamcalib" / "vmr" / "corners.json"
    if not corners.exists():
        pytest.skip(f"{corners} not found")
    r = subprocess.run([sys.executable, "-m", "catamap", "boards", "--corners", str(corners), "-o",
                        str(tmp_path / "vmr.yaml")], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "CATAMAP_WORKERS": "1"}, timeout=300)
    assert r.returncode in (0, 3), r.stderr
    assert "wrote" in r.stdout and (tmp_path / "vmr.yaml").exists()
    assert "leaked" not in r.stderr and "Traceback" not in r.stderr, r.stderr
