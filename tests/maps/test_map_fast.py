"""The map's branch-free helpers: the vectorisable atan2 is libm's to a few
ulp (the same float32 azimuths), in every quadrant and on the axes."""

import numba as nb
import numpy as np
import pytest

from catamap.maps import distance_map as dm
from catamap.maps.distance_map import atan2_flat
from catamap.util.jit import jit


@jit
def _atan2_all(y, x, out):
    for i in nb.prange(y.size):
        out[i] = atan2_flat(y[i], x[i])


def test_atan2_flat_is_libm_within_3_ulp():
    rng = np.random.default_rng(0)
    y = rng.normal(size=200_000) * 3000.0
    x = rng.normal(size=200_000) * 3000.0
    y[:1000] = x[:1000] * np.tan(np.pi / 8) * (1 + 1e-12 * rng.normal(size=1000))   # the reduction's seam
    y[1000:2000] = x[1000:2000] * (1 + 1e-12 * rng.normal(size=1000))               # |y| = |x|
    y[2000:2004] = [0.0, -0.0, 0.0, -0.0]
    x[2000:2004] = [1.0, 1.0, -1.0, -1.0]
    x[2004:2006], y[2004:2006] = 0.0, [5.0, -5.0]
    out = np.empty_like(x)
    _atan2_all(y, x, out)
    ref = np.arctan2(y, x)
    assert (np.abs(out - ref) <= 3 * np.spacing(np.abs(ref))).all()
    np.testing.assert_array_equal(np.signbit(out[2000:2006]), np.signbit(ref[2000:2006]))
    assert (out.astype(np.float32) == ref.astype(np.float32)).mean() > 0.99999


def test_the_stencil_passes_over_pixels_that_are_not_valid():
    # the finish pass lets NaN mark the pixels that are not valid: the trace
    # must leave NaN exactly there, and a pixel beside the rim or the horizon
    # gets its resolution from traced steps, as it did from the statuses
    from conftest import knocked

    from catamap.model import calibration as calib_mod
    from catamap.model import trace

    rng = np.random.default_rng(8)
    ref = calib_mod.reference()
    sizes = []
    for c in [ref, knocked(rng), knocked(rng), ref.with_values({"camera.image_size_px": [320, 240]})]:
        W, H = c.camera.image_size_px
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        x, y, st = trace.ground_from_pixel(c, u, v)
        np.testing.assert_array_equal(np.isnan(x) | np.isnan(y), st != 0)
        m = dm.compute_map(c)
        valid = m.status == 0
        assert np.isfinite(m.resolution_mm_per_px[valid]).all() and (m.resolution_mm_per_px[valid] > 0).all()
        assert np.isnan(m.resolution_mm_per_px[~valid]).all()
        # pixels within two of one that is not valid (the rim's band), away from the frame
        bad = ~valid
        near = np.zeros_like(bad)
        for d in (-2, -1, 1, 2):
            near |= np.roll(bad, d, axis=0) | np.roll(bad, d, axis=1)
        # (at the horizon, metres a pixel, no quarter-pixel step is a derivative)
        band = valid & near & (m.resolution_mm_per_px < 10000)
        band[:3], band[-3:], band[:, :3], band[:, -3:] = False, False, False, False
        jj, ii = np.nonzero(band)
        sizes.append(jj.size)
        checked = 0
        k = rng.choice(jj.size, size=min(60, jj.size), replace=False)
        h = 0.25   # the traced steps of the map's own fallback
        for j, i in zip(jj[k], ii[k]):
            xa, ya, sa = trace.ground_from_pixel(c, [i + h, i - h, i, i], [j, j, j + h, j - h])
            if (sa != 0).any():
                continue   # a one-sided step there
            J = np.array([[xa[0] - xa[1], xa[2] - xa[3]], [ya[0] - ya[1], ya[2] - ya[3]]]) / (2 * h)
            # (the map takes the five-point stencil along an axis where it can: near the horizon,
            # 25 m and more away, its curvature puts the two 1e-4 apart)
            assert m.resolution_mm_per_px[j, i] == pytest.approx(np.linalg.svd(J, compute_uv=False)[0], rel=5e-3)
            checked += 1
        assert checked > 20 or not jj.size
    assert sum(sizes) > 1000   # the rim's band (a knock may put the rim beyond the frame)


@jit
def _band_by_scalar_chain(jj, ii, P, kind, coef, xs, ys, st, out):
    H, W = st.shape
    for k in range(jj.size):
        j, i = jj[k], ii[k]
        a, c = dm._diff(P, kind, coef, xs, ys, st, j, i, 1, 0, W, H)
        b, d = dm._diff(P, kind, coef, xs, ys, st, j, i, 0, 1, W, H)
        out[k] = dm._sv_max(a, b, c, d)


def test_the_rim_band_in_one_batch_is_the_scalar_chain():
    # a conic mirror's band pixels trace their quarter steps in one vectorised
    # loop: the same numbers as one scalar trace after another
    from conftest import knocked

    from catamap.model import calibration as calib_mod
    from catamap.model import trace
    from catamap.model.geometry import geometry

    rng = np.random.default_rng(21)
    for c in [calib_mod.reference(), knocked(rng), knocked(rng)]:
        g = geometry(c)
        W, H = g.image_size
        m = dm.compute_map(c)
        # the float64 grids the map is finished from, traced pixel by pixel
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        xs, ys, st = trace.ground_from_pixel(c, u, v)
        st = np.where(st == 0, 0, 1).astype(np.uint8)
        valid = st == 0
        near = np.zeros_like(valid)
        for d in (-2, -1, 1, 2):
            near |= ~np.roll(valid, d, axis=0) | ~np.roll(valid, d, axis=1)
        jj, ii = np.nonzero(valid & near)
        out = np.empty(jj.size)
        _band_by_scalar_chain(jj, ii, g.P, g.kind, g.coef, xs, ys, st, out)
        assert jj.size > 1000
        np.testing.assert_allclose(m.resolution_mm_per_px[jj, ii], out.astype(np.float32), rtol=2e-7)


def test_each_rows_span_on_the_mirror_leaves_no_pixel_out():
    # the map traces only each row's run on the mirror, found by every 16th pixel: every
    # pixel outside must be a miss, as the whole frame traced pixel by pixel says
    from conftest import knocked

    from catamap.model import calibration as calib_mod
    from catamap.model import trace

    rng = np.random.default_rng(34)
    ref = calib_mod.reference()
    cals = [ref, ref.with_values({"camera.image_size_px": [320, 240]}),
            ref.with_values({"mirror.axis_offset_mm": [2.5, -2.0], "camera.ccd_offset_mm": [0.3, -0.2]}),
            ref.with_values({"mirror.apex_height_mm": 80.0})] + [knocked(rng) for _ in range(4)]
    for c in cals:
        W, H = c.camera.image_size_px
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        x, y, st = trace.ground_from_pixel(c, u, v)
        m = dm.compute_map(c)
        np.testing.assert_array_equal(m.status, st)
        np.testing.assert_array_equal(m.x_mm, x.astype(np.float32))
        np.testing.assert_array_equal(m.y_mm, y.astype(np.float32))
