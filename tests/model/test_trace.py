"""The trace against physics: reflection law, surface equation, the
single-viewpoint focus property, symmetry, mirror reversal, an independent
scalar tracer, round trips and status codes."""

import math

import numpy as np
import pytest
import scalar_tracer
from conftest import knocked

from catamap.maps.analysis import rim_in_image
from catamap.model import project, trace


def _grid(W, H, step=7):
    u, v = np.meshgrid(np.arange(0, W, step, dtype=float), np.arange(0, H, step, dtype=float))
    return u.ravel(), v.ravel()


def test_mirror_depth_and_rim_radius(ref):
    assert ref.profile().depth_mm == pytest.approx(15.55, abs=0.01)
    rim = rim_in_image(ref)
    assert rim["radius_px"] == pytest.approx(273, abs=1.0)
    # the rim is cut off at the top and bottom of the 640 x 480 frame
    assert 0.5 < rim["visible_fraction"] < 0.8
    # and the traced map agrees: along the centre row, valid pixels end at the rim
    x, y, st = trace.ground_from_pixel(ref, np.arange(640.0), np.full(640, 239.5))
    cols = np.nonzero(st == 0)[0]
    assert (cols[-1] - cols[0]) / 2 == pytest.approx(273, abs=1.5)


def test_hit_points_lie_on_the_surface_and_obey_the_reflection_law(ref):
    rng = np.random.default_rng(1)
    for c in [ref] + [knocked(rng) for _ in range(3)]:
        u, v = _grid(640, 480, 11)
        st, hit, rdir = trace.mirror_rays_from_pixel(c, u, v)
        d = trace.camera_rays_from_pixel(c, u, v)
        ok = st == 0
        assert ok.sum() > 1000
        hit, rdir, d = hit[ok], rdir[ok], d[ok]
        mcx, mcz = c.mirror.axis_offset_mm
        x, z = hit[:, 0] - mcx, hit[:, 2] - mcz
        r = np.hypot(x, z)
        # surface equation of the hyperboloid y^2/A - r^2/B = 1 in its own frame
        A, B = c.mirror.shape["A_mm2"], c.mirror.shape["B_mm2"]
        yc = hit[:, 1] - c.mirror.apex_height_mm + math.sqrt(A)
        np.testing.assert_allclose(yc ** 2 / A - r ** 2 / B, 1.0, atol=1e-9)
        assert np.all(r <= c.mirror.rim_radius_mm + 1e-9)
        # the hit lies on the incoming ray from the pinhole
        cross = np.cross(hit / np.linalg.norm(hit, axis=1, keepdims=True), d)
        assert np.abs(cross).max() < 1e-12
        # normal from the implicit surface, independently of the profile code
        n = np.c_[2 * x / B, -2 * yc / A, 2 * z / B]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        # equal angles, and incoming, normal and outgoing coplanar
        np.testing.assert_allclose(np.abs(np.sum(d * n, 1)), np.abs(np.sum(rdir * n, 1)), atol=1e-12)
        coplanar = np.sum(np.cross(d, n) * rdir, 1)
        assert np.abs(coplanar).max() < 1e-12
        # the reflection sends the ray back down, away from the mirror
        assert np.all(np.sum(rdir * n, 1) * np.sum(d * n, 1) < 0)
        np.testing.assert_allclose(np.linalg.norm(rdir, axis=1), 1.0, atol=1e-12)


def test_single_viewpoint_rays_pass_through_the_inner_focus(ref):
    A = B = 1000.0
    a, c = math.sqrt(A), math.sqrt(A + B)
    svp = ref.with_values({"mirror.apex_height_mm": a + c, "lens.radial_correction": [0, 0, 0, 0]})
    u, v = _grid(640, 480, 5)
    st, hit, rdir = trace.mirror_rays_from_pixel(svp, u, v)
    ok = st == 0
    focus = np.array([0.0, a + c - a + c, 0.0])
    # distance of the focus from each reflected line
    w = focus - hit[ok]
    dist = np.linalg.norm(np.cross(w, rdir[ok]), axis=1)
    assert ok.sum() > 5000
    assert dist.max() < 1e-9
    # and the reference set-up, 33.7 mm away from that, is not single-viewpoint
    st, hit, rdir = trace.mirror_rays_from_pixel(ref, u, v)
    ok = st == 0
    dist = np.linalg.norm(np.cross(np.array([0.0, 110 - a + c, 0.0]) - hit[ok], rdir[ok]), axis=1)
    assert dist.max() > 1.0


