"""A real robot with an unknown mirror (NuBot, ../shared/data): catamap's
conic fit against the team's own calibration on the team's line pixels."""

import sys
from pathlib import Path

import pytest
from conftest import SHARED_DATA

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

REAL = SHARED_DATA / "real"
pytestmark = pytest.mark.skipif(not (REAL / "nubot-robot1-field-a.png").exists(),
                                reason=f"real images not found in {REAL}")


def test_nubot_fit_beats_the_teams_calibration_on_their_own_pixels():
    import nubot_study as nubot

    from catamap.detect.features import find_features
    from catamap.util.fileio import read_image

    img = read_image(REAL / "nubot-robot1-field-a.png")
    whites = nubot.load_whites(REAL / "nubot-robot1-whites.txt")
    assert whites.shape == (2907, 2)
    feats = find_features(img, None, posts=False, body=False)
    res = nubot.calibrate_nubot(img, whites, feats)
    cmp = nubot.compare(res, whites)
    for name, n_min in (("whites", 1000), ("catamap_pixels", 100)):
        c = cmp[name]
        assert c["points"] > n_min
        # the team's model about its optical centre, fitted for ten minutes
        # by a genetic search, against one conic fit to the frame
        assert c["catamap_median_mm"] < c["team_median_mm"], (name, c)
        assert c["catamap_median_mm"] < 30.0, (name, c)
    assert res.calib.mirror.profile == "conic"
