"""A command's output files, all or none.

:class:`Outputs` is built before any computing: :meth:`Outputs.add` checks
each path (not an input, not named twice, not a folder, its folder
writable), so a command that would fail to write fails in milliseconds.
After computing, :meth:`Outputs.put` writes each file to a temporary file
beside its target, and :meth:`Outputs.commit` renames them all; if any step
fails, every target keeps its old content (or stays absent).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from catamap.util.fileio import InputError, _set_mode


class OutputError(InputError):
    """An output path that cannot or must not be written (exit 2, one line)."""


def _key(path: Path) -> str:
    """A comparable identity of a path that may not exist yet."""
    return os.path.normcase(os.path.realpath(path))


def _inode(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_dev, st.st_ino


def _writable_folder(option: str, path: Path) -> Path:
    """The folder ``path`` goes into, checked: every existing component is a
    folder and the deepest existing one is writable.  Returns the folder."""
    folder = path.parent if str(path.parent) else Path(".")
    probe = folder
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():
            raise OutputError(f"{option} {path}: {probe} is a broken link")
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{option} {path}: cannot write: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: cannot write: the folder {probe} is not writable")
    return folder


class Outputs:
    """The files one command writes (see the module docstring).

    Parameters
    ----------
    inputs : iterable of path-like or None
        The command's input files; an output may not be one of them
        (None entries and built-in names that are no file are skipped).
    """

    def __init__(self, inputs: Iterable[str | os.PathLike | None] = ()):
        self._inputs = {_key(Path(p)): str(p) for p in inputs if p is not None and Path(p).exists()}
        # a hard link to an input is the input under another name
        self._input_files = {_inode(Path(p)) for p in inputs if p is not None and Path(p).is_file()}
        self._targets: dict[str, tuple[str, Path]] = {}
        self._staged: list[tuple[Path, str]] = []

    def add(self, option: str, path: str | os.PathLike | None, suffixes: tuple[str, ...] = (),
            in_place: bool = False) -> Path | None:
        """Check one output path before computing; returns it as a Path (None for None).

        Parameters
        ----------
        option : str
            The option that named it (``-o``, ``--lut``), for messages.
        path : path-like or None
        suffixes : tuple of str
            Accepted name endings (lower case), or () for any.
        in_place : bool
            The command rewrites this input on purpose (``lens --update``, with a backup).
        """
        if path is None:
            return None
        p = Path(path)
        if not str(path) or str(path).endswith(("/", os.sep)):
            raise OutputError(f"{option} {path!r}: expected a file name")
        if suffixes and p.suffix.lower() not in suffixes:
            raise OutputError(f"{option} {path}: expected a {' or '.join(suffixes)} file name")
        k = _key(p)
        if (k in self._inputs or (p.is_file() and _inode(p) in self._input_files)) and not in_place:
            raise OutputError(f"{option} {path}: is also an input of this command; refusing to overwrite it "
                              f"(write the result to another file)")
        if k in self._targets:
            raise OutputError(f"{option} {path}: the same file as {self._targets[k][0]}; give each output its own name")
        if p.is_dir():
            raise OutputError(f"{option} {path}: is a folder, expected a file name")
        _writable_folder(option, p)
        self._targets[k] = (option, p)
        return p

    def add_folder(self, option: str, path: str | os.PathLike) -> Path:
        """Check an output folder before computing (it may exist; it may not be a file)."""
        p = Path(path)
        if p.exists() and not p.is_dir():
            raise OutputError(f"{option} {path}: exists and is not a folder")
        if _key(p) in self._inputs:
            raise OutputError(f"{option} {path}: is also an input of this command")
        _writable_folder(option, p / "x")
        return p

    def put(self, path: str | os.PathLike, data: bytes | str | Callable[[str], None]) -> None:
        """Write one output's content to a temporary file beside it (not yet visible).

        ``data`` is bytes, text (UTF-8) or ``writer(tmp_path)`` for writers that want a path.
        A path not given to :meth:`add` is checked now (an output of an output folder).
        """
        p = Path(path)
        if _key(p) not in self._targets:
            self.add("output", p)
        folder = p.parent if str(p.parent) else Path(".")
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
        self._staged.append((p, tmp))
        try:
            with os.fdopen(fd, "wb") as fh:
                if isinstance(data, str):
                    fh.write(data.encode("utf-8"))
                elif isinstance(data, (bytes, bytearray, memoryview)):
                    fh.write(data)
            if callable(data):
                data(tmp)
            _set_mode(tmp, p)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{p}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            self.discard()
            raise

    def commit(self, backup: Iterable[str | os.PathLike] = ()) -> list[str]:
        """Move every staged file into place; all or none.

        Parameters
        ----------
        backup : iterable of path-like
            Targets whose old version is kept as ``name~`` (in-place updates).

        Returns
        -------
        list of str, the paths written, in the order they were put
        """
        keep = {_key(Path(b)) for b in backup}
        saved: list[tuple[Path, str | None]] = []  # target, hard link to its old version
        done = 0  # targets replaced so far
        try:
            for target, _tmp in self._staged:
                old = None
                if target.exists():
                    fd, old = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent)
                    os.close(fd)
                    os.unlink(old)
                    os.link(target, old)
                saved.append((target, old))
            for target, tmp in self._staged:
                os.replace(tmp, target)
                done += 1
        except BaseException as exc:
            for i, (target, old) in enumerate(saved):  # put every old version back
                if i >= done:  # not replaced: the link is a second name of the same file
                    if old is not None:
                        os.unlink(old)
                elif old is not None:
                    os.replace(old, target)
                else:  # it did not exist before: it is ours
                    target.unlink()
            self.discard()
            if isinstance(exc, OSError):
                raise OutputError(f"cannot write the outputs ({exc.strerror or exc}); nothing was changed") from None
            raise
        for target, old in saved:
            if old is None:
                continue
            if _key(target) in keep:
                os.replace(old, target.with_name(target.name + "~"))
            else:
                os.unlink(old)
        written = [str(t) for t, _ in self._staged]
        self._staged = []
        return written

    def discard(self) -> None:
        """Remove every staged temporary file (nothing becomes visible)."""
        for _target, tmp in self._staged:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        self._staged = []
