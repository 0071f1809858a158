"""The carpet colour model: learned from the frame, any carpet colour, grey
frames, shadows kept, walls and white things rejected."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from catamap.detect.carpet import CarpetModel, carpet_model, chroma, is_grey

TEAL = (88, 107, 110)       # the NuBot carpet as its camera sees it (G - max(R, B) < 0)
GREEN = (48, 118, 70)
BLUE = (40, 70, 130)
WALL = (205, 130, 139)      # the pinkish wall of the NuBot lab


def _frame(carpet, seed=0, noise=6.0, size=240):
    """A mirror-like frame: carpet in the middle, a wall ring outside, a few
    bright and dark blobs; the mask is the disc."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    c = size / 2
    vv, uu = np.mgrid[0:size, 0:size]
    r = np.hypot(uu - c, vv - c)
    img[:] = carpet
    img[r > 0.72 * c] = WALL
    img[(r > 0.85 * c)] = (230, 228, 225)
    # a shadow and vignetting: the carpet's chroma must not move
    img *= (1.0 - 0.3 * (r / c) ** 2)[..., None]
    img[(uu > c) & (vv > c) & (r < 0.6 * c)] *= 0.6
    img += rng.normal(0, noise, img.shape)
    mask = (r < 0.95 * c).astype(np.uint8)
    return np.clip(img, 0, 255).astype(np.uint8), mask


@pytest.mark.parametrize("carpet", [TEAL, GREEN, BLUE])
def test_the_model_finds_the_carpet_whatever_its_colour(carpet):
    img, mask = _frame(carpet)
    m = carpet_model(img, mask)
    assert not m.grey
    # the chroma centre is the carpet's, not the wall's nor a fixed green
    assert np.hypot(*(m.chroma_mean - chroma(np.array(carpet, np.float32)))) < 0.02
    c = img.shape[0] // 2
    assert m.distance(img[c - 30, c - 30].astype(np.float32)) < 3.0
    # in the shadow (0.6 of the light) the carpet is still carpet
    assert m.distance(img[c + 25, c + 25].astype(np.float32)) < 3.0
    # walls, a red shirt and the black robot body are not (the lines' white
    # is told apart by the detector: a side must be darker than the line)
    for other in (WALL, (200, 40, 40), (20, 20, 22)):
        assert m.distance(np.array(other, np.float32)) > 5.0, other
    assert 0.5 < m.fraction <= 1.0


def test_carpet_mixed_with_the_lines_white_still_counts():
    img, mask = _frame(TEAL)
    white = np.array([240, 240, 236], np.float32)
    m = dataclasses.replace(carpet_model(img, mask), white_chroma=chroma(white))
    teal = np.array(TEAL, np.float32)
    # a carpet pixel with 40 % of a line in it: its chroma is forgiven, the
    # brightening counts
    mix = 0.6 * teal + 0.4 * white
    mix_chroma_only = mix * (teal.mean() / mix.mean())
    assert m.distance(mix_chroma_only) < 1.5
    # the same share of the pink wall looks less like carpet, the wall itself not at all
    wall_mix = 0.6 * teal + 0.4 * np.array(WALL, np.float32)
    assert m.distance(wall_mix * (teal.mean() / wall_mix.mean())) > m.distance(mix_chroma_only) + 1.0
    assert m.distance(np.array(WALL, np.float32)) > 5.0


def test_grey_frames_use_luminance_only():
    img, mask = _frame(TEAL)
    g2 = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    g3 = np.repeat(g2[..., None], 3, axis=2)
    assert is_grey(g2) and is_grey(g3) and not is_grey(img)
    # a grey frame through JPEG keeps (nearly) equal channels
    ok, buf = cv2.imencode(".jpg", g3, [cv2.IMWRITE_JPEG_QUALITY, 70])
    assert is_grey(cv2.imdecode(buf, cv2.IMREAD_COLOR))
    for g in (g2, g3):
        m = carpet_model(g, mask)
        assert m.grey
        carpet_l = float(np.median(g2[mask > 0][:2000]))
        assert abs(np.exp(m.log_l_median) - np.median(g2[100:140, 100:140])) < 0.25 * carpet_l
        # the bright surroundings are far from the carpet's level
        assert m.distance(np.float32(230.0)) > 5.0
        assert m.distance(np.float32(np.exp(m.log_l_median))) < 0.5


def test_an_empty_mask_gives_a_model_that_says_so():
    img, _ = _frame(TEAL)
    m = carpet_model(img, np.zeros(img.shape[:2], np.uint8))
    assert isinstance(m, CarpetModel) and m.fraction == 0.0
