"""A short fuzzing run over catamap's YAML and PNG inputs, with a fixed time
budget: mutations of the shipped calibration, scene and field files and of
a small PNG go through the loaders; every outcome must be clean (a value
within the limits, or the loader's one-line error), and no case may take
longer than a few seconds.

    python bench/fuzz_inputs.py [--seconds 30] [--seed 0]

Prints the cases run per input kind and exits 1 on the first unclean outcome
(with the input, to reproduce it).
"""

from __future__ import annotations

import argparse
import random
import signal
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.synth.field import loads_field
from catamap.synth.scene import loads_scene
from catamap.util.fileio import InputError, png_bytes, read_image
from catamap.util.limits import MAX_IMAGE_PIXELS

PER_CASE_S = 5
# fragments a hostile tester types into YAML
YAML_BITS = ["&a ", "*a", "[", "]", "{", "}", "!!python/object:os.system ", "<<: *a\n", "1e999", "-.nan", ".inf",
             "100000", "  ", "\n", ": ", "- ", "'", '"', "\t", "#", "%YAML 1.1\n", "---\n", "~", "0x7fffffff"]


def _mutate_text(rng: random.Random, text: str) -> str:
    for _ in range(rng.randint(1, 6)):
        i = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.5:
            text = text[:i] + rng.choice(YAML_BITS) + text[i:]
        elif op < 0.8:
            text = text[:i] + text[i + rng.randint(1, 20):]
        else:
            text = text[:i] + rng.choice(YAML_BITS) * rng.randint(1, 2000) + text[i:]
    return text


def _mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        op = rng.random()
        i = rng.randrange(len(b))
        if op < 0.6:
            b[i] = rng.randrange(256)
        elif op < 0.8:
            del b[i:i + rng.randint(1, 64)]
        else:
            b[16:24] = rng.randbytes(8)  # the IHDR's width and height
        if not b:
            b = bytearray(b"\x89PNG")
    return bytes(b)


def _check_yaml(kind: str, text: str) -> None:
    if kind == "calibration":
        try:
            c = calib_mod.loads(text, "f.yaml")
        except calib_mod.CalibrationError as exc:
            assert str(exc).startswith("f.yaml: ") and "\n" not in str(exc)
            return
        assert c.image_size[0] * c.image_size[1] <= MAX_IMAGE_PIXELS
        return
    try:
        (loads_scene if kind == "scene" else loads_field)(text, "f.yaml")
    except InputError as exc:
        assert str(exc).startswith("f.yaml: ")


def _check_png(folder: Path, data: bytes) -> None:
    p = folder / "f.png"
    p.write_bytes(data)
    try:
        img = read_image(p)
    except InputError as exc:
        assert str(exc).startswith(str(p))
        return
    assert img.dtype == np.uint8 and img.shape[0] * img.shape[1] <= MAX_IMAGE_PIXELS


def _alarm(_sig, _frame):
    raise TimeoutError(f"a case ran past {PER_CASE_S} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    data = resources.files("catamap").joinpath("data")
    seeds = {"calibration": (data / "reference.yaml").read_text(),
             "scene": (data / "scenes/reference.yaml").read_text(),
             "field": (data / "fields/msl2008.yaml").read_text()}
    vv, uu = np.mgrid[0:48, 0:64].astype(np.uint8)
    png = png_bytes(np.dstack([uu, vv, uu ^ vv]))
    counts = dict.fromkeys([*seeds, "png"], 0)
    signal.signal(signal.SIGALRM, _alarm)
    t_end = time.monotonic() + args.seconds
    with tempfile.TemporaryDirectory(prefix="catamap-fuzz-") as d:
        while time.monotonic() < t_end:
            kind = rng.choice(list(counts))
            case = _mutate_bytes(rng, png) if kind == "png" else _mutate_text(rng, seeds[kind])
            signal.alarm(PER_CASE_S)
            try:
                _check_png(Path(d), case) if kind == "png" else _check_yaml(kind, case)
            except Exception as exc:  # an unclean outcome: report it with the input
                print(f"UNCLEAN {kind}: {type(exc).__name__}: {exc}\ninput: {case[:400]!r}")
                return 1
            finally:
                signal.alarm(0)
            counts[kind] += 1
    print(f"fuzz {args.seconds:g} s, seed {args.seed}: " + ", ".join(f"{k} {n} cases" for k, n in counts.items())
          + "; all clean")
    return 0


if __name__ == "__main__":
    sys.exit(main())
