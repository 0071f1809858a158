"""Scene points seen in the mirror -> pixels (``pixel_from_scene_point``),
checked against the trace (round trips), the reflection law at the mirror
point, and the single-viewpoint focus property."""

import math

import numpy as np
import pytest
import yaml

from catamap.model import calibration as calib_mod
from catamap.model import presets, project_scene, trace
from catamap.model.geometry import Geometry


def _with_mirror(ref, **mirror):
    doc = yaml.safe_load(ref.to_yaml())
    m = {k: v for k, v in doc["mirror"].items() if k not in ("profile", "A_mm2", "B_mm2")}
    doc["mirror"] = {**m, **mirror}
    return calib_mod.from_dict(doc)


def _scene_points(g, n=1500, seed=3):
    """Pixels, and a point 50 to 900 mm along each one's reflected ray."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 639, n), rng.uniform(0, 479, n)
    st, hit, d = trace.mirror_rays_from_pixel(g, u, v)
    ok = st == 0
    d = d[ok] / np.linalg.norm(d[ok], axis=-1, keepdims=True)
    X = hit[ok] + d * rng.uniform(50, 900, (ok.sum(), 1))
    return u[ok], v[ok], hit[ok], X


ASPHERE = dict(profile="asphere", radius_mm=1000 / math.sqrt(1000), conic_constant=-2.0,
               coefficients=[0.0, 2e-8])


@pytest.mark.parametrize("which", ["reference", "knocked", "asphere"])
def test_round_trip_pixel_scene_pixel(ref, which):
    calib = {"reference": ref, "knocked": presets.knocked_preset(),
             "asphere": None}[which]
    if calib is None:
        calib = _with_mirror(presets.knocked_preset(), **ASPHERE)
    g = Geometry(calib, exact_lens=True)
    u, v, hit, X = _scene_points(g)
    assert len(u) > 300
    pu, pv, status, m = project_scene.pixel_from_scene_point(g, X, return_mirror=True)
    assert (status == 0).all()
    assert np.hypot(pu - u, pv - v).max() < 1e-8
    assert np.abs(m - hit).max() < 1e-8


def test_reflection_law_at_the_mirror_point(ref):
    g = Geometry(presets.knocked_preset(), exact_lens=True)
    rng = np.random.default_rng(5)
    # points around and below the mirror, where a board is held
    az = rng.uniform(0, 2 * np.pi, 400)
    X = np.stack([400 * np.cos(az), rng.uniform(-300, 50, 400), 400 * np.sin(az)], axis=-1)
    _, _, status, M = project_scene.pixel_from_scene_point(g, X, return_mirror=True)
    ok = status != 1
    assert ok.mean() > 0.9
    mc = g.calib.mirror
    a = M[ok, 0] - mc.axis_offset_mm[0]
    b = M[ok, 2] - mc.axis_offset_mm[1]
    r = np.hypot(a, b)
    s = g.profile.slope(r)
    n = np.stack([s * a / r, -np.ones_like(r), s * b / r], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    d_in = M[ok] / np.linalg.norm(M[ok], axis=-1, keepdims=True)
    d_out = X[ok] - M[ok]
    d_out /= np.linalg.norm(d_out, axis=-1, keepdims=True)
    reflected = d_in - 2 * np.sum(d_in * n, axis=-1, keepdims=True) * n
    assert np.abs(reflected - d_out).max() < 1e-9
    # on the surface
    assert np.abs(M[ok, 1] - mc.apex_height_mm - g.profile.sag(r)).max() < 1e-9


def test_single_viewpoint_points_on_a_line_through_the_focus_share_a_pixel(ref):
    A = B = 1000.0
    a, c = math.sqrt(A), math.sqrt(A + B)
    doc = yaml.safe_load(ref.to_yaml())
    doc["mirror"]["apex_height_mm"] = a + c
    doc["lens"]["radial_correction"] = [0.0, 0.0, 0.0, 0.0]
    g = Geometry(calib_mod.from_dict(doc), exact_lens=True)
    focus = np.array([0.0, a + c - a + c, 0.0])
    rng = np.random.default_rng(7)
    az = rng.uniform(0, 2 * np.pi, 200)
    X = np.stack([500 * np.cos(az), rng.uniform(-400, 0, 200), 500 * np.sin(az)], axis=-1)
    d = X - focus
    u1, v1, s1 = project_scene.pixel_from_scene_point(g, X)
    u2, v2, s2 = project_scene.pixel_from_scene_point(g, focus + 0.37 * d)
    ok = (s1 == 0) & (s2 == 0)
    assert ok.sum() > 100
    assert np.hypot(u1 - u2, v1 - v2)[ok].max() < 1e-7


def test_points_without_a_reflection_are_flagged(ref):
    g = Geometry(ref, exact_lens=True)
    rim = ref.mirror.rim_radius_mm
    apex = ref.mirror.apex_height_mm
    X = np.array([[0.0, apex + 5.0, 0.0],          # inside the mirror, behind its surface
                  [5.0, apex + 200.0, 0.0],        # above the mirror: seen only beyond the rim
                  [1000.0, -680.0, 0.0]])          # on the ground 1 m away: seen
    u, v, status = project_scene.pixel_from_scene_point(g, X)
    assert list(status[:2]) == [1, 1] and np.isnan(u[:2]).all()
    assert status[2] == 0
    with pytest.raises(ValueError, match="points_mm"):
        project_scene.pixel_from_scene_point(g, np.zeros((4, 2)))
    assert rim > 0


def test_points_seen_past_the_rim_are_given_on_request(ref):
    """A fit needs the pixel where the surface continued past the rim would
    show a point (status 6), to be drawn back; the rim's own view is unchanged."""
    wide = ref.with_values({"mirror.rim_radius_mm": 1.3 * ref.mirror.rim_radius_mm})
    u, v, hit, X = _scene_points(Geometry(wide, exact_lens=True), n=4000)
    r = np.hypot(hit[:, 0] - wide.mirror.axis_offset_mm[0], hit[:, 2] - wide.mirror.axis_offset_mm[1])
    past = r > 1.02 * ref.mirror.rim_radius_mm
    assert past.sum() > 20
    g = Geometry(ref, exact_lens=True)
    _, _, status = project_scene.pixel_from_scene_point(g, X[past])
    assert (status == 1).all()
    pu, pv, status, m = project_scene.pixel_from_scene_point(g, X[past], return_mirror=True, beyond_rim=True)
    assert (status == project_scene.BEYOND_RIM).all()
    assert np.hypot(pu - u[past], pv - v[past]).max() < 1e-6
    assert np.abs(m - hit[past]).max() < 1e-6
    within = r < 0.98 * ref.mirror.rim_radius_mm
    assert set(np.unique(project_scene.pixel_from_scene_point(g, X[within], beyond_rim=True)[2])) <= {0, 5}


def test_ground_points_agree_with_pixel_from_ground(ref):
    from catamap.model import project
    calib = presets.knocked_preset()
    g = Geometry(calib, exact_lens=True)
    x, y = np.meshgrid(np.linspace(-3000, 3000, 9), np.linspace(-3000, 3000, 9))
    keep = np.hypot(x, y) > 600
    x, y = x[keep], y[keep]
    pu, pv, pst = project.pixel_from_ground(g, x, y)
    Q = g.robot_O + x[:, None] * g.robot_R[0] + y[:, None] * g.robot_R[1]
    su, sv, sst = project_scene.pixel_from_scene_point(g, Q)
    both = (pst == 0) & (sst == 0)
    assert both.sum() > 30
    assert np.hypot(pu - su, pv - sv)[both].max() < 1e-4
