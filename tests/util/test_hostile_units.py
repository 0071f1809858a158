"""Units of the hostile-input layer: the outputs' all-or-none commit, the
option validators, the bounded YAML loader and the image header reader."""

import argparse
import os

import cv2
import numpy as np
import pytest

from catamap.util import options, safeyaml
from catamap.util.imagehead import image_size
from catamap.util.jsonout import dumps
from catamap.util.outputs import OutputError, Outputs


def test_a_failing_writer_leaves_nothing_and_keeps_the_old_files(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    outs = Outputs()
    outs.add("-o", tmp_path / "a.txt")
    outs.add("--b", tmp_path / "b.txt")
    outs.put(tmp_path / "a.txt", "new a")

    def broken(tmp):
        raise RuntimeError("the second writer fails")

    with pytest.raises(RuntimeError):
        outs.put(tmp_path / "b.txt", broken)
    assert sorted(os.listdir(tmp_path)) == ["a.txt"] and (tmp_path / "a.txt").read_text() == "old a"


def test_a_failing_rename_restores_every_old_version(tmp_path, monkeypatch):
    for n in ("a", "b", "c"):
        (tmp_path / n).write_text("old " + n)
    outs = Outputs()
    for n in ("a", "b", "c"):
        outs.put(tmp_path / n, "new " + n)
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2 and str(src).endswith(".tmp"):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OutputError, match="nothing was changed"):
        outs.commit()
    monkeypatch.setattr(os, "replace", real)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {n: "old " + n for n in "abc"}


def test_commit_with_backup_keeps_the_old_version(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("v1")
    outs = Outputs([p])
    outs.add("--update", p, in_place=True)
    outs.put(p, "v2")
    assert outs.commit(backup=[p]) == [str(p)]
    assert p.read_text() == "v2" and (tmp_path / "c.yaml~").read_text() == "v1"


@pytest.mark.parametrize("name,text,msg", [
    ("--seed", "-1", "expected a value >= 0, got -1"),
    ("--seed", "2.5", "expected a whole number, got '2.5'"),
    ("--blur", "nan", "expected a finite number, got nan"),
    ("--max-range-mm", "0", "expected a value > 0.0, got 0.0"),
    ("--square-mm", "1e-9", "expected a value >= 0.01"),
    ("--center-offset-mm", "inf", "expected a finite number, got inf"),
    ("--center-offset-mm", "1e9", "expected a value <= 500.0"),
    ("--body-radius-mm", "0", "expected a value > 0.0, got 0.0"),
    ("--body-radius-mm", "nan", "expected a finite number, got nan"),
])
def test_options_refuse_like_calibration_keys(name, text, msg):
    with pytest.raises(argparse.ArgumentTypeError, match=msg.replace("(", r"\(").replace("+", r"\+")):
        options.check_option(name, text)


def test_option_lists_are_bounded():
    assert options.number_list("--circles-mm", "1000, 2000") == [1000.0, 2000.0]
    with pytest.raises(argparse.ArgumentTypeError, match="at most 50"):
        options.number_list("--circles-mm", ",".join(["1"] * 51))


def test_every_numeric_option_of_every_command_uses_a_validator():
    from catamap.cli import build_parser  # deferred: the whole CLI, only here
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for cmd, p in sub.choices.items():
        for a in p._actions:
            if a.option_strings:  # positional coordinates are checked by the command (finite, in range)
                assert a.type not in (float, int), f"{cmd} {a.option_strings}: type={a.type.__name__}, not validated"


def test_bounded_yaml():
    assert safeyaml.load_bounded("a: [1, {b: 2}]") == {"a": [1, {"b": 2}]}
    for text, what in (("a: &x 1\nb: *x\n", "aliases"), ("[" * 50 + "]" * 50, "deeper"), ("a: [\n", "line")):
        with pytest.raises(safeyaml.YAMLLimitError, match=what):
            safeyaml.load_bounded(text)


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tif", ".ppm", ".pgm"])
def test_image_header_gives_the_size_before_decoding(ext):
    img = np.zeros((37, 53, 3), np.uint8) if ext != ".pgm" else np.zeros((37, 53), np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok and image_size(buf.tobytes()) == (53, 37)
    assert image_size(b"GIF89a" + bytes(20)) is None


def test_json_has_null_for_non_finite():
    assert dumps({"a": float("nan"), "b": [np.float32("inf"), 1.5]}) == '{"a": null, "b": [null, 1.5]}'
