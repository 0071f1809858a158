"""Checkerboard corners in mirror images against the OCamCalib toolbox's
corners, the verdicts for frames without the board, and corners.json."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA

from catamap.calibrate.boards.corners import (
    BoardCorners,
    board_points_mm,
    check_given_corners,
    detect_board_images,
    find_board_corners,
    load_corners_json,
    match_to_reference,
)
from catamap.model import calibration as calib_mod
from catamap.synth.chessboard import BoardSpec
from catamap.synth.mirror_boards import render_set
from catamap.util.fileio import InputError

OCAM = SHARED_DATA / "ocamcalib"
REAL = SHARED_DATA / "real"
needs_ocam = pytest.mark.skipif(not OCAM.is_dir(), reason="../shared/data/ocamcalib is absent (not in the repo)")
# toolbox grids off the image's junctions (docs/decisions.md): mei 004 (7 corners), 007 (1 px shift), 008
BROKEN_REF = {"imgMei_004.jpg", "imgMei_007.jpg", "imgMei_008.jpg"}


@pytest.fixture(scope="module")
def detections():
    """Each shared set: (refs, found) for its images, detected once per module."""
    out = {}
    for name in ("vmr", "mei"):
        (cols, rows), square, refs = load_corners_json(OCAM / name / "corners.json")
        found = detect_board_images([Path(r.file) for r in refs], cols, rows, square)
        out[name] = (refs, found)
    return out


@needs_ocam
@pytest.mark.parametrize("name", ["vmr", "mei"])
def test_corners_match_the_toolbox(detections, name):
    refs, found = detections[name]
    assert all(f.corners_px is not None and f.reason == "found" for f in found), [f.reason for f in found]
    d = np.concatenate([match_to_reference(f, r) for f, r in zip(found, refs)
                        if Path(r.file).name not in BROKEN_REF])
    assert np.median(d) <= 0.3
    assert np.mean(d <= 1.0) >= 0.90
    for f in found:
        assert f.corners_px.shape == f.board_mm.shape == (len(refs[0].board_mm), 2)


@needs_ocam
def test_grid_labelling_is_a_grid(detections):
    """corners_px[k] <-> board_mm[k]: board neighbours are image neighbours (steps of one spacing)."""
    for f in detections["vmr"][1] + detections["mei"][1]:
        bm, px = f.board_mm, f.corners_px
        s = np.min(np.linalg.norm(bm[1:] - bm[0], axis=1))
        nb = np.isclose(np.linalg.norm(bm[:, None] - bm[None], axis=2), s)
        d = np.linalg.norm(px[:, None] - px[None], axis=2)
        # every corner's nearest image corner is one of its board neighbours
        np.fill_diagonal(d, np.inf)
        assert nb[np.arange(len(px)), d.argmin(axis=1)].all(), f.file


@needs_ocam
def test_toolbox_corner_offset_is_caught():
    """mei 007's toolbox corners sit 1 px left of the junctions: ours do not follow them."""
    (cols, rows), square, refs = load_corners_json(OCAM / "mei" / "corners.json")
    ref = next(r for r in refs if r.file.endswith("imgMei_007.jpg"))
    f = find_board_corners(cv2.imread(ref.file), cols, rows, square, path=ref.file)
    shift = np.median(f.corners_px - ref.corners_px[np.argmin(
        np.linalg.norm(f.corners_px[:, None] - ref.corners_px[None], axis=2), axis=1)], axis=0)
    assert abs(shift[0] - 1.0) < 0.25 and abs(shift[1]) < 0.25   # our saddles sit ~0.1 px from cornerSubPix


@needs_ocam
def test_wrong_board_size_says_what_was_seen():
    g = cv2.imread(str(OCAM / "vmr" / "VMRImage0.jpg"), cv2.IMREAD_GRAYSCALE)
    r = find_board_corners(g, 7, 8, 30.0, path="x")
    assert r.corners_px is None
    assert r.reason.startswith("found 6x7 corners, expected 7x8")
    t = find_board_corners(g, 7, 6, 30.0)           # the same board named rows-first
    assert t.corners_px is not None and t.corners_px.shape == (42, 2)


@needs_ocam
def test_board_cut_by_the_image_edge_says_so():
    g = cv2.imread(str(OCAM / "vmr" / "VMRImage0.jpg"), cv2.IMREAD_GRAYSCALE)
    r = find_board_corners(g[:, :760], 6, 7, 30.0)
    assert r.corners_px is None and r.reason.endswith("the board runs past the image edge")
    assert r.image_size == (760, 768)


@needs_ocam
def test_smaller_grid_given_takes_a_sub_grid_and_says_so():
    g = cv2.imread(str(OCAM / "vmr" / "VMRImage3.jpg"), cv2.IMREAD_GRAYSCALE)
    r = find_board_corners(g, 5, 7, 30.0)
    assert r.reason == "found" and r.corners_px.shape == (35, 2)
    assert "shows" in r.note and "5x7" in r.note


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real is absent (the real frames are not in the repo)")
def test_field_frame_has_no_board():
    g = cv2.imread(str(REAL / "nubot-robot1-field-a.png"))
    r = find_board_corners(g, 6, 7, 30.0, path="field")
    assert r.corners_px is None and r.reason == "no chessboard pattern"
    assert r.image_size == (g.shape[1], g.shape[0]) and r.board_mm.shape == (42, 2)


