"""Files: atomic writes (nothing the user had is lost on failure) and
image reading with clear errors."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from catamap.util.imagehead import image_size
from catamap.util.limits import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX


class InputError(ValueError):
    """Bad input file; the message names the file and what was expected."""


def read_json(path: str | Path, what: str = "JSON file"):
    """The parsed JSON document of ``path``; InputError naming the file when it
    is missing or not readable as ``what``."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a readable {what} ({exc})") from None


def read_tagged_json(path: str | Path, tag: str, maker: str) -> dict:
    """A truth.json that ``maker`` wrote: a mapping with ``tag: 1``."""
    doc = read_json(path, "truth.json")
    if not isinstance(doc, dict) or doc.get(tag) != 1:
        raise InputError(f"{path}: {tag}: expected 1 (a truth.json from {maker})")
    return doc


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _set_mode(tmp: str, path: Path) -> None:
    """Give the temporary file the mode the final file should have: the old
    file's, or the usual 0666 & ~umask (mkstemp creates 0600)."""
    try:
        mode = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    os.chmod(tmp, mode)


def _discard(tmp: str) -> None:
    """Remove a temporary file of a write that failed, if it is still there."""
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def write_bytes_atomic(path: str | Path, data: bytes, backup: bool = False) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder
    and an atomic rename.  With ``backup``, an existing file is kept as
    ``path~`` first."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        _set_mode(tmp, path)
        if backup and path.exists():
            # a hard link keeps the old version as path~ while path itself
            # stays in place until the atomic rename below
            bak = path.with_name(path.name + "~")
            try:
                bak.unlink()
            except FileNotFoundError:
                pass
            try:
                os.link(path, bak)
            except OSError:
                shutil.copy2(path, bak)
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise


def write_text_atomic(path: str | Path, text: str, backup: bool = False) -> None:
    write_bytes_atomic(path, text.encode("utf-8"), backup=backup)


def write_with(path: str | Path, writer, suffix: str | None = None) -> None:
    """Atomically create ``path`` by calling ``writer(tmp_path)`` on a
    temporary file in the same folder (for writers that want a path, such
    as numpy's savez or OpenCV's imwrite)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    suffix = suffix if suffix is not None else path.suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        writer(tmp)
        _set_mode(tmp, path)
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise


def png_bytes(image: np.ndarray, compression: int = 3) -> bytes:
    """PNG encoding of an 8-bit grey, RGB or RGBA array (RGB order);
    ``compression`` 0-9 as zlib's level."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise ValueError("could not encode the image as PNG")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray, compression: int = 3) -> None:
    """Write an 8-bit grey, RGB or RGBA array (RGB order) as PNG, atomically."""
    try:
        data = png_bytes(image, compression)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    write_bytes_atomic(path, data)


def read_builtin_or_path(name_or_path, builtins, folder: str, error, kind: str) -> tuple[str, str]:
    """The text and source name of a built-in data file
    (``catamap/data/<folder>/<name>.yaml``) or of a UTF-8 file by path;
    ``error(source, key, message)`` is raised for a file that cannot be read."""
    s = str(name_or_path)
    if s in builtins:
        return resources.files("catamap").joinpath(f"data/{folder}/{s}.yaml").read_text(), f"<{kind} {s}>"
    try:
        return Path(s).read_text(encoding="utf-8"), s
    except FileNotFoundError:
        raise error(s, "<file>", f"no such file (and not a built-in {kind}: {', '.join(builtins)})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(s, "<file>", f"cannot read as UTF-8 YAML ({exc})") from None


@contextlib.contextmanager
def _quiet_stderr():
    """Silence the C libraries' own messages (``libpng error: ...``) while
    decoding: the caller reports a bad file in one line of its own."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to silence
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _check_header(path: Path, data: bytes) -> None:
    """Refuse, before decoding, a file whose header is not an accepted image
    or declares more pixels than catamap.util.limits allows (a decompression bomb)."""
    size = image_size(data)
    if size is None:
        raise InputError(f"{path}: not a readable image (expected PNG, JPEG, BMP, TIFF or PNM; truncated or corrupt?)")
    w, h = size
    if w < 1 or h < 1 or max(w, h) > MAX_IMAGE_SIDE_PX or w * h > MAX_IMAGE_PIXELS:
        raise InputError(f"{path}: the image declares {w} x {h} px; expected 1 to {MAX_IMAGE_SIDE_PX} px a side "
                         f"and at most {MAX_IMAGE_PIXELS} pixels")


def read_image(path: str | Path, expected_size: tuple[int, int] | None = None,
               grey: bool = False) -> np.ndarray:
    """Read an image file as uint8 RGB (H, W, 3), or grey (H, W).

    Raises InputError naming the file for a missing, unreadable or truncated
    file, and for a size other than ``expected_size`` (W, H)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not data:
        raise InputError(f"{path}: empty file, expected an image (PNG, JPEG, BMP)")
    _check_header(path, data)
    arr = np.frombuffer(data, dtype=np.uint8)
    with _quiet_stderr():
        img = cv2.imdecode(arr, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image (expected PNG, JPEG or BMP; truncated or corrupt?)")
    if path.suffix.lower() == ".png" and not data.rstrip(b"\x00").endswith(b"IEND\xaeB`\x82"):
        raise InputError(f"{path}: truncated PNG file (no IEND chunk)")
    if path.suffix.lower() in (".jpg", ".jpeg") and b"\xff\xd9" not in data[-16:]:
        raise InputError(f"{path}: truncated JPEG file (no end-of-image marker)")
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    h, w = img.shape[:2]
    if expected_size is not None and (w, h) != tuple(expected_size):
        raise InputError(f"{path}: image is {w} x {h} px, but the calibration expects "
                         f"{expected_size[0]} x {expected_size[1]} (camera.image_size_px)")
    if grey:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return img
