"""Field-line pixels on any carpet: a teal carpet, grey frames, JPEG, a
low-resolution frame and poor light against the renderer's truth; the
NuBot frame against the team's hand-picked whites; bright things that are
not lines."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from catamap.detect import lines as lines_mod
from catamap.detect.carpet import carpet_candidates
from catamap.detect.features import find_features
from catamap.detect.lines import detect_line_pixels
from catamap.detect.mask import mask_from_features
from catamap.model import calibration as calib_mod
from catamap.synth import render
from catamap.synth.scene import load_scene
from catamap.util.fileio import read_image

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
TEAL = [38, 96, 100]        # blue-green: G - max(R, B) < 0, the green test rejected it


def _scores(lp, truth, scale=1.0):
    """Recall (share of the truth line pixels within 1.5 px of a detection)
    and off-line share (detections more than 3 px from every truth point,
    which lie 1 cm apart: a far line's pixel spans hundreds of mm);
    ``scale`` < 1 for a frame shrunk after rendering."""
    T = (truth["line_points_px"] + 0.5) * scale - 0.5
    P = np.c_[lp.u_px, lp.v_px]
    recall = float((cKDTree(P).query(np.unique(np.rint(T), axis=0))[0] <= 1.5).mean())
    return recall, float((cKDTree(T).query(P)[0] > 3.0).mean())


@pytest.fixture(scope="module")
def teal():
    scene = load_scene("reference").replace(**{"carpet.rgb": TEAL})
    return render.render(calib_mod.reference(), scene, supersample=1, line_step_mm=10.0)


def _jpeg(img, quality):
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _grey2d(img):
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _grey3(img):
    return np.repeat(_grey2d(img)[..., None], 3, axis=2)


@pytest.mark.parametrize("name, make, min_recall, max_off", [
    ("teal", lambda im: im, 0.75, 0.05),
    ("teal-jpeg70", lambda im: _jpeg(im, 70), 0.7, 0.05),
    ("grey-2d", _grey2d, 0.75, 0.3),
    ("grey-3-equal-channels", _grey3, 0.75, 0.3),
    ("grey-jpeg70", lambda im: _jpeg(_grey3(im), 70), 0.7, 0.3),
])
def test_lines_on_a_teal_carpet_and_its_grey_copies(teal, name, make, min_recall, max_off):
    img, truth = teal
    lp = detect_line_pixels(make(img), truth["mask"])
    recall, off = _scores(lp, truth)
    assert recall >= min_recall, (name, recall, off)
    assert off <= max_off, (name, recall, off)


def test_lines_on_a_low_resolution_frame(teal):
    img, truth = teal
    scale = 461 / img.shape[1]
    small = cv2.resize(img, (461, int(round(img.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    mask = cv2.resize(truth["mask"], (small.shape[1], small.shape[0]), interpolation=cv2.INTER_NEAREST)
    lp = detect_line_pixels(small, mask)
    recall, off = _scores(lp, truth, scale)
    assert recall >= 0.6 and off <= 0.05, (recall, off)


def test_lines_in_poor_light():
    img, truth = render.render(None, "poor-light", supersample=1, line_step_mm=10.0)
    lp = detect_line_pixels(img, truth["mask"])
    recall, off = _scores(lp, truth)
    assert recall >= 0.45 and off <= 0.08, (recall, off)


def _carpet_with_things(seed=0):
    """A teal carpet with one white line, and bright things that are not
    lines: a white bar on the black robot body and the white lens housing
    ring on it, a wall (to the frame's edge) with a bright edge, a red shirt
    with a white stripe; (image, the line's row)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((200, 260, 3), np.float32)
    img[:] = (88, 107, 110)
    cv2.line(img, (10, 40), (140, 40), (235, 235, 230), 3, cv2.LINE_AA)        # the field line
    cv2.rectangle(img, (20, 100), (120, 195), (22, 22, 24), -1)                 # robot body
    cv2.line(img, (30, 178), (110, 178), (240, 240, 236), 3, cv2.LINE_AA)      # white bar on it
    cv2.circle(img, (70, 135), 18, (238, 238, 234), 3, cv2.LINE_AA)            # lens housing ring
    cv2.rectangle(img, (170, -5), (265, 205), (215, 205, 200), -1)              # a wall
    cv2.line(img, (170, -5), (170, 205), (245, 245, 240), 3, cv2.LINE_AA)      # its bright edge
    cv2.ellipse(img, (140, 90), (12, 25), 0, 0, 360, (200, 40, 40), -1)        # a red shirt
    cv2.line(img, (138, 75), (142, 105), (250, 250, 250), 2, cv2.LINE_AA)      # a white stripe on it
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), 40


def test_bright_things_that_are_not_lines_are_rejected():
    img, row = _carpet_with_things()
    lp = detect_line_pixels(img, np.ones(img.shape[:2], np.uint8))
    on = np.abs(lp.v_px - row) < 2.5
    assert on.sum() > 100                          # the line, along most of its 130 px
    # of some 420 px of bright ridges off the line, under 5 % pass (where a
    # side sample mixes white and black into the carpet's grey level)
    assert (~on).sum() <= 20, np.c_[lp.u_px[~on], lp.v_px[~on]]
    wall = lp.u_px > 160
    assert wall.sum() == 0


def test_grey_copy_rejects_the_dark_bordered_bars():
    img, row = _carpet_with_things()
    lp = detect_line_pixels(_grey2d(img), np.ones(img.shape[:2], np.uint8))
    on = np.abs(lp.v_px - row) < 2.5
    assert on.sum() > 100
    # without colour the shirt's stripe passes (red is the carpet's grey);
    # the wall's edge and the bars on the black body do not
    body = (lp.u_px > 20) & (lp.u_px < 120) & (lp.v_px > 100) & (lp.v_px < 195)
    assert body.sum() <= 5
    assert (lp.u_px > 160).sum() == 0


def _carpet_with_a_net(seed=0):
    """A green carpet with field lines that cross (an X, a T and an L, a
    small box of four corners) and, apart, a goal's net seen against the
    carpet: thin strands 11 px apart in two skewed directions over 150 x
    130 px.  Returns (image, the net's box (u0, v0, u1, v1))."""
    rng = np.random.default_rng(seed)
    img = np.zeros((300, 420, 3), np.float32)
    img[:] = (46, 120, 60)
    white = (235, 235, 230)
    cv2.line(img, (10, 60), (200, 60), white, 3, cv2.LINE_AA)       # X with the next
    cv2.line(img, (100, 10), (100, 150), white, 3, cv2.LINE_AA)
    cv2.line(img, (10, 200), (200, 200), white, 3, cv2.LINE_AA)     # T
    cv2.line(img, (60, 200), (60, 290), white, 3, cv2.LINE_AA)
    cv2.rectangle(img, (140, 230), (180, 260), white, 2, cv2.LINE_AA)   # a box, far away
    box = (240, 40, 390, 170)
    u0, v0, u1, v1 = box
    strands = img.copy()
    for k in range(-20, 30):
        a = (u0 + 11 * k, v0)
        cv2.line(strands, a, (a[0] + 40, v1), white, 1, cv2.LINE_AA)        # strands one way
        b = (u0, v0 + 11 * k)
        cv2.line(strands, b, (u1, b[1] + 30), white, 1, cv2.LINE_AA)        # and the other
    img[v0:v1, u0:u1] = strands[v0:v1, u0:u1]
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), box


def test_a_goal_net_seen_against_the_carpet_is_not_lines():
    img, (u0, v0, u1, v1) = _carpet_with_a_net()
    lp = detect_line_pixels(img, np.ones(img.shape[:2], np.uint8))
    on_net = (lp.u_px > u0 - 4) & (lp.u_px < u1 + 4) & (lp.v_px > v0 - 4) & (lp.v_px < v1 + 4)
    assert on_net.sum() <= 30, on_net.sum()
    # the field's crossings stay: the lines along most of their length, at the crossings too
    assert (lp.u_px < 220).sum() > 700
    for u, v in ((100, 60), (60, 200), (140, 230), (180, 260)):
        assert (np.hypot(lp.u_px - u, lp.v_px - v) < 6).sum() >= 3, (u, v)
    without = lines_mod._off_meshes
    try:
        lines_mod._off_meshes = lambda uu, vv, nx, ny, keep, shape: keep
        assert (detect_line_pixels(img, np.ones(img.shape[:2], np.uint8)).u_px > u0 - 4).sum() > 300
    finally:
        lines_mod._off_meshes = without


def _edge_of_a_lab_carpet(seed=0):
    """A robot at the corner of a lab's green carpet: the warm grey floor
    beyond it covers most of the ground near the robot (the dark body in the
    middle), the carpet one quadrant with a box of white lines on it.
    Returns (image, mask, the lines' pixels as (N, 2) u, v)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((240, 320, 3), np.float32)
    img[:] = (118, 108, 96)                                     # the floor
    img[120:, :150] = (46, 120, 60)                             # the carpet
    cv2.circle(img, (160, 120), 45, (22, 22, 24), -1)          # the robot's body
    white = (235, 235, 230)
    segs = [((20, 140), (130, 140)), ((20, 140), (20, 230)), ((75, 180), (130, 180)), ((75, 180), (75, 230))]
    for a, b in segs:
        cv2.line(img, a, b, white, 3, cv2.LINE_AA)
    img += rng.normal(0, 3, img.shape)
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.circle(mask, (160, 120), 155, 1, -1)
    cv2.circle(mask, (160, 120), 48, 0, -1)
    truth = np.concatenate([np.linspace(a, b, int(np.hypot(b[0] - a[0], b[1] - a[1])) + 1) for a, b in segs])
    return np.clip(img, 0, 255).astype(np.uint8), mask, truth


def test_lines_at_the_edge_of_a_carpet_that_the_floor_outweighs():
    img, mask, truth = _edge_of_a_lab_carpet()
    cands = carpet_candidates(lines_mod.smoothed(img), mask)
    # the dominant ground colour is the floor; the carpet is the second candidate
    assert len(cands) == 2
    assert cands[0].distance(np.float32([118, 108, 96])) < 3 < cands[0].distance(np.float32([46, 120, 60]))
    assert cands[1].distance(np.float32([46, 120, 60])) < 3
    lp = detect_line_pixels(img, mask)
    d = cKDTree(np.c_[lp.u_px, lp.v_px]).query(truth)[0]
    inner = (truth[:, 0] > 25) & (truth[:, 1] < 225)        # the segments' ends fade into the mask's
    assert (d[inner] <= 1.5).mean() > 0.8
    assert (cKDTree(truth).query(np.c_[lp.u_px, lp.v_px])[0] > 3).mean() < 0.05
    # the floor as the carpet finds (almost) none of them
    assert len(detect_line_pixels(img, mask, carpet=cands[0])) < 0.2 * len(lp)


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real is absent (the real frames are not in the repo)")
def test_nubot_frame_recall_against_the_teams_whites():
    img = read_image(REAL / "nubot-robot1-field-a.png")
    whites = np.loadtxt(REAL / "nubot-robot1-whites.txt")
    d = find_features(img).to_dict()
    mask = mask_from_features(d["image_size_px"], d)
    lp = detect_line_pixels(img, mask)
    dist = cKDTree(np.c_[lp.u_px, lp.v_px]).query(whites)[0]
    assert (dist <= 1.5).mean() >= 0.8
    # of the whites the mask lets the detector see (it hides the lens and
    # the robot, where the centre circle lies in this frame), nearly all
    seen = cv2.erode(mask, np.ones((5, 5), np.uint8))[whites[:, 1].astype(int), whites[:, 0].astype(int)] > 0
    assert (dist[seen] <= 1.5).mean() >= 0.9