@pytest.mark.parametrize("img", [np.zeros((120, 160), np.uint8), np.full((64, 64, 3), 200, np.uint8),
                                 np.zeros((5, 5), np.uint8)])
def test_blank_images_have_no_board(img):
    r = find_board_corners(img, 6, 7, 30.0)
    assert r.corners_px is None and r.reason == "no chessboard pattern"


def _synthetic_board(cols, rows, sq=14.0, bend=0.002, blur=0.8, ss=4, seed=0):
    """A checkerboard bent by a radial distortion, area-sampled (ss x ss per
    pixel), blurred and noisy: (uint8 image, (rows * cols, 2) true corners px)."""
    h, w = 300, 360
    cx, cy = w / 2, h / 2
    x0, y0 = -(cols + 1) / 2, -(rows + 1) / 2

    def board(u, v):     # board coordinates (squares) seen at pixel position u, v
        k = 1 + bend * ((u - cx) ** 2 + (v - cy) ** 2) / 100
        return (u - cx) * k / sq, (v - cy) * k / sq

    o = (np.arange(ss) + 0.5) / ss - 0.5
    v, u = np.mgrid[0:h * ss, 0:w * ss] / ss + o[0]
    x, y = board(u, v)
    inside = (x > x0) & (x < -x0) & (y > y0) & (y < -y0)
    fine = np.where(inside & ((np.floor(x - x0) + np.floor(y - y0)) % 2 == 0), 30.0, 220.0)
    img = fine.reshape(h, ss, w, ss).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), blur) + np.random.default_rng(seed).normal(0, 2, (h, w))
    # true corners: invert the distortion per corner by Newton on the radius
    i, j = np.divmod(np.arange(rows * cols), cols)
    bx, by = (x0 + 1 + j) * sq, (y0 + 1 + i) * sq        # undistorted offsets from the centre, px
    rb = np.hypot(bx, by)
    r = rb.copy()
    for _ in range(30):
        r -= (r * (1 + bend * r * r / 100) - rb) / (1 + 3 * bend * r * r / 100)
    scale = np.where(rb > 0, r / np.maximum(rb, 1e-12), 1.0)
    truth = np.stack([cx + bx * scale, cy + by * scale], axis=1)   # the samples put pixel centres at integers
    return np.clip(img, 0, 255).astype(np.uint8), truth


def test_synthetic_bent_board_corners_are_junctions():
    img, _ = _synthetic_board(6, 5)
    r = find_board_corners(img, 6, 5, 20.0)
    assert r.reason == "found"
    # each corner sits on a junction: the four quadrants around it alternate dark / bright
    for u, v in r.corners_px:
        q = [img[int(round(v + dv)), int(round(u + du))] for du, dv in ((3, 3), (-3, 3), (-3, -3), (3, -3))]
        assert (q[0] > 125) == (q[2] > 125) != (q[1] > 125) == (q[3] > 125)


@pytest.mark.parametrize("sq, blur", [(14.0, 0.8), (8.0, 1.2)])
def test_synthetic_corners_against_their_truth(sq, blur):
    """Area-sampled, blurred, noisy bent boards: the corners land on the true junctions."""
    img, truth = _synthetic_board(7, 5, sq=sq, blur=blur, bend=0.001)
    r = find_board_corners(img, 7, 5, 20.0)
    assert r.reason == "found"
    d = match_to_reference(r, BoardCorners("t", truth, board_points_mm(7, 5, 20.0), "found", (360, 300)))
    assert np.median(d) < 0.1 and d.max() < 0.3


def test_board_points_are_row_major():
    b = board_points_mm(6, 7, 30.0)
    assert b.shape == (42, 2) and b[1].tolist() == [0.0, 30.0] and b[6].tolist() == [30.0, 0.0]


def test_match_to_reference_undoes_flips():
    a = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0), indexing="xy"), axis=2) * 10   # (3, 4, 2)
    ref = BoardCorners("r", a.reshape(-1, 2), board_points_mm(4, 3, 1.0), "found", (50, 50))
    for g in (a[::-1], a[:, ::-1], a[::-1, ::-1]):
        f = BoardCorners("f", g.reshape(-1, 2) + 0.1, board_points_mm(4, 3, 1.0), "found", (50, 50))
        assert np.allclose(match_to_reference(f, ref), np.hypot(0.1, 0.1))
    none = BoardCorners("f", None, ref.board_mm, "no chessboard pattern", (50, 50))
    assert np.isnan(match_to_reference(none, ref)).all()


def _json(tmp_path, doc, image=True):
    if image:
        cv2.imwrite(str(tmp_path / "a.png"), np.zeros((20, 30), np.uint8))
    p = tmp_path / "corners.json"
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return p


