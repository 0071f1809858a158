"""The robot's front by model selection: no front on a round top (spin held
at 0), a flat chord with a post standing in front of it, a notch, a bump,
the independent renderer's frames and the NuBot robot's round hole."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from catamap.calibrate.from_features import parameters_from_features
from catamap.detect.features import find_features
from catamap.detect.front import fit_front
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render
from catamap.synth.scene import load_scene

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
INDEPENDENT_SPIN_BOUND_DEG = 0.5   # measured at most 0.04 deg off on synth0..5 (docs/decisions.md)


def _frame(front, posts=None, seed=3):
    base = load_scene("reference")
    ch = {"robot": dict(base.robot, front=front)}
    if posts is not None:
        ch["posts"] = dict(base.posts, angles_deg=posts)
    true = knock.random_knock(calib_mod.reference(), seed)
    img, _ = render.render(true, base.replace(**ch), supersample=1)
    return true, img


def _spin(img):
    ref = calib_mod.reference()
    f = find_features(img, ref)
    ps, c = parameters_from_features(ref, f)
    return f, ps, c


def test_noise_alone_is_no_front():
    """Circles with white or correlated noise: no scan over angles and
    widths reaches the threshold (the null the threshold is set against)."""
    rng = np.random.default_rng(5)
    phi = np.arange(0.0, 360.0, 0.25)
    for i in range(20):
        noise = rng.normal(0.0, 0.3, phi.size)
        if i % 2:
            noise = np.convolve(np.r_[noise, noise[:15]], np.ones(15) / np.sqrt(15), "valid")[:phi.size]
        fr = fit_front(phi, 120.0 + 2.0 * np.cos(np.radians(phi)) + noise)
        assert not fr["front_found"] and fr["front_strength"] < 6.0


def test_flat_chord_with_a_post_masked():
    """A chord at 0.8 R with a spike where a post crosses it: found flat, on its axis."""
    phi = np.arange(0.0, 360.0, 0.25)
    d = (phi - 130.0 + 180.0) % 360.0 - 180.0
    th = np.degrees(np.arccos(0.8))
    r = np.where(np.abs(d) < th, 100.0 * 0.8 / np.cos(np.radians(d)), 100.0)
    r = r + np.random.default_rng(1).normal(0, 0.2, phi.size)
    r[np.abs(d - 2.0) < 1.0] += 15.0                       # the post, off the axis
    fr = fit_front(phi, r, mask_deg=[132.0])
    assert fr["front_found"] and fr["front_kind"] == "flat"
    assert abs(fr["heading_deg"] - 130.0) < 0.3
    assert abs(fr["depth"] - 20.0) < 3.0


@pytest.mark.parametrize("lost_from_deg", [15.0, 17.0])
def test_notch_heading_from_its_bottom_when_one_end_is_lost(lost_from_deg):
    """A notch (R 250, bottom at 160, half-width 60: its bottom spans +-20.6
    degrees) whose bottom's last degrees on one side read as the circle (the
    rays there miss the corner): the exact shape's heading moves towards the
    other side, the bottom's normal stays on the axis."""
    phi = np.arange(0.0, 360.0, 0.25)
    d = (phi - 40.0 + 180.0) % 360.0 - 180.0
    bottom = np.abs(d) <= np.degrees(np.arctan(60.0 / 160.0))
    r = np.where(bottom, 160.0 / np.cos(np.radians(d)), 250.0)
    r[bottom & (d > lost_from_deg)] = 250.0
    r = r + np.random.default_rng(2).normal(0.0, 0.3, phi.size)
    fr = fit_front(phi, r)
    assert fr["front_found"] and fr["front_kind"] == "notch"
    assert abs(fr["heading_deg"] - 40.0) < 0.15
    # the shape's, which the verdict compares, is pulled away from the lost side (its walls'
    # steps leave it in a local minimum: 0.26 to 2.5 degrees off here, depending on the path)
    assert 40.0 - fr["second_heading_deg"] > 0.2