def test_aligned_map_is_rotationally_symmetric(ref):
    cx, cy = 319.5, 239.5
    ang = np.linspace(0, 2 * np.pi, 37)
    for rho in (20.0, 100.0, 200.0, 235.0):
        x, y, st = trace.ground_from_pixel(ref, cx + rho * np.cos(ang), cy + rho * np.sin(ang))
        assert np.all(st == 0)
        r = np.hypot(x, y)
        assert np.ptp(r) < 1e-9 * r.mean()
        # the ground azimuth follows the image azimuth (mirror-reversed)
        phi = np.arctan2(y, x)
        expect = np.arctan2(np.cos(ang), -np.sin(ang))  # right -> +y, up (-v) -> +x
        assert np.abs(np.angle(np.exp(1j * (phi - expect)))).max() < 1e-9


def test_mirror_reversal_image_right_is_robot_left(ref):
    x, y, st = trace.ground_from_pixel(ref, [500.0, 140.0, 319.5, 319.5], [239.5, 239.5, 60.0, 420.0])
    assert y[0] > 1000 and abs(x[0]) < 1e-6   # right of centre: robot's left
    assert y[1] < -1000                       # left of centre: robot's right
    assert x[2] > 1000 and abs(y[2]) < 1e-6   # top: front
    assert x[3] < -1000                       # bottom: behind
    flipped = ref.with_values({"camera.flip_horizontal": True})
    x, y, st = trace.ground_from_pixel(flipped, [500.0], [239.5])
    assert y[0] < -1000


def test_vectorised_trace_matches_independent_scalar_tracer(ref):
    rng = np.random.default_rng(7)
    for k in range(6):
        c = knocked(rng) if k else ref
        if k == 5:
            c = c.with_values({"camera.flip_horizontal": True})
        p = scalar_tracer.params_from_calib(c)
        u = rng.uniform(0, 639, 150)
        v = rng.uniform(0, 479, 150)
        x, y, st = trace.ground_from_pixel(c, u, v)
        n_valid = 0
        for i in range(u.size):
            s, xs, ys = scalar_tracer.ground(p, u[i], v[i])
            assert s == st[i], (k, u[i], v[i])
            if s == 0:
                n_valid += 1
                # the bisection is exact to ~1e-12 mm at the mirror; at several
                # metres that becomes ~1e-8 mm
                assert abs(xs - x[i]) < 1e-6 * (1 + abs(xs)) and abs(ys - y[i]) < 1e-6 * (1 + abs(ys))
        assert n_valid > 50


def test_round_trip_pixel_ground_pixel_under_misalignment(ref):
    rng = np.random.default_rng(3)
    for c in [ref] + [knocked(rng) for _ in range(4)]:
        u = rng.uniform(0, 639, 20000)
        v = rng.uniform(0, 479, 20000)
        x, y, st = trace.ground_from_pixel(c, u, v)
        ok = st == 0
        u2, v2, st2 = project.pixel_from_ground(c, x[ok], y[ok])
        assert np.all(st2 == 0)
        err = np.hypot(u2 - u[ok], v2 - v[ok])
        assert err.max() < 1e-6


def test_round_trip_ground_pixel_ground(ref):
    rng = np.random.default_rng(4)
    c = knocked(rng)
    r = rng.uniform(100, 6000, 5000)
    a = rng.uniform(-np.pi, np.pi, 5000)
    x, y = r * np.cos(a), r * np.sin(a)
    u, v, st = project.pixel_from_ground(c, x, y)
    seen = st != trace.MISS
    assert seen.mean() > 0.99
    x2, y2, st2 = trace.ground_from_pixel(c, u[seen], v[seen])
    assert np.all(st2 == 0)
    assert np.hypot(x2 - x[seen], y2 - y[seen]).max() < 1e-6
    # points seen by the mirror beyond the frame's top and bottom are status 5
    inside = (u[seen] >= -0.5) & (u[seen] <= 639.5) & (v[seen] >= -0.5) & (v[seen] <= 479.5)
    assert np.array_equal(st[seen] == 0, inside)


