"""Reading ``.npz`` files that may be hostile: a corrupt archive, members
that would decompress to gigabytes, object or string arrays where numbers
belong.  Every refusal is one :class:`~catamap.util.fileio.InputError`
naming the file (never ``BadZipFile`` or numpy's advice to load unsafely)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from catamap.util.fileio import InputError
from catamap.util.limits import MAX_MAP_FILE_BYTES

# numpy dtype kinds a caller may ask for, with the words errors give
KIND_WORDS = {"f": "floating-point", "iu": "integer", "U": "text", "b": "boolean"}


def _open_archive(path: Path, what: str) -> zipfile.ZipFile:
    """The zip archive at ``path``, its declared sizes within the limit."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(4)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if head == b"CATAMAP\x00":
        raise InputError(f"{path}: a binary map for robot code (.bin), not {what} (.npz)")
    if size > MAX_MAP_FILE_BYTES or not head.startswith(b"PK"):
        raise InputError(f"{path}: not {what} (.npz): "
                         + ("not a zip archive" if size <= MAX_MAP_FILE_BYTES else f"{size} bytes is over the limit"))
    try:
        zf = zipfile.ZipFile(path)
        total = sum(i.file_size for i in zf.infolist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError) as exc:
        raise InputError(f"{path}: not {what} (.npz): corrupt zip archive ({exc})") from None
    if total > 4 * MAX_MAP_FILE_BYTES:
        zf.close()
        raise InputError(f"{path}: its arrays would take {total} bytes, over the limit of {4 * MAX_MAP_FILE_BYTES}")
    return zf


def read_npz(path: str | Path, kinds: dict[str, str], what: str) -> dict[str, np.ndarray]:
    """The arrays ``kinds`` names from an ``.npz`` file, each checked for its dtype kind.

    Parameters
    ----------
    path : str or Path
    kinds : dict
        Array name -> allowed numpy dtype kinds (``"f"``, ``"iu"``, ``"U"``, ``"b"``).
    what : str
        What the file should be, for messages (``"a catamap distance map"``).

    Returns
    -------
    dict of name -> ndarray (fully read, any shape)

    Raises
    ------
    InputError
        Missing, unreadable or corrupt file, a missing key, an array of another kind.
    """
    path = Path(path)
    with _open_archive(path, what) as zf:
        names = {n[:-4] for n in zf.namelist() if n.endswith(".npy")}
    missing = [k for k in kinds if k not in names]
    if missing:
        raise InputError(f"{path}: missing key {missing[0]!r}; expected {', '.join(kinds)}")
    out = {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            for k in kinds:
                out[k] = npz[k]
    except ValueError as exc:
        word = "object arrays (refused: they would need pickle)" if "allow_pickle" in str(exc) else str(exc)
        raise InputError(f"{path}: not {what}: {word}") from None
    except Exception as exc:  # zipfile and zlib raise many kinds (encrypted, bad method, bad data)
        raise InputError(f"{path}: not {what} (.npz): corrupt archive ({exc})") from None
    for k, allowed in kinds.items():
        if out[k].dtype.kind not in allowed:
            raise InputError(f"{path}: key {k!r}: expected {KIND_WORDS[allowed]} values, got {out[k].dtype}")
    return out
