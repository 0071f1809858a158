"""OpenCV's omnidir calibration as issue 14's anchor: it recovers a Mei
camera from corners that camera projects, its figures on the toolbox's own
corners of the shared OCamCalib sets, the RMS it returns against the one
recomputed through projectPoints, and one-line errors on unusable corners."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from catamap.calibrate.boards.omnidir import OmnidirError, omnidir_calibrate, omnidir_report_entry
from catamap.calibrate.errors import StepError

OCAM = Path(__file__).resolve().parents[4] / "shared" / "data" / "ocamcalib"
needs_ocam = pytest.mark.skipif(not (OCAM / "vmr" / "corners.json").is_file(),
                                reason="../shared/data/ocamcalib is absent")
SIZES = {"vmr": (1024, 768), "mei": (1280, 1024)}


def _set(name: str) -> tuple[list, list, list]:
    d = json.loads((OCAM / name / "corners.json").read_text())
    files = list(d["images"])
    return (files, [np.asarray(d["images"][f]["corners_px"], float) for f in files],
            [np.asarray(d["images"][f]["board_mm"], float) for f in files])


def _grid(cols: int = 6, rows: int = 7, square: float = 30.0) -> np.ndarray:
    i, j = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    return np.c_[i.ravel(), j.ravel()] * square


def _mei_boards(noise_px: float, rng: np.random.Generator) -> tuple[list, list]:
    """Twelve boards around a known Mei camera, at several heights, through
    OpenCV's own projectPoints, with Gaussian noise per axis."""
    board = _grid()
    obj = np.c_[board, np.zeros(len(board))].reshape(1, -1, 3)
    corners = []
    for k in range(12):
        az = 2 * np.pi * k / 12
        # a board off to the side of the mirror, facing it, as in the OCamCalib sets
        centre = np.array([np.cos(az), np.sin(az), 0.9 * (k % 4) / 3]) * rng.uniform(350, 500)
        normal = -centre / np.linalg.norm(centre)
        x = np.cross([0.0, 0.0, 1.0], normal)
        x /= np.linalg.norm(x)
        R = np.c_[x, np.cross(normal, x), normal] @ cv2.Rodrigues(rng.normal(0, 0.15, 3))[0]
        t = centre - R @ np.r_[board.mean(0), 0.0]
        p, _ = cv2.omnidir.projectPoints(obj, cv2.Rodrigues(R)[0], t.reshape(3, 1), MEI_K, MEI_XI, MEI_D)
        corners.append(p.reshape(-1, 2) + rng.normal(0, noise_px, (len(board), 2)))
    return corners, [board] * 12


MEI_K = np.array([[280.0, 0.0, 515.0], [0.0, 281.0, 386.0], [0.0, 0.0, 1.0]])
MEI_XI, MEI_D = 1.1, np.array([[0.05, 0.01, 0.001, -0.001]])


def test_a_mei_camera_is_recovered_exactly_from_the_corners_it_projects():
    corners, boards = _mei_boards(0.0, np.random.default_rng(4))
    # the f-xi valley is long: OpenCV's damped steps need ~2000 iterations to reach its floor
    r = omnidir_calibrate(corners, boards, (1024, 768), max_iter=2000, eps=1e-15)
    assert all(r["per_image_used"]) and r["rms_px"] < 1e-6
    assert np.allclose(r["K"], MEI_K, atol=1e-3)
    assert r["xi"] == pytest.approx(MEI_XI, abs=1e-6)
    assert np.allclose(r["D"], MEI_D.ravel(), atol=1e-6)


def test_with_noise_the_residual_is_the_noise():
    corners, boards = _mei_boards(0.1, np.random.default_rng(5))
    r = omnidir_calibrate(corners, boards, (1024, 768))
    # 0.1 px per axis: RMS of the distance 0.1 * sqrt(2), less the 82 of 1008 values' worth the fit absorbs
    assert r["rms_px"] == pytest.approx(0.1 * np.sqrt(2 * (1 - 82 / 1008)), rel=0.1)
    assert all(r["per_image_used"]) and r["rms_px"] == pytest.approx(r["rms_opencv_px"], rel=1e-9)