def test_status_codes(ref):
    # a corner pixel misses the mirror
    _, _, st = trace.ground_from_pixel(ref, [0.0, 639.0], [0.0, 479.0])
    assert list(st) == [trace.MISS, trace.MISS]
    # a strongly tilted ground plane puts part of the mirror above the horizon
    tilted = ref.with_values({"ground.tilt_deg": [18.0, 0.0]})
    u, v = _grid(640, 480, 4)
    _, _, st = trace.ground_from_pixel(tilted, u, v)
    assert (st == trace.HORIZON).sum() > 100
    x, y, st0 = trace.ground_from_pixel(ref, u, v)
    assert not np.any(st0 == trace.HORIZON)
    assert np.all(np.isnan(x[st0 != 0])) and np.all(np.isfinite(x[st0 == 0]))


def test_forward_projection_of_unseen_points(ref):
    # under the mirror axis the ground is seen at the image centre; no pixel
    # sees a ground point beyond the horizon-limited range... but every
    # finite ground point is below the horizon: it is seen, possibly outside
    # the frame
    u, v, st = project.pixel_from_ground(ref, [0.0, 0.0, 1e5], [0.0, 1500.0, 0.0])
    assert st[0] == 0 and abs(u[0] - 319.5) < 1e-6 and abs(v[0] - 239.5) < 1e-6
    assert st[1] == 0 and u[1] > 319.5
    assert st[2] in (trace.MISS, trace.OUTSIDE)


def test_lens_centre_is_where_the_camera_sees_itself(ref):
    from catamap.maps.analysis import lens_centre_in_image

    rng = np.random.default_rng(11)
    for c in [ref] + [knocked(rng) for _ in range(3)]:
        u, v = lens_centre_in_image(c)
        st, hit, rdir = trace.mirror_rays_from_pixel(c, [u], [v])
        assert st[0] == 0
        # the reflected ray goes straight back through the pinhole
        assert np.linalg.norm(np.cross(-hit[0], rdir[0])) < 1e-9
        assert np.dot(-hit[0], rdir[0]) > 0


def test_forward_projection_from_a_given_guess(ref):
    rng = np.random.default_rng(12)
    c = knocked(rng)
    x = rng.uniform(-4000, 4000, 500)
    y = rng.uniform(-4000, 4000, 500)
    u, v, st = project.pixel_from_ground(c, x, y)
    # a warm start a few pixels off (a previous calibration's answer) gives
    # the same solution; NaN guesses fall back to the built-in table
    gu = u + rng.normal(0, 3, u.size)
    gu[::7] = np.nan
    u2, v2, st2 = project.pixel_from_ground(c, x, y, guess=(gu, v + rng.normal(0, 3, v.size)))
    ok = st == 0
    assert np.array_equal(st, st2)
    assert np.abs(u2[ok] - u[ok]).max() < 1e-6 and np.abs(v2[ok] - v[ok]).max() < 1e-6


def test_many_geometries_trace_as_each_one_alone(ref):
    # the fits' batched trace (exact lens, one mirror kind) and its fallbacks
    # (a lens polynomial, mixed kinds) against ground_from_pixel per geometry
    from catamap.model.geometry import Geometry

    rng = np.random.default_rng(11)
    u = rng.uniform(0, 639, (40, 5))
    v = rng.uniform(0, 479, (40, 5))
    exact = [Geometry(knocked(rng), exact_lens=True) for _ in range(4)]
    asphere = ref.to_dict()
    for key in ("A_mm2", "B_mm2"):
        asphere["mirror"].pop(key)
    asphere["mirror"].update(profile="asphere", radius_mm=31.6, conic_constant=-2.0, coefficients=[1e-6, -1e-9])
    from catamap.model import calibration as calib_mod

    mixed = exact[:2] + [Geometry(calib_mod.from_dict(asphere, "asphere"), exact_lens=True)]
    for geoms in (exact, [Geometry(knocked(rng)) for _ in range(3)], mixed):
        x, y, st = trace.ground_from_pixel_many(geoms, u, v)
        assert x.shape == y.shape == st.shape == (len(geoms), 40, 5) and st.dtype == np.uint8
        for m, g in enumerate(geoms):
            x1, y1, st1 = trace.ground_from_pixel(g, u, v)
            assert np.array_equal(st[m], st1)
            assert (st1 == 0).sum() > 100
            # the same float64 chain, compiled in another loop: rounding apart
            np.testing.assert_allclose(x[m], x1, rtol=0, atol=1e-9, equal_nan=True)
            np.testing.assert_allclose(y[m], y1, rtol=0, atol=1e-9, equal_nan=True)
    assert trace.ground_from_pixel_many([], u, v)[0].shape == (0, 40, 5)
