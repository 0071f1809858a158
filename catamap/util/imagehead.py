"""An image's size from its header, before any decoder runs: a 0.9 MB PNG
can declare 30000 x 30000 pixels (a 2.7 GB decode).  PNG, JPEG, BMP, TIFF
and PNM (the formats catamap accepts) are parsed; anything else is None."""

from __future__ import annotations

import struct

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _png(data: bytes) -> tuple[int, int] | None:
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def _jpeg(data: bytes) -> tuple[int, int] | None:
    """The first start-of-frame segment's size (markers walked by their lengths)."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker in _SOF and i + 9 <= len(data):
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return w, h
        if length < 2:
            return None
        i += 2 + length
    return None


def _bmp(data: bytes) -> tuple[int, int] | None:
    if len(data) < 26:
        return None
    (hsize,) = struct.unpack("<I", data[14:18])
    if hsize == 12:
        w, h = struct.unpack("<HH", data[18:22])
        return w, h
    w, h = struct.unpack("<ii", data[18:26])
    return abs(w), abs(h)


def _tiff(data: bytes) -> tuple[int, int] | None:
    """Width and height tags (256, 257) of the first image directory."""
    e = "<" if data[:2] == b"II" else ">"
    if len(data) < 8:
        return None
    (ifd,) = struct.unpack(e + "I", data[4:8])
    if ifd + 2 > len(data):
        return None
    (n,) = struct.unpack(e + "H", data[ifd:ifd + 2])
    size = {}
    for k in range(min(n, 4096)):
        p = ifd + 2 + 12 * k
        if p + 12 > len(data):
            break
        tag, typ = struct.unpack(e + "HH", data[p:p + 4])
        if tag in (256, 257):
            fmt = e + ("H" if typ == 3 else "I")
            size[tag] = struct.unpack(fmt, data[p + 8:p + 8 + struct.calcsize(fmt)])[0]
    return (size[256], size[257]) if len(size) == 2 else None


def _pnm(data: bytes) -> tuple[int, int] | None:
    head = data[2:256].split(b"\n")
    nums = []
    for line in head:
        line = line.split(b"#")[0]
        nums += [t for t in line.split() if t]
        if len(nums) >= 2:
            break
    try:
        return int(nums[0]), int(nums[1])
    except (IndexError, ValueError):
        return None


_FORMATS = ((b"\x89PNG\r\n\x1a\n", _png), (b"\xff\xd8", _jpeg), (b"BM", _bmp), (b"II*\x00", _tiff),
            (b"MM\x00*", _tiff)) + tuple((b"P" + bytes([c]), _pnm) for c in b"123456")


def image_size(data: bytes) -> tuple[int, int] | None:
    """(W, H) px an image file declares in its header.

    Parameters
    ----------
    data : bytes
        The file's bytes (the first few kB suffice, except for TIFF).

    Returns
    -------
    (W, H) or None for a format this module does not parse or a broken header.
    """
    for magic, parse in _FORMATS:
        if data.startswith(magic):
            try:
                return parse(data)
            except (struct.error, ValueError):
                return None
    return None