def test_no_front_render_holds_the_spin_at_zero():
    true, img = _frame("none")
    f, ps, c = _spin(img)
    assert f.body["front_found"] is False
    assert f.to_dict()["body"]["front_found"] is False
    assert c.camera.ccd_rotation_deg[0] == 0.0
    assert ps.values["camera.ccd_rotation_deg[0]"].source == "no front found"


def test_flat_chord_with_a_post_in_front():
    true, img = _frame("flat", posts=[0.0, 120.0, 240.0])
    f, ps, c = _spin(img)
    assert f.body["front_found"] and f.body["front_kind"] == "flat"
    assert abs(c.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]) < 1.0


@pytest.mark.parametrize("front", ["notch", "bump"])
def test_notch_and_bump_still_give_the_spin(front):
    true, img = _frame(front)
    f, ps, c = _spin(img)
    assert f.body["front_found"]
    assert abs(c.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]) < 1.0


def test_user_front_overrides_the_body():
    """front_deg: the spin that puts the robot's +x axis at that image angle."""
    true, img = _frame("none")
    ref = calib_mod.reference()
    f = find_features(img, ref)
    ps, c = parameters_from_features(ref, f, front_deg=80.0)
    assert ps.values["camera.ccd_rotation_deg[0]"].source == "user's front"
    # the rim + lens solve after the spin and the body centre move it a little
    assert abs(ps.derived["heading_deg"] - 80.0) < 0.5


def _read(path):
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.mark.skipif(not (DATA / "independent").is_dir(), reason="../shared/data/independent is absent")
@pytest.mark.parametrize("i", [0, 3, 5])
def test_independent_frames_spin(i):
    """The other renderer's flat chord with a post in front gives the true spin."""
    true = calib_mod.load(DATA / "independent" / f"synth{i}.yaml")
    f, ps, c = _spin(_read(DATA / "independent" / f"synth{i}.png"))
    assert f.body["front_found"] and f.body["front_kind"] == "flat"
    assert abs(c.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]) < INDEPENDENT_SPIN_BOUND_DEG


@pytest.mark.skipif(not (DATA / "real").is_dir(), reason="../shared/data/real is absent")
@pytest.mark.parametrize("name", ["nubot-robot1-field-a.png", "nubot-robot1-field-b.png"])
def test_nubot_round_hole_has_no_front(name):
    f = find_features(_read(DATA / "real" / name))
    assert f.body is not None and f.body["front_found"] is False
    assert f.body["heading_deg"] == 90.0


@pytest.mark.parametrize("wander_deg", [1.0, 2.0])
def test_notch_heading_sd_covers_an_edge_that_wanders(wander_deg):
    """A notch's bottom whose edge wanders smoothly (as beside a textured
    carpet: 0.5 mm, correlated over about ``wander_deg``) on an outline
    otherwise white-noisy: the heading's sd counts the bottom's own
    correlation, so the errors over it look like a unit normal's (median
    |z| 0.67; with the whole outline's correlation alone it was 2.2 to 3)."""
    from scipy.ndimage import gaussian_filter1d

    z = []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        phi = np.arange(0.0, 360.0, 0.25)
        d = (phi - 40.0 + 180.0) % 360.0 - 180.0
        bottom = np.abs(d) <= np.degrees(np.arctan(60.0 / 160.0))
        wander = gaussian_filter1d(rng.normal(0.0, 1.0, phi.size), wander_deg / 0.25, mode="wrap")
        wander *= 0.5 / wander.std()
        r = np.where(bottom, (160.0 + wander) / np.cos(np.radians(d)), 250.0) + rng.normal(0.0, 0.2, phi.size)
        fr = fit_front(phi, r)
        z.append((fr["heading_deg"] - 40.0) / fr["heading_sd_deg"])
    assert np.median(np.abs(z)) < 1.4