@needs_ocam
def test_vmr_figures_near_the_published_ones_and_the_two_rms_agree():
    _, corners, boards = _set("vmr")
    r = omnidir_calibrate(corners, boards, SIZES["vmr"])
    assert all(r["per_image_used"]) and r["n_used"] == 10
    # published RMS 0.346 px; converged with every intrinsic free: 0.3326 (docs/decisions.md)
    assert 0.31 < r["rms_px"] < 0.35
    assert r["rms_px"] == pytest.approx(r["rms_opencv_px"], rel=1e-9)
    assert r["mean_error_px"] < r["rms_px"]
    dist = np.concatenate([np.linalg.norm(e, axis=1) for e in r["residuals_px"]])
    assert r["mean_error_px"] == pytest.approx(dist.mean())
    assert np.mean(r["per_image_mean_px"]) == pytest.approx(r["mean_error_px"], rel=1e-9)  # same corner counts


@needs_ocam
def test_mei_drops_two_images_at_its_start_and_says_which():
    files, corners, boards = _set("mei")
    r = omnidir_calibrate(corners, boards, SIZES["mei"])
    dropped = [f for f, u in zip(files, r["per_image_used"]) if not u]
    assert dropped == ["imgMei_003.jpg", "imgMei_006.jpg"]
    for f, m, e in zip(files, r["per_image_mean_px"], r["residuals_px"]):
        assert (m is None) == (e is None) == (f in dropped)
    assert r["rms_px"] == pytest.approx(r["rms_opencv_px"], rel=1e-9)
    # on all ten sets of toolbox corners Mei's model reaches only ~1.02 px RMS, not the published 0.384
    assert 0.9 < r["rms_px"] < 1.15
    worst = sorted((m, f) for f, m in zip(files, r["per_image_mean_px"]) if m is not None)[-2:]
    assert {f for _, f in worst} == {"imgMei_004.jpg", "imgMei_008.jpg"}
    keep = [i for i, f in enumerate(files) if f not in ("imgMei_004.jpg", "imgMei_008.jpg")]
    r6 = omnidir_calibrate([corners[i] for i in keep], [boards[i] for i in keep], SIZES["mei"])
    assert 0.3 < r6["rms_px"] < 0.42  # without those two: 0.360 px on the six images it keeps


@pytest.mark.parametrize("corners, boards, size, words", [
    ([np.full((42, 2), 100.0)] * 3, [_grid()] * 3, (640, 480), "could be initialised"),
    ([_grid()[:4]], [_grid()[:4]], (640, 480), "at least 6"),
    ([], [], (640, 480), "no image"),
    ([_grid()], [_grid(), _grid()], (640, 480), "2 board point sets"),
    ([np.full((42, 2), np.nan)], [_grid()], (640, 480), "finite"),
    ([_grid()], [_grid()], (0, 480), "empty"),
])
def test_unusable_corners_give_one_line_errors(corners, boards, size, words):
    with pytest.raises(OmnidirError) as exc:
        omnidir_calibrate(corners, boards, size)
    assert isinstance(exc.value, StepError)  # the CLI prints StepError as one line, exit 2
    assert words in str(exc.value) and "\n" not in str(exc.value)
    assert str(exc.value).startswith("OpenCV omnidir: ")


def test_the_report_entry_is_plain_json_or_the_error():
    corners, boards = _mei_boards(0.1, np.random.default_rng(6))
    entry = omnidir_report_entry(corners, boards, (1024, 768))
    back = json.loads(json.dumps(entry))
    assert back["rms_px"] == pytest.approx(entry["rms_px"]) and back["per_image_used"] == [True] * 12
    assert "residuals_px" not in entry
    bad = omnidir_report_entry([np.full((42, 2), 100.0)] * 3, [_grid()] * 3, (640, 480))
    assert list(bad) == ["error"] and bad["error"].startswith("OpenCV omnidir: ")
