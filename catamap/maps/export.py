"""The distance map for robot code: a small little-endian binary format.

Layout (all integers little-endian)::

    offset size  field
    0      8     magic  b"CATAMAP\\0"
    8      2     uint16 format version (1)
    10     2     uint16 field count N
    12     4     uint32 width W
    16     4     uint32 height H
    20     4     uint32 length L of the calibration text (UTF-8 YAML)
    24     40*N  field table, one entry per field:
                   char[24] name (NUL-padded), uint32 type (1 float32,
                   2 uint8), uint32 reserved (0), uint64 byte offset of the
                   field's H x W row-major data from the start of the file
    ...    L     the calibration text
    ...          the fields' data, each starting on a 64-byte boundary

Fields, in this order: x_mm, y_mm, r_mm, phi_rad, resolution_mm_per_px
(float32, NaN where status != 0) and status (uint8, MODEL.md codes).
``c/catamap_map.h`` reads it (C99, header only).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from catamap.maps.distance_map import DistanceMap
from catamap.util.fileio import InputError, write_bytes_atomic
from catamap.util.limits import MAX_IMAGE_PIXELS, MAX_MAP_FILE_BYTES

MAGIC = b"CATAMAP\x00"
VERSION = 1
TYPE_F32, TYPE_U8 = 1, 2
FIELDS = (("x_mm", TYPE_F32), ("y_mm", TYPE_F32), ("r_mm", TYPE_F32), ("phi_rad", TYPE_F32),
          ("resolution_mm_per_px", TYPE_F32), ("status", TYPE_U8))
_HEADER = struct.Struct("<8sHHIII")
_ENTRY = struct.Struct("<24sIIQ")
_DTYPES = {TYPE_F32: np.dtype("<f4"), TYPE_U8: np.dtype("u1")}


def _align(n: int, a: int = 64) -> int:
    return (n + a - 1) // a * a


def lut_bytes(dmap: DistanceMap) -> bytes:
    """Serialise a DistanceMap to the binary format (layout in the module docstring)."""
    H, W = dmap.shape
    text = dmap.calibration_yaml.encode("utf-8")
    pos = _HEADER.size + _ENTRY.size * len(FIELDS) + len(text)
    table, blobs = [], []
    for name, typ in FIELDS:
        pos = _align(pos)
        arr = np.ascontiguousarray(getattr(dmap, name), dtype=_DTYPES[typ])
        table.append(_ENTRY.pack(name.encode(), typ, 0, pos))
        blobs.append((pos, arr.tobytes()))
        pos += arr.nbytes
    out = bytearray(pos)
    out[:_HEADER.size] = _HEADER.pack(MAGIC, VERSION, len(FIELDS), W, H, len(text))
    off = _HEADER.size
    for e in table:
        out[off:off + _ENTRY.size] = e
        off += _ENTRY.size
    out[off:off + len(text)] = text
    for p, b in blobs:
        out[p:p + len(b)] = b
    return bytes(out)


def write_lut(path: str | Path, dmap: DistanceMap) -> None:
    """Write a DistanceMap to ``path`` in the binary format, atomically."""
    write_bytes_atomic(path, lut_bytes(dmap))


def read_lut(path: str | Path) -> dict:
    """Read a binary map back, checking every length and offset.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``{"width", "height", "calibration_yaml", name: (H, W) array}``.

    Raises
    ------
    InputError
        One line naming the file for anything that is not a well-formed map.
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_MAP_FILE_BYTES:
            raise InputError(f"{path}: {path.stat().st_size} bytes is over the limit of {MAX_MAP_FILE_BYTES}")
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if len(data) < _HEADER.size:
        raise InputError(f"{path}: too short for a catamap binary map")
    magic, version, n, W, H, L = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise InputError(f"{path}: bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise InputError(f"{path}: format version {version}, expected {VERSION}")
    if not 0 < W * H <= MAX_IMAGE_PIXELS or n > 4 * len(FIELDS):
        raise InputError(f"{path}: {W} x {H} px with {n} fields is not a map catamap writes "
                         f"(at most {MAX_IMAGE_PIXELS} px)")
    out = {"width": W, "height": H}
    off = _HEADER.size
    if off + _ENTRY.size * n + L > len(data):
        raise InputError(f"{path}: truncated (field table or calibration text)")
    for _ in range(n):
        name, typ, _res, pos = _ENTRY.unpack_from(data, off)
        name = name.rstrip(b"\0").decode("ascii", "replace")
        off += _ENTRY.size
        dt = _DTYPES.get(typ)
        if dt is None:
            raise InputError(f"{path}: field {name!r} has unknown type {typ}")
        size = W * H * dt.itemsize
        if pos + size > len(data):
            raise InputError(f"{path}: truncated (field {name!r})")
        out[name] = np.frombuffer(data, dt, W * H, pos).reshape(H, W)
    try:
        out["calibration_yaml"] = data[off:off + L].decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: the calibration text is not UTF-8") from None
    return out


def load_lut_map(path: str | Path) -> DistanceMap:
    """A binary map as a :class:`DistanceMap` (for ``catamap info``), every field checked.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    DistanceMap, (H, W) arrays
    """
    d = read_lut(path)
    missing = [name for name, _ in FIELDS if name not in d]
    if missing:
        raise InputError(f"{path}: missing field {missing[0]!r}")
    if d["status"].max() > 4:
        raise InputError(f"{path}: field 'status': expected codes 0 to 4, got up to {d['status'].max()}")
    return DistanceMap(**{name: np.array(d[name]) for name, _ in FIELDS}, calibration_yaml=d["calibration_yaml"])


def is_lut(path: str | Path) -> bool:
    """Whether the file starts with the binary map's magic (False if unreadable)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return False
