"""Atomic writes and image reading errors."""

import os

import numpy as np
import pytest

from catamap.util.fileio import InputError, read_image, write_png, write_text_atomic, write_with


def test_atomic_write_keeps_mode_backup_and_old_file_on_failure(tmp_path):
    p = tmp_path / "a.yaml"
    write_text_atomic(p, "one")
    assert p.read_text() == "one"
    assert os.stat(p).st_mode & 0o777 == 0o666 & ~_umask()
    write_text_atomic(p, "two", backup=True)
    assert p.read_text() == "two" and (tmp_path / "a.yaml~").read_text() == "one"

    def boom(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_with(p, boom)
    assert p.read_text() == "two"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.yaml", "a.yaml~"]


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_read_image_errors(tmp_path):
    img = (np.arange(48 * 64 * 3) % 251).astype(np.uint8).reshape(48, 64, 3)
    p = tmp_path / "i.png"
    write_png(p, img)
    np.testing.assert_array_equal(read_image(p), img)
    with pytest.raises(InputError, match="64 x 48 px, but the calibration expects 640 x 480"):
        read_image(p, expected_size=(640, 480))
    t = tmp_path / "t.png"
    t.write_bytes(p.read_bytes()[:-30])
    with pytest.raises(InputError, match="t.png"):
        read_image(t)
    (tmp_path / "x.png").write_text("hello")
    with pytest.raises(InputError, match="not a readable image"):
        read_image(tmp_path / "x.png")
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        read_image(tmp_path / "e.png")
    with pytest.raises(InputError, match="no such file"):
        read_image(tmp_path / "missing.png")