def _dim_body_beside_a_bright_line(bump=False):
    """A dark body with a flat front (or a bump) at the top, on a dim carpet,
    a bright line passing 40 px outside it over 25 degrees, a white lens."""
    h, w, c, R = 480, 640, (320.0, 240.0), 80.0
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    du, dv = uu - c[0], -(vv - c[1])
    r, ang = np.hypot(du, dv), np.degrees(np.arctan2(dv, du)) % 360.0
    img = np.full((h, w), 60.0)
    body = r < R
    if bump:        # a block standing 20 px out, 50 degrees wide, at the top
        body |= (np.abs(ang - 90.0) < 25.0) & (r < R + 20.0)
    else:           # a chord 0.85 R from the centre
        body &= dv < 0.85 * R
    img[body] = 20.0
    img[(np.abs(r - (R + 40.0)) < 4.0) & (ang > 255.0) & (ang < 280.0)] = 250.0
    img[r < 16.0] = 240.0
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    rgb = np.clip(np.dstack([0.6 * img, img, 0.6 * img]), 0, 255).astype(np.uint8)
    return rgb, c, R


@pytest.mark.parametrize("bump", [False, True])
def test_a_line_beside_a_dim_body_is_not_its_outline(bump):
    """Poor light: the bright line's edge outshines the body's on the rays
    that cross it (25 degrees of them, too wide for the narrow pass); the
    wide pass takes them back to the body's edge, which a bump's rays
    (outward too) do not have near the median."""
    from catamap.detect.body import find_body
    from catamap.detect.planes import planes

    rgb, c, R = _dim_body_beside_a_bright_line(bump)
    bd = find_body(planes(rgb, 1.0), {"center_px": list(c), "radius_px": 230.0},
                   {"center_px": list(c), "radius_px": 16.0})
    o = np.asarray(bd["outline_px"])
    ang = np.degrees(np.arctan2(-(o[:, 1] - c[1]), o[:, 0] - c[0])) % 360.0
    r = np.hypot(o[:, 0] - c[0], o[:, 1] - c[1])
    beside = (ang > 257.0) & (ang < 278.0)
    assert np.all(np.abs(r[beside] - R) < 2.0), np.round(r[beside], 1)
    assert bd["front_found"] and bd["front_kind"] == ("bump" if bump else "flat")
    assert abs(bd["heading_deg"] - 90.0) < 1.0


def test_a_wide_bright_line_beside_a_dim_body_in_grey_is_not_its_outline():
    """A grey frame: a bright line just outside a dim body over 150 degrees,
    wider than the wide snap's window. Its edge is five times the body's, so
    the rays that cross it find their own strongest there; the first edge as
    strong as the rays' typical strongest is still the body's."""
    from catamap.detect import body as body_mod
    from catamap.detect.planes import planes

    h, w, c, R = 480, 640, (320.0, 240.0), 80.0
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    du, dv = uu - c[0], -(vv - c[1])
    r, ang = np.hypot(du, dv), np.degrees(np.arctan2(dv, du)) % 360.0
    img = np.full((h, w), 60.0)
    img[(r < R) & (dv < 0.85 * R)] = 20.0
    img[(np.abs(r - (R + 14.0)) < 4.0) & (ang > 180.0) & (ang < 330.0)] = 250.0
    img[r < 16.0] = 240.0
    grey = np.clip(cv2.GaussianBlur(img, (0, 0), 1.2), 0, 255).astype(np.uint8)
    bd = body_mod.find_body(planes(grey, 1.0), {"center_px": list(c), "radius_px": 230.0},
                            {"center_px": list(c), "radius_px": 16.0})
    o = np.asarray(bd["outline_px"])
    a = np.degrees(np.arctan2(-(o[:, 1] - c[1]), o[:, 0] - c[0])) % 360.0
    rr = np.hypot(o[:, 0] - c[0], o[:, 1] - c[1])
    beside = (a > 190.0) & (a < 320.0)
    assert np.median(np.abs(rr[beside] - R)) < 1.0 and np.mean(np.abs(rr[beside] - R) < 2.0) > 0.95
    assert bd["front_found"] and bd["front_kind"] == "flat"
    assert abs(bd["heading_deg"] - 90.0) < 1.0


