"""Checkerboards seen through the mirror: the true corners are the exact
inverse of the trace and sit on the checker's saddles in the image, every
corner is seen and inside the frame, poses are as people hold a board, the
files read back (corners.json in the OCamCalib sets' format), determinism,
and the command's errors."""

import json

import cv2
import numpy as np
import pytest

from catamap.cli import main as cli_main
from catamap.model import calibration as calib_mod
from catamap.model import presets, trace
from catamap.synth import mirror_boards as mb
from catamap.synth.chessboard import BoardError, BoardSpec
from catamap.util.fileio import InputError

SPEC = BoardSpec(7, 11, 30.0)


@pytest.fixture(scope="module")
def knocked_set():
    """Four boards in the mirror of the knocked robot."""
    calib = presets.knocked_preset()
    images, truth = mb.render_set(calib, SPEC, count=4, seed=5, progress=None)
    return calib, images, truth


@pytest.mark.parametrize("which", ["reference", "knocked"])
def test_inverse_round_trips_the_trace(which):
    """A point on a pixel's reflected ray maps back to that pixel (to 1e-9 px)."""
    calib = calib_mod.reference() if which == "reference" else presets.knocked_preset()
    view = mb.mirror_view(calib)
    rng = np.random.default_rng(2)
    u, v = rng.uniform(0, 639, 300), rng.uniform(0, 479, 300)
    st, H, D = trace.mirror_rays_from_pixel(calib, u, v)
    m = st == 0
    s = rng.uniform(100.0, 2000.0, m.sum())
    uu, vv, dist = mb.pixel_from_scene_points(view, H[m] + s[:, None] * D[m])
    assert np.all(np.isfinite(uu))
    assert np.max(np.hypot(uu - u[m], vv - v[m])) < 1e-9
    assert np.allclose(dist, s, rtol=1e-9)


def test_inverse_refuses_points_the_mirror_cannot_show():
    """Points above the mirror (or far above its rim's horizon) have no
    pixel; straight below the axis is the mirror's centre (the camera's own image)."""
    view = mb.mirror_view(calib_mod.reference())
    u, v, _ = mb.pixel_from_scene_points(view, np.array([[0.0, 400.0, 300.0], [3000.0, 1500.0, 0.0],
                                                         [0.0, -300.0, 0.0]]))
    assert np.all(np.isnan(u[:2])) and np.all(np.isnan(v[:2]))
    assert abs(u[2] - 319.5) < 1e-6 and abs(v[2] - 239.5) < 1e-6


def test_every_corner_seen_inside_the_frame_and_on_a_saddle(knocked_set):
    """The image's own corner refinement (cv2.cornerSubPix, started on the
    truth) stays on the true corners, and the image has a saddle there
    (the Hessian's determinant < 0)."""
    calib, images, truth = knocked_set
    W, H = calib.image_size
    shifts = []
    for img, e in zip(images, truth["images"]):
        c = np.array(e["corners_px"], np.float32)
        assert c.shape == (SPEC.n_corners, 2) and np.all(np.isfinite(c))
        assert c[:, 0].min() >= mb.BORDER_PX and c[:, 0].max() <= W - 1 - mb.BORDER_PX
        assert c[:, 1].min() >= mb.BORDER_PX and c[:, 1].max() <= H - 1 - mb.BORDER_PX
        g = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0)
        hxx, hyy, hxy = (cv2.Sobel(g, cv2.CV_32F, a, b) for a, b in ((2, 0), (0, 2), (1, 1)))
        iu, iv = np.rint(c[:, 0]).astype(int), np.rint(c[:, 1]).astype(int)
        assert np.all((hxx * hyy - hxy ** 2)[iv, iu] < 0)
        gap = np.linalg.norm(np.diff(c.reshape(SPEC.rows, SPEC.cols, 2), axis=1), axis=2).min()
        w = max(2, int(0.4 * gap))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        r = cv2.cornerSubPix(img.astype(np.float32), c.reshape(-1, 1, 2).copy(), (w, w), (-1, -1), crit)
        shifts.append(np.linalg.norm(r.reshape(-1, 2) - c, axis=1))
    shifts = np.concatenate(shifts)
    assert np.median(shifts) < 0.15 and np.percentile(shifts, 95) < 0.45


