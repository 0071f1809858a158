"""Lens calibration benchmarks: rendering a board, detecting 15 boards and
fitting them, each beside a same-run baseline.

    python bench/run.py lenscal
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from catamap.calibrate import lens as lc
from catamap.model import calibration as calib_mod
from catamap.synth import chessboard as cb

SPEC = cb.BoardSpec(8, 5, 2.5)


@lru_cache(maxsize=1)
def _set():
    calib = calib_mod.reference()
    images, truth = cb.render_set(calib, SPEC, 15, seed=0)
    dets = [lc.detect_corners(img, SPEC, b["file"]) for img, b in zip(images, truth["boards"])]
    return calib, images, truth, dets


def _render(ss):
    calib, _, truth, _ = _set()
    b = truth["boards"][0]
    return lambda: cb.render_board(calib, SPEC, np.array(b["R"]), np.array(b["t_mm"]),
                                   np.random.default_rng(0), supersample=ss)


def _detect():
    _, images, _, _ = _set()
    for img in images:
        lc.detect_corners(img, SPEC)


def _find_only():
    _, images, _, _ = _set()
    for img in images:
        cv2.findChessboardCorners(img, (SPEC.cols, SPEC.rows),
                                  flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)


def _fit():
    calib, _, _, dets = _set()
    lc.calibrate_lens(calib, SPEC, dets)


def _opencv():
    calib, _, _, dets = _set()
    lc.opencv_calibrate(calib, SPEC, [d.corners for d in dets])


BENCHMARKS = [
    {"name": "lenscal_render_board_ss8", "run": lambda: _render(8)(), "baseline": lambda: _render(1)(),
     "baseline_name": "one ray per pixel (no anti-aliasing)", "target_ms": None, "repeat": 5},
    {"name": "lenscal_detect_15_boards", "run": _detect, "baseline": _find_only,
     "baseline_name": "cv2.findChessboardCorners alone (no fast check, sharpness, sub-pixel)",
     "target_ms": None, "repeat": 5},
    {"name": "lenscal_fit_15_boards", "run": _fit, "baseline": _opencv,
     "baseline_name": "OpenCV calibrateCamera on the same corners", "target_ms": None, "repeat": 5},
]
