"""The rim's and the lens's images that the fits evaluate at every step
(compiled): against the plain numpy forms and the physics."""

import numpy as np
import pytest

from catamap.maps import analysis
from catamap.model import project, trace
from catamap.model.geometry import Geometry
from catamap.model.presets import random_knock
from catamap.util.fit2d import fit_circle


def test_the_compiled_circle_is_the_least_squares_circle():
    rng = np.random.default_rng(3)
    for _ in range(20):
        t = rng.uniform(0, 2 * np.pi, 60)
        a, b = rng.uniform(50, 400, 2)
        u = rng.uniform(100, 500) + a * np.cos(t) + rng.normal(0, 2, t.size)
        v = rng.uniform(100, 400) + b * np.sin(t) + rng.normal(0, 2, t.size)
        assert analysis._kasa_circle(u, v) == pytest.approx(fit_circle(u, v), abs=1e-8)


def test_the_rim_circle_fits_the_projected_rim_points(ref):
    rng = np.random.default_rng(4)
    for c in [ref] + [random_knock(ref, rng) for _ in range(4)]:
        g = Geometry(c, exact_lens=True)
        rim = analysis.rim_in_image(g, n=48)
        R = c.mirror.rim_radius_mm
        mcx, mcz = c.mirror.axis_offset_mm
        a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        y = c.mirror.apex_height_mm + float(c.profile().sag(R))
        u, v = project.pixel_from_camera_point(g, np.column_stack((mcx + R * np.cos(a), np.full(48, y),
                                                                    mcz + R * np.sin(a))))
        assert np.abs(rim["u"] - u).max() < 1e-9 and np.abs(rim["v"] - v).max() < 1e-9
        assert (*rim["center_px"], rim["radius_px"]) == pytest.approx(fit_circle(u, v), abs=1e-8)


@pytest.mark.parametrize("lens_top_mm", [0.0, 3.0])
def test_the_lens_centre_ray_meets_the_lens_axis_at_its_top(ref, lens_top_mm):
    rng = np.random.default_rng(5)
    for c in [ref] + [random_knock(ref, rng) for _ in range(3)]:
        u, v = analysis.lens_centre_in_image(c, lens_top_mm=lens_top_mm)
        st, hit, d = trace.mirror_rays_from_pixel(c, [u], [v])
        assert st[0] == 0
        t = (lens_top_mm - hit[0, 1]) / d[0, 1]
        p = hit[0] + t * d[0]
        assert abs(p[0]) < 1e-7 and abs(p[2]) < 1e-7 and t > 0
        # from a start a pixel away the same point
        again, _ = analysis.lens_centre_in_image(c, start=(u + 1.0, v - 1.0), return_start=True,
                                                 lens_top_mm=lens_top_mm)
        assert again == pytest.approx((u, v), abs=1e-7)
