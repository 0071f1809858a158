"""A real robot whose mirror is unknown (NuBot, ../shared/data): the team's
own calibration on its own pixels, and catamap's --mirror unknown path run
on the same frame (bench/nubot_compare.py)."""

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

REAL = SHARED_DATA / "real"
pytestmark = pytest.mark.skipif(not (REAL / "nubot-robot1-field-a.png").exists(),
                                reason=f"real images not found in {REAL}")


def test_the_teams_model_puts_its_own_pixels_on_the_certain_lines():
    """The bench's reference: the team's radial model maps most of its
    hand-picked pixels within a few cm of the lab field's certain lines."""
    import nubot_compare as nc

    whites = nc.load_whites(REAL / "nubot-robot1-whites.txt")
    assert whites.shape == (2907, 2)
    field = nc.certain_lab_lines()
    x, y = nc.team_ground_from_pixel(whites[:, 0], whites[:, 1])
    pose = nc.search_pose(x, y, field)
    d = field.distance_to_lines(*nc.field_from_robot(pose, x, y))
    near = d < 150.0
    assert near.sum() > 1000
    assert np.median(d[near]) < 40.0


def test_unknown_mirror_beats_the_team_on_their_pixels():
    """Issue 13 item 7's target on frame a: catamap with no base beats the
    team's model on the team's pixels, at the team's scale (a map shrunk
    onto a few lines would win on distance alone), robot frames within 1 deg.
    Measured 14.2 to 14.6 mm against the team's 35.3, scale 0.97."""
    import nubot_compare as nc

    row = nc.nubot_rows(("a",))[0]
    assert "error" not in row, row
    assert row["points"] > 1000
    assert 0.9 < row["scale_vs_team"] < 1.1, row
    assert row["catamap_median_mm"] < row["team_median_mm"], row
    assert abs(row["frame_angle_deg"]) < 1.0, row