def test_a_corner_one_pixel_off_is_pulled_back(knocked_set):
    """The saddle test above can fail: truth moved by one pixel is refined back by about a pixel."""
    _, images, truth = knocked_set
    img, e = images[0], truth["images"][0]
    c = np.array(e["corners_px"], np.float32)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    moved = (c + np.array([1, 0], np.float32)).reshape(-1, 1, 2)
    r = cv2.cornerSubPix(img.astype(np.float32), moved, (2, 2), (-1, -1), crit)
    assert np.median(np.linalg.norm(r.reshape(-1, 2) - c, axis=1)) < 0.3


def test_poses_as_people_hold_a_board(knocked_set):
    """Board centres 150 to 600 mm from the mirror axis, below the mirror
    and above the ground; the board faces the mirror from the front."""
    calib, _, truth = knocked_set
    mcx, mcz = calib.mirror.axis_offset_mm
    ground_y = calib.mirror.apex_height_mm - calib.ground.mirror_height_mm
    for e in truth["images"]:
        R, t = np.array(e["R"]), np.array(e["t_mm"])
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
        C = R @ SPEC.centre() + t
        assert 150.0 - 1e-9 <= np.hypot(C[0] - mcx, C[2] - mcz) <= 600.0 + 1e-9
        assert ground_y < C[1] <= calib.mirror.apex_height_mm
        P = np.c_[np.array(e["board_mm"]), np.zeros(SPEC.n_corners)] @ R.T + t
        assert np.all(P[:, 1] > ground_y)
        assert np.array([mcx, calib.mirror.apex_height_mm, mcz]) @ R[:, 2] > t @ R[:, 2]  # mirror in front


def test_same_seed_same_frames_other_seed_differs():
    calib = calib_mod.reference()
    a, ta = mb.render_set(calib, BoardSpec(5, 6, 30.0), count=2, seed=11, progress=None)
    b, tb = mb.render_set(calib, BoardSpec(5, 6, 30.0), count=2, seed=11, progress=None)
    c, tc = mb.render_set(calib, BoardSpec(5, 6, 30.0), count=2, seed=12, progress=None)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and ta == tb
    assert not np.array_equal(a[0], c[0])


def test_files_and_corners_json_format(knocked_set, tmp_path):
    """truth.json reads back; corners.json has the keys of the OCamCalib
    sets' files and each corner's board position in the corners' order."""
    _, images, truth = knocked_set
    mb.write_set(tmp_path, images, truth)
    assert mb.load_truth(tmp_path / "truth.json") == json.loads(json.dumps(truth))
    doc = json.loads((tmp_path / "corners.json").read_text())
    assert set(doc) >= {"board", "convention", "source", "images"}
    assert doc["board"] == {"inner_corners": [7, 11], "square_mm": 30.0}
    for e in truth["images"]:
        item = doc["images"][e["file"]]
        assert set(item) == {"corners_px", "board_mm"}
        assert np.allclose(item["board_mm"], SPEC.object_points()[:, :2])
        assert (tmp_path / e["file"]).exists()
    with pytest.raises(InputError, match="catamap_mirror_boards"):
        (tmp_path / "bad.json").write_text('{"x": 1}')
        mb.load_truth(tmp_path / "bad.json")


def test_a_board_too_big_or_too_small_is_a_clear_error(tmp_path, capsys):
    view = mb.mirror_view(calib_mod.reference())
    with pytest.raises(BoardError, match="too small in the image"):
        mb.random_poses(view, BoardSpec(7, 11, 1.0), 1, np.random.default_rng(0))
    assert cli_main(["render-boards", "reference", "--board", "40x40", "--count", "1", "-o", str(tmp_path / "o")]) == 2
    assert "no pose of a 40x40 board" in capsys.readouterr().err
    assert cli_main(["render-boards", "reference", "--board", "7-11", "-o", str(tmp_path / "o")]) == 2


def test_command_writes_the_set(tmp_path, capsys):
    out = tmp_path / "set"
    assert cli_main(["render-boards", "reference", "--board", "5x6", "--square-mm", "30", "--count", "2",
                     "-o", str(out), "--seed", "4", "--noise", "1"]) == 0
    captured = capsys.readouterr()
    assert "rendered 2/2" in captured.err and "wrote 2 images" in captured.out
    truth = mb.load_truth(out / "truth.json")
    assert truth["render"]["noise_levels"] == 1.0 and len(truth["images"]) == 2
    assert cv2.imread(str(out / "board_01.png"), cv2.IMREAD_GRAYSCALE).shape == (480, 640)
