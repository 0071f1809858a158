"""The map's uncertainty from a fit's covariance, checked against the trace
itself: a known spread of one parameter must move the ground points by
what re-tracing with that parameter moved shows."""

import numpy as np
import pytest

from catamap.calibrate.map_sigma import map_sigma_by_distance
from catamap.maps.distance_map import compute_map
from catamap.model import project, trace
from catamap.model.presets import knocked_preset


def _moved_by(calib, key, step, r_mm):
    """Median over a ring at r_mm of how far the ground point of each ring pixel moves when key moves by step."""
    phi = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    u, v, st = project.pixel_from_ground(calib, r_mm * np.cos(phi), r_mm * np.sin(phi))
    ok = st == 0
    x0, y0, _ = trace.ground_from_pixel(calib, u[ok], v[ok])
    moved = calib.with_values({key: float(calib.get(key)) + step})
    x1, y1, _ = trace.ground_from_pixel(moved, u[ok], v[ok])
    return float(np.median(np.hypot(x1 - x0, y1 - y0)))


def _resolution_at(calib, r_mm):
    """The distance map's median resolution on a 100 mm band at r_mm."""
    m = compute_map(calib)
    ring = (m.status == 0) & (np.abs(np.hypot(m.x_mm, m.y_mm) - r_mm) < 50.0)
    return float(np.median(m.resolution_mm_per_px[ring]))


def test_one_parameter_spread_moves_the_map_as_the_trace_does():
    c = knocked_preset()
    keys = ["ground.mirror_height_mm", "camera.focal_mm"]
    # 10 mm of mirror height, the focal length known exactly
    rows = map_sigma_by_distance(c, keys, np.diag([10.0 ** 2, 0.0]), radii_mm=(1000.0, 3000.0))
    for row in rows:
        assert row["points"] == 36
        want = _moved_by(c, "ground.mirror_height_mm", 10.0, row["r_mm"])
        assert row["sigma_mm"] == pytest.approx(want, rel=0.02)
    # a larger height scales every ground point: 10 mm of 680 is 1.5 % of the distance
    assert rows[1]["sigma_mm"] == pytest.approx(3000.0 * 10.0 / c.ground.mirror_height_mm, rel=0.1)
    # the resolution is the map's own there
    assert rows[0]["resolution_mm_per_px"] == pytest.approx(_resolution_at(c, 1000.0), rel=0.05)


def test_correlated_parameters_that_cancel_leave_the_map_still():
    """Two parameters whose moves cancel on the ground (a perfectly
    anti-correlated pair) leave no spread; uncorrelated, they add."""
    c = knocked_preset()
    keys = ["ground.mirror_height_mm", "ground.mirror_height_mm"]
    anti = map_sigma_by_distance(c, keys, np.array([[25.0, -25.0], [-25.0, 25.0]]), radii_mm=(2000.0,))
    assert anti[0]["sigma_mm"] < 1e-6
    both = map_sigma_by_distance(c, keys, np.array([[25.0, 25.0], [25.0, 25.0]]), radii_mm=(2000.0,))
    one = map_sigma_by_distance(c, keys[:1], np.array([[25.0]]), radii_mm=(2000.0,))
    assert both[0]["sigma_mm"] == pytest.approx(2 * one[0]["sigma_mm"], rel=1e-6)


def test_a_ring_out_of_view_and_a_wrong_covariance():
    c = knocked_preset()
    far = map_sigma_by_distance(c, ["camera.focal_mm"], [[0.01]], radii_mm=(1e6,))
    assert far[0]["points"] == 0 and np.isnan(far[0]["sigma_mm"])
    with pytest.raises(ValueError, match="expected"):
        map_sigma_by_distance(c, ["camera.focal_mm", "mirror.apex_height_mm"], np.eye(3))


def test_a_point_half_a_pixel_from_the_rim_gets_nan_not_an_error():
    # a ring point the image sees, whose half-pixel neighbour misses the mirror: LAPACK
    # fails a whole batch on one NaN (seen on an unknown-mirror fit of a fresh stress draw)
    from catamap.calibrate import map_sigma

    c = knocked_preset()
    m = compute_map(c)
    valid = m.status == 0
    edge = valid & ~np.roll(valid, -1, axis=1)          # valid, its right neighbour not
    edge[:, -1] = False
    jj, ii = np.nonzero(edge)
    j, i = jj[len(jj) // 2], ii[len(ii) // 2]
    inner = np.argwhere(valid & np.roll(valid, 3, axis=0) & np.roll(valid, -3, axis=0)
                        & np.roll(valid, 3, axis=1) & np.roll(valid, -3, axis=1))[1000]
    # a sub-pixel position there that is seen, half a pixel from one that is not
    us = i + np.arange(0.0, 1.0, 0.02)
    ok_here = trace.ground_from_pixel(c, us, np.full(us.size, float(j)))[2] == 0
    ok_next = trace.ground_from_pixel(c, us + 0.5, np.full(us.size, float(j)))[2] == 0
    at = us[ok_here & ~ok_next][0]
    u = np.array([at, inner[1]], float)
    v = np.array([j, inner[0]], float)
    res = map_sigma._resolution(c, u, v)
    assert np.isnan(res[0]) and np.isfinite(res[1]) and res[1] > 0
    assert res[1] == pytest.approx(float(m.resolution_mm_per_px[inner[0], inner[1]]), rel=0.05)
