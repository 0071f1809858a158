"""The map error against a true map: zero for the truth itself, and the
shift of a robot centre offset shows at every distance."""

import numpy as np

from catamap.calibrate.evaluate import map_error_by_distance
from catamap.maps.distance_map import compute_map


def test_truth_against_itself_and_a_shifted_centre(ref):
    t = compute_map(ref)
    rows = map_error_by_distance(ref, t.x_mm, t.y_mm, t.status)
    assert [r["r_mm"] for r in rows] == [1000, 2000, 3000, 5000]
    assert all(r["count"] > 100 and r["median_mm"] < 1e-3 for r in rows)
    moved = ref.with_values({"robot.center_offset_mm": [7.0, 0.0]})
    rows = map_error_by_distance(moved, t.x_mm, t.y_mm, t.status)
    assert all(abs(r["median_mm"] - 7.0) < 0.01 for r in rows)
    assert all(np.isfinite(r["resolution_mm_per_px"]) for r in rows)