def test_load_corners_json_reads_the_format(tmp_path):
    pts = [[1.0 + i, 2.0] for i in range(4)]
    p = _json(tmp_path, {"board": {"inner_corners": [2, 2], "square_mm": 5},
                         "images": {"a.png": {"corners_px": pts, "board_mm": [[0, 0], [0, 5], [5, 0], [5, 5]]}}})
    (cols, rows), sq, dets = load_corners_json(p)
    assert (cols, rows, sq) == (2, 2, 5.0)
    assert dets[0].image_size == (30, 20) and dets[0].file == str(tmp_path / "a.png")
    assert np.allclose(dets[0].corners_px, pts) and dets[0].reason == "found"


@pytest.mark.parametrize("doc, words", [
    ("{not json", "not a readable JSON"),
    ({"images": {}}, "board"),
    ({"board": {"inner_corners": [2, 2], "square_mm": 5}, "images": {"a.png": {"corners_px": [[1, 2]]}}},
     "images.a.png.corners_px"),
    ({"board": {"inner_corners": [2, 2], "square_mm": 5},
      "images": {"gone.png": {"corners_px": [[1, 2]] * 4}}}, "gone.png"),
    ({"board": {"inner_corners": [2, 2], "square_mm": 5},
      "images": {"a.png": {"corners_px": [[1, 2], [2, 2], [35, 3], [4, 4]]}}},
     "corner 2 at (35, 3) lies outside the 30 x 20 image"),
])
def test_load_corners_json_errors_name_file_and_key(tmp_path, doc, words):
    p = _json(tmp_path, doc)
    with pytest.raises(InputError) as e:
        load_corners_json(p)
    assert str(p) in str(e.value) and words in str(e.value)


def _checker(square_px=12, cols=5, rows=4, at=(20, 16)):
    """A flat checkerboard image and its inner corners (pixel centres, row-major (rows, cols))."""
    h, w = at[1] + (rows + 1) * square_px + 20, at[0] + (cols + 1) * square_px + 20
    img = np.full((h, w), 200, np.uint8)
    for i in range(rows + 1):
        for j in range(cols + 1):
            if (i + j) % 2 == 0:
                y0, x0 = at[1] + i * square_px, at[0] + j * square_px
                img[y0:y0 + square_px, x0:x0 + square_px] = 40
    i, j = np.divmod(np.arange(rows * cols), cols)
    corners = np.stack([at[0] + (j + 1) * square_px - 0.5, at[1] + (i + 1) * square_px - 0.5], axis=1)
    return cv2.GaussianBlur(img, (0, 0), 0.8), corners.astype(float), board_points_mm(cols, rows, 10.0)


def test_given_corners_are_checked_against_the_junctions():
    img, corners, board = _checker()
    given = corners.copy()
    given[:5, 0] += 1.0                         # a row of corners 1 px right: moved back
    given[7] += 6.0                             # one in the middle of its square: no junction
    chk = check_given_corners(img, given, board)
    assert chk.on_junction.sum() == len(given) - 1 and not chk.on_junction[7]
    assert np.abs(chk.refined_px[chk.on_junction] - corners[chk.on_junction]).max() < 0.1
    assert chk.summary()["off_junction"] == 1
    tiny = check_given_corners(img[:12, :12], np.full((20, 2), 5.0), board)
    assert not tiny.on_junction.any()           # too small to refine in: nothing vouched for


def test_unreadable_image_is_one_input_error(tmp_path):
    bad = tmp_path / "x.jpg"
    bad.write_bytes(b"not an image")
    with pytest.raises(InputError, match="x.jpg"):
        detect_board_images([bad], 6, 7, 30.0)


def test_progress_is_called_per_image(tmp_path):
    p = tmp_path / "blank.png"
    cv2.imwrite(str(p), np.zeros((40, 40), np.uint8))
    calls = []
    out = detect_board_images([p, p], 6, 7, 30.0, progress=lambda i, n, r: calls.append((i, n, r.reason)))
    assert calls == [(0, 2, "no chessboard pattern"), (1, 2, "no chessboard pattern")] and len(out) == 2


@pytest.fixture(scope="module")
def rendered():
    """Three 7x11 boards seen through the reference robot's mirror by render-boards, with true corners."""
    spec = BoardSpec(7, 11, 30.0)
    images, truth = render_set(calib_mod.reference(), spec, count=3, seed=3, supersample=4, progress=None)
    return spec, images, truth


def test_corners_on_catamap_renders_against_the_truth(rendered):
    spec, images, truth = rendered
    d = []
    for img, e in zip(images, truth["images"]):
        r = find_board_corners(img, spec.cols, spec.rows, spec.square_mm, path=e["file"])
        assert r.reason == "found", (e["file"], r.reason)
        ref = BoardCorners(e["file"], np.array(e["corners_px"]), np.array(e["board_mm"]), "found", r.image_size)
        d.append(match_to_reference(r, ref))
    d = np.concatenate(d)
    assert np.median(d) < 0.05 and np.percentile(d, 95) < 0.15 and d.max() < 0.5
