"""Renderer speed: the reference scene at 640 x 480 with 4 samples a pixel
(issue 3 target: under 2 s), against the same render at 1 sample a pixel
(the baseline, measured in the same run).  Both include the ground truth."""

from catamap.model import calibration as calib_mod
from catamap.synth.render import render
from catamap.synth.scene import load_scene

_CALIB = calib_mod.reference()
_SCENE = load_scene("reference")


def _render(samples):
    def run():
        image, truth = render(_CALIB, _SCENE, supersample=samples)
        return image
    return run


BENCHMARKS = [
    {"name": "render_640x480", "run": _render(4), "baseline": _render(1),
     "baseline_name": "render_640x480 at 1 sample/px", "target_ms": 2000.0, "repeat": 5},
]
