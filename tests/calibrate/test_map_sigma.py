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


def _linear_fit(A: np.ndarray, sig: np.ndarray, keys: list):
    """A FitResult of a linear least-squares fit in z = theta / sig: data rows A (m, n + p), an identity
    prior on the first n entries (the parameters), none on the last p (the poses)."""
    from catamap.calibrate.field_fit import FitResult

    n = sig.size
    prior = np.zeros((n, A.shape[1]))
    prior[:, :n] = np.eye(n)
    J = np.vstack([A, prior])
    info = J.T @ J
    cov = np.linalg.inv(info)[:n, :n] * np.outer(sig, sig)
    params = [{"key": k, "start": 0.0, "value": 0.0, "sigma": float(np.sqrt(cov[i, i])), "prior_sigma": float(s),
               "determined": False} for i, (k, s) in enumerate(zip(keys, sig))]
    return FitResult(calib=None, poses=[(0.0, 0.0, 0.0)], params=params, held=[], cost_px={}, residuals_mm=[],
                     residuals_px=[], ranges_mm=[], azimuth_rad=[], timings_ms={}, ambiguous_poses=[[]],
                     n_points=[A.shape[0]], param_cov=cov, information=info), J


def test_a_prior_tighter_than_the_key_is_known_counts_the_keys_real_spread():
    """A fit that holds a key at a tight prior about a start that is off by
    the key's real spread errs by more than its covariance says: simulated
    fits of a linear problem give the mean squared error that
    field_fit.parameter_mse states."""
    from catamap.calibrate.field_fit import parameter_mse

    rng = np.random.default_rng(3)
    keys = ["camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]", "ground.mirror_height_mm"]
    sig = np.array([0.3, 0.3, 40.0])
    A = rng.normal(0.0, 1.0, (40, 5)) * [0.4, 0.2, 3.0, 1.0, 1.0]    # two weakly seen tilts, a height, two poses
    fit, J = _linear_fit(A, sig, keys)
    real = {keys[0]: 1.0, keys[1]: 1.0}
    want = parameter_mse(fit, real)
    # the same keys' spread no wider than the prior: the fit's own covariance
    np.testing.assert_allclose(parameter_mse(fit, {keys[0]: 0.2}), fit.param_cov, rtol=1e-9, atol=1e-15)
    # simulate: true z from the real spread (poses anywhere), unit noise, the fit's ridge solution
    spread_z = np.r_[1.0 / 0.3, 1.0 / 0.3, 1.0, 5.0, 5.0]
    errs = []
    for _ in range(4000):
        z_true = rng.normal(0.0, 1.0, 5) * spread_z
        b = np.r_[A @ z_true + rng.normal(0.0, 1.0, A.shape[0]), np.zeros(3)]
        z_hat = np.linalg.lstsq(J, b, rcond=None)[0]
        errs.append((z_hat - z_true)[:3] * sig)
    got = np.cov(np.array(errs).T, bias=True) + np.outer(np.mean(errs, 0), np.mean(errs, 0))
    np.testing.assert_allclose(np.sqrt(np.diag(got)), np.sqrt(np.diag(want)), rtol=0.05)
    # and the tilts err well beyond what the tight prior's covariance says
    assert np.all(np.diag(want)[:2] > 2.0 * np.diag(fit.param_cov)[:2])


def test_a_field_fit_given_a_keys_real_spread_states_its_mean_squared_error():
    """fit_field with ``spread`` fits the same values and states the mean
    squared error of parameter_mse as its covariance: wider on the tilts it
    holds at 0.3 degree than their prior's covariance, the same elsewhere
    but for what the tilts share. The unknown mirror's fits give the tilts'
    unmeasured spread."""
    from catamap.calibrate import unknown_mirror
    from catamap.calibrate.field_fit import TILT_UNMEASURED_SIGMA_DEG, fit_field, parameter_mse
    from catamap.calibrate.frames import prepare_frame
    from catamap.calibrate.rim_lens import TILT_KEYS
    from catamap.model.presets import random_knock
    from catamap.synth import render
    from catamap.synth.field import load_field
    from catamap.synth.scene import load_scene

    true = random_knock(knocked_preset(), 4)
    scene = load_scene("knocked")
    img, _ = render.render(true, scene, supersample=1)
    field = load_field(scene.field)
    start = true.with_values({"camera.ccd_rotation_deg[1]": 0.0, "camera.ccd_rotation_deg[2]": 0.0})
    pose = (scene.pose["x_mm"], scene.pose["y_mm"], np.radians(scene.pose["heading_deg"]))
    fr, _ = prepare_frame(img, start, None, field, max_points=600, pose_hint=pose)
    spread = dict.fromkeys(TILT_KEYS, TILT_UNMEASURED_SIGMA_DEG)
    held = fit_field(start, [fr], field)
    real = fit_field(start, [fr], field, spread=spread)
    assert held.cost_px["median_px"] < 0.3        # the fit found the lines
    assert [p["value"] for p in real.params] == [p["value"] for p in held.params]
    np.testing.assert_allclose(real.param_cov, parameter_mse(held, spread), rtol=1e-9, atol=1e-15)
    tilt = [i for i, p in enumerate(held.params) if p["key"] in TILT_KEYS]
    assert np.all(np.diag(real.param_cov)[tilt] > np.diag(held.param_cov)[tilt])
    assert unknown_mirror.UNMEASURED_SPREAD == spread