def test_the_typical_strength_ignores_rays_without_any_edge():
    """Rays wholly outside the frame have no edge: were most of them so, a
    median of zero would let every ray's first ripple pass."""
    from catamap.detect.polar import _first_strong_maximum

    e = np.zeros((10, 40))
    e[:3, 5] = 1.0          # a ripple early on three rays ...
    e[:3, 20] = 50.0        # ... before their real edge; the other seven rays see nothing
    idx = _first_strong_maximum(e, 0.4, typical=True)
    assert list(idx[:3]) == [20, 20, 20]


def test_a_robot_touching_the_body_hides_a_stretch_not_the_front():
    """Another dark robot against the body's side: the rays there see no
    edge of the body, so that stretch is left out (``outline_seen``) and the
    notch, not the merged dark mass, gives the front and the spin."""
    scene = load_scene("knocked")
    px, py, heading = scene.pose["x_mm"], scene.pose["y_mm"], scene.pose["heading_deg"]
    # behind and to the left of the front, its face 20 mm from the body (the block's side faces -x)
    block = {"x_mm": px - (scene.robot["radius_mm"] + 20.0 + 250.0), "y_mm": py, "size_mm": 500.0,
             "height_mm": 780.0, "rgb": [26, 26, 29]}
    true = knock.knocked_preset()
    img, truth = render.render(true, scene.replace(obstacles=[block]), supersample=1)
    f, ps, c = _spin(img)
    seen = np.asarray(f.body["outline_seen"])
    assert 0.05 < 1.0 - seen.mean() < 0.4
    assert any("show no edge" in n for n in f.notes)
    assert f.body["front_found"] and f.body["front_kind"] == "notch"
    assert abs((f.body["heading_deg"] - truth["heading_deg"] + 180.0) % 360.0 - 180.0) < 1.0
    assert abs(c.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]) < 0.5
    # the hidden stretch faces the block, 180 - 30 degrees from the robot's front (the mirror
    # reverses the turn's sense in the image)
    o = np.asarray(f.body["outline_px"])[~seen]
    cu, cv = f.body["center_px"]
    mid = np.degrees(np.angle(np.mean(np.exp(1j * np.arctan2(-(o[:, 1] - cv), o[:, 0] - cu)))))
    assert abs((mid - (f.body["heading_deg"] - (180.0 - heading)) + 180.0) % 360.0 - 180.0) < 10.0


def test_wide_runs_keeps_only_runs_wider_than_the_width_across_the_wrap():
    from catamap.detect.polar import wide_runs

    m = np.zeros(360, bool)         # one sample a degree
    m[:4] = m[-4:] = True           # 8 degrees across 0
    m[100:103] = True               # 3 degrees
    m[200:211] = True               # 11 degrees
    w = wide_runs(m, 5.0)
    assert w[:4].all() and w[-4:].all() and w[200:211].all()
    assert not w[100:103].any() and w.sum() == 19
    assert wide_runs(np.ones(360, bool), 5.0).all() and not wide_runs(np.zeros(360, bool), 5.0).any()


def test_masked_sectors_leave_out_every_angle_near_a_masked_one():
    # the sectors' weights against every pair of angles, across the wrap,
    # with masked angles given in any turn and on the grid's own steps
    from catamap.detect.front import _circ_diff, _weights

    rng = np.random.default_rng(1)
    for t in range(400):
        phi = np.arange(720) * 0.5 if t % 2 else rng.uniform(-720.0, 720.0, int(rng.integers(1, 300)))
        a = rng.uniform(-400.0, 800.0, int(rng.integers(0, 12)))
        if t % 3 == 0:
            a = np.round(a * 2) / 2
        hw = float(rng.choice([0.5, 3.0, 5.0]))
        near = np.abs(_circ_diff(phi[:, None], a[None, :])) < hw
        assert np.array_equal(_weights(phi, a, hw), np.where(near.any(axis=1), 0.0, 1.0)), t
    assert _weights(np.array([359.9, 0.0, 10.0]), [0.5], 1.0).tolist() == [0.0, 0.0, 1.0]
