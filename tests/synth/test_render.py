"""The renderer: ground truth against the physics of the scene, and the
image against the truth (lines bright where the truth puts them, posts and
the mount dark, the lens white), determinism, scenes and the command."""

import math

import numpy as np
import pytest

from catamap.calibrate import body_plane
from catamap.cli import main as cli_main
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.model import trace
from catamap.synth.field import field_from_robot, load_field
from catamap.synth.render import (
    BODY,
    GOAL,
    GROUND,
    LENS,
    MOUNT,
    OBSTACLE,
    POST,
    load_truth,
    plate_calibration,
    render,
    resolve_calibration,
    save_truth,
)
from catamap.synth.scene import SceneError, load_scene, loads_scene


def luminance(img):
    return img.astype(float) @ np.array([0.299, 0.587, 0.114])


@pytest.fixture(scope="module")
def ref():
    """The reference scene at the default 4 samples per pixel."""
    return render("reference", "reference")


@pytest.fixture(scope="module")
def knocked():
    return render("knocked", load_scene("knocked"), supersample=1)


@pytest.fixture(scope="module")
def corner():
    return render("reference", "corner", supersample=1)


@pytest.fixture(scope="module")
def lab():
    return render("reference", "lab", supersample=1)


@pytest.mark.parametrize("which", ["ref", "knocked", "lab", "corner"])
def test_line_truth_points_trace_onto_their_lines(which, request):
    img, t = request.getfixturevalue(which)
    calib = calib_mod.loads(t["calibration_yaml"])
    f = load_field(t["field_name"])
    uv = t["line_points_px"]
    assert len(uv) > 300
    x, y, st = trace.ground_from_pixel(calib, uv[:, 0], uv[:, 1])
    assert np.all(st == trace.VALID)
    X, Y = field_from_robot(t["pose"], x, y)
    d = f.distance_to_lines(X, Y)
    assert np.max(d) < 0.5 * f.line_width_mm
    np.testing.assert_allclose(np.c_[X, Y], t["line_points_field_mm"], atol=1.0)


@pytest.mark.parametrize("which", ["ref", "knocked", "lab", "corner"])
def test_image_is_white_at_line_truth_points(which, request):
    """The rendered picture really has its lines where the truth says: near
    the robot (lines wider than ~2 px) the pixel at a line-centre truth
    point is much brighter than the carpet around it."""
    img, t = request.getfixturevalue(which)
    lum = luminance(img)
    uv = np.rint(t["line_points_px"]).astype(int)
    r = np.hypot(*t["line_points_robot_mm"].T)
    near = r < 2500
    assert near.sum() > 100
    carpet = lum[(t["labels"] == 0) & (t["mask"] == 1)]
    on_line = lum[uv[near, 1], uv[near, 0]]
    assert np.mean(on_line > np.median(carpet) + 40) > 0.9


def _post_centres(calib, scene):
    # independent of the renderer: robot-frame angle a from the front (+Z camera), left = +X camera
    p = scene.posts
    a = np.radians(p["angles_deg"])
    mcx, mcz = calib.mirror.axis_offset_mm
    return np.c_[mcx + p["distance_mm"] * np.sin(a), mcz + p["distance_mm"] * np.cos(a)], 0.5 * p["width_mm"]


@pytest.mark.parametrize("which", ["ref", "knocked"])
def test_mask_matches_the_geometry(which, request):
    img, t = request.getfixturevalue(which)
    calib = calib_mod.loads(t["calibration_yaml"])
    scene = loads_scene(t["scene_yaml"])
    W, H = calib.image_size
    v, u = np.mgrid[0:H, 0:W].astype(float)
    st, hit, _ = trace.mirror_rays_from_pixel(calib, u, v)
    lens_dir = trace.camera_rays_from_pixel(calib, u, v)
    # posts: the lens ray's horizontal path passes within the post radius of
    # its axis (closest approach), and it enters the post before it reaches
    # the mirror (or, off the mirror, below the post's top) and above the
    # post's bottom
    centres, rp = _post_centres(calib, scene)
    on = st == 0
    reach = np.where(on, np.linalg.norm(hit, axis=-1), np.inf)
    Lh = np.hypot(lens_dir[..., 0], lens_dir[..., 2])
    e = lens_dir[..., [0, 2]] / Lh[..., None]
    expect_post = np.zeros((H, W), bool)
    prof = calib.profile()
    for c in centres:
        s = e @ c                       # horizontal distance to the closest approach
        perp = np.abs(e[..., 0] * c[1] - e[..., 1] * c[0])
        chord = np.sqrt(np.maximum(rp * rp - perp * perp, 0))
        t_in = (s - chord) / Lh         # ray parameter where it enters the post
        t_out = (s + chord) / Lh
        top = calib.mirror.apex_height_mm + prof.sag(np.linalg.norm(c))
        y_out = t_out * lens_dir[..., 1]
        expect_post |= ((perp < rp) & (t_in > 0) & (t_in < reach) & (y_out > scene.posts["bottom_mm"])
                        & (on | (t_in * lens_dir[..., 1] < top)))
    got_post = t["labels"] == POST
    disagree = got_post != expect_post
    # only pixels whose ray grazes a post edge, its bottom or its top may differ
    assert disagree.sum() < 0.002 * got_post.sum()
    assert got_post.sum() > 3000
    # mount: exactly the pixels whose lens ray misses the mirror (unless a post is in front)
    np.testing.assert_array_equal(t["labels"] == MOUNT, (st != 0) & ~got_post)
    # the mask is 0 exactly on mount, lens, body and posts; the map marks those masked
    masked = np.isin(t["labels"], [MOUNT, LENS, BODY, POST])
    np.testing.assert_array_equal(t["mask"] == 0, masked)
    assert np.all(t["status"][masked & on] == trace.MASKED)
    # the strict mask removes the partly covered edge pixels as well, and only a rim of them
    strict = t["mask_strict"] == 1
    assert np.all(t["mask"][strict] == 1)
    extra = (t["mask"] == 1) & ~strict
    assert 0 <= extra.sum() < 0.05 * masked.sum()
    assert np.all(t["status"][~masked] == trace.VALID)


def test_body_and_lens_match_the_geometry(ref):
    """Robot top: the reflected ray, traced by the core onto the plane of the
    top, falls inside the outline (flat front); lens: it crosses the lens
    top's plane within the lens radius of the lens axis (aligned robot)."""
    img, t = ref
    calib = calib_mod.loads(t["calibration_yaml"])
    scene = loads_scene(t["scene_yaml"])
    W, H = calib.image_size
    v, u = np.mgrid[0:H, 0:W].astype(float)
    top = t["robot_top_height_mm"]
    pinhole_h = calib.ground.mirror_height_mm - calib.mirror.apex_height_mm
    x, y = body_plane.plane_from_pixel(calib, u, v, pinhole_h - top)
    R = scene.robot["radius_mm"]
    half = 0.5 * scene.robot["front_size_mm"]
    inside = (np.hypot(x, y) <= R) & (x <= math.sqrt(R * R - half * half))
    lx, ly, lst = trace.ground_from_pixel(plate_calibration(calib, pinhole_h + scene.lens["top_mm"]), u, v)
    in_lens = np.hypot(lx, ly) <= scene.lens["radius_mm"]
    labels = t["labels"]
    free = labels != POST
    np.testing.assert_array_equal((labels == LENS)[free], in_lens[free])
    body_expect = inside & ~in_lens & free
    assert ((labels == BODY) != body_expect).sum() == 0
    # the picture: the lens is white, the top is dark
    lum = luminance(img)
    assert np.median(lum[labels == LENS]) > 180
    assert np.median(lum[labels == BODY]) < 60
    lc = t["lens_center_px"]
    assert lum[int(round(lc[1])), int(round(lc[0]))] > 180


def test_heading_and_centres(ref, knocked):
    _, t = ref
    assert t["heading_deg"] == pytest.approx(90.0, abs=1e-6)     # front at the top
    np.testing.assert_allclose(t["robot_center_px"], [319.5, 239.5], atol=1e-6)
    np.testing.assert_allclose(t["lens_center_px"], [319.5, 239.5], atol=1e-6)
    # a sensor spin alone turns the picture (and the heading) by its angle
    calib = calib_mod.reference().with_values({"camera.ccd_rotation_deg": [4.0, 0.0, 0.0]})
    _, t4 = render(calib, "reference", supersample=1)
    assert abs(t4["heading_deg"] - 90.0) == pytest.approx(4.0, abs=0.05)
    # the knocked robot: the body outline's centre in the image is the robot centre's image
    _, tk = knocked
    ol = tk["body_outline_px"]
    assert np.all(np.isfinite(ol))
    assert np.hypot(*(ol.mean(axis=0) - tk["robot_center_px"])) < 6.0


def test_posts_in_the_truth_and_in_the_image(ref):
    img, t = ref
    # robot-frame 60, 180, 300 degrees (front = image top, left = image right)
    np.testing.assert_allclose(np.sort(t["post_angles_deg"]), [30.0, 150.0, 270.0], atol=1e-6)
    w = 2 * math.degrees(math.asin(0.5 * 1.2 / 15.0))
    np.testing.assert_allclose(t["post_widths_deg"], w, rtol=0.02)
    lum = luminance(img)
    c = t["lens_center_px"]
    r = 0.75 * t["rim_radius_px"]
    for a in t["post_angles_deg"]:
        for da, dark in ((0.0, True), (12.0, False), (-12.0, False)):
            ar = math.radians(a + da)
            uu, vv = c[0] + r * math.cos(ar), c[1] - r * math.sin(ar)
            val = lum[int(round(vv)), int(round(uu))]
            assert (val < 50) if dark else (val > 60)


def test_rim_truth_matches_analysis_and_image(ref, knocked):
    for _img, t in (ref, knocked):
        calib = calib_mod.loads(t["calibration_yaml"])
        rim = analysis.rim_in_image(calib)
        np.testing.assert_allclose(t["rim_center_px"], rim["center_px"], atol=1e-9)
        assert t["rim_radius_px"] == pytest.approx(rim["radius_px"])
        cx, cy, a, b, ang = t["rim_ellipse"]
        assert np.hypot(cx - rim["center_px"][0], cy - rim["center_px"][1]) < 1.0
        assert b <= a and abs(0.5 * (a + b) - rim["radius_px"]) < 1.0
    # the reference rim is a circle of ~273 px about the image centre (MODEL.md)
    _, t = ref
    assert t["rim_radius_px"] == pytest.approx(273, abs=1.5)
    # in the image: the picture ends at the truth rim: dark (mount) from 3 px
    # outside, brighter just inside, along every direction in the frame
    img, t = ref
    lum = luminance(img)
    cx, cy = t["rim_center_px"]
    R = t["rim_radius_px"]
    a = np.radians(np.arange(0, 360, 1.0))[:, None]
    H, W = lum.shape

    def ring(r0, r1):
        r = np.linspace(r0, r1, 6)[None, :]
        u = np.rint(cx + r * np.cos(a)).astype(int)
        v = np.rint(cy - r * np.sin(a)).astype(int)
        ok = np.all((u >= 0) & (u < W) & (v >= 0) & (v < H), axis=1)
        return ok, lum[np.clip(v, 0, H - 1), np.clip(u, 0, W - 1)].max(axis=1)

    ok_in, inside = ring(R - 8, R - 3)
    ok_out, outside = ring(R + 3, R + 8)
    ok = ok_in & ok_out
    assert ok.sum() > 100
    assert np.all(outside[ok] < 45)
    assert np.mean(inside[ok] > outside[ok] + 25) > 0.9


def test_goals_are_3d_and_the_ground_map_gets_them_wrong(lab):
    img, t = lab
    f = load_field("lab6x4")
    g = t["labels"] == GOAL
    assert g.sum() > 500
    ok = g & (t["status"] == trace.VALID)
    X, Y = field_from_robot(t["pose"], t["x_mm"][ok], t["y_mm"][ok])
    # posts, bar and net stand above the ground: the ground-plane map puts
    # them behind the goal line, never in front of it
    x_line = f.goals[0]["x_mm"]
    assert np.all(np.abs(X) > x_line - 30)
    assert np.median(np.abs(X)) > x_line + 150


def test_same_seed_same_image_other_seed_differs():
    a, ta = render("reference", "lab", supersample=1)
    b, tb = render("reference", "lab", supersample=1)
    assert np.array_equal(a, b)
    np.testing.assert_array_equal(ta["line_points_px"], tb["line_points_px"])
    c, _ = render("reference", load_scene("lab").replace(seed=99), supersample=1)
    assert not np.array_equal(a, c)
    assert np.mean(a != c) > 0.3   # noise and surroundings differ


def test_supersampling_antialiases_line_edges(ref):
    """With 4 samples a pixel, line edges take intermediate values; with one
    sample (and no noise, no blur) every carpet pixel is either line or carpet."""
    scene = load_scene("reference").replace(**{"noise.sigma_dn": 0.0, "noise.shot_dn": 0.0,
                                               "blur.aperture_mm": 0.0, "blur.base_px": 0.0, "carpet.texture": 0.0,
                                               "vignetting": 0.0})
    one, t = render("reference", scene, supersample=1)
    four, _ = render("reference", scene, supersample=4)
    m = (t["labels"] == 0) & (t["mask"] == 1)
    g1 = one[..., 1][m].astype(int)
    g4 = four[..., 1][m].astype(int)
    lo, hi = np.percentile(g1, 5), np.percentile(g1, 99.9)

    def between(g):
        return np.mean((g > lo + 15) & (g < hi - 15))

    assert between(g1) < 0.001
    assert between(g4) > 0.01


def test_noise_scale_and_poor_light():
    scene = load_scene("reference")
    a, _ = render("reference", scene, supersample=1, noise_scale=0.0)
    b, _ = render("reference", scene, supersample=1, noise_scale=2.0)
    c, _ = render("reference", scene, supersample=1, noise_scale=4.0)
    d1 = np.std(b.astype(float) - a)
    d2 = np.std(c.astype(float) - a)
    assert d2 / d1 == pytest.approx(2.0, rel=0.15)
    dark, _ = render("reference", "poor-light", supersample=1)
    assert luminance(dark).mean() < 0.75 * luminance(a).mean()


def test_truth_round_trip(tmp_path, knocked):
    _, t = knocked
    save_truth(tmp_path / "t.npz", t)
    back = load_truth(tmp_path / "t.npz")
    for key in ("calibration_yaml", "scene_yaml", "x_mm", "y_mm", "status", "mask", "rim_center_px",
                "rim_radius_px", "rim_ellipse", "lens_center_px", "robot_center_px", "heading_deg",
                "post_angles_deg", "post_widths_deg", "line_points_px", "line_points_field_mm",
                "line_points_robot_mm", "pose"):
        assert key in back
        if isinstance(t[key], str):
            assert back[key] == t[key]
        else:
            np.testing.assert_array_equal(np.asarray(back[key]), np.asarray(t[key]))
    assert calib_mod.loads(back["calibration_yaml"]) == knock.knocked_preset()


def test_knocked_preset_and_random_knock():
    k = knock.knocked_preset()
    assert all(knock.in_knock_ranges(k).values())
    assert k.camera.ccd_offset_mm != (0.0, 0.0)
    assert max(abs(a) for a in k.camera.ccd_rotation_deg[1:]) == pytest.approx(2.0)
    assert max(abs(a) for a in k.ground.tilt_deg) == pytest.approx(1.0)
    assert k.mirror.axis_offset_mm != (0.0, 0.0)
    rng = np.random.default_rng(5)
    draws = [knock.random_knock(calib_mod.reference(), rng) for _ in range(200)]
    for key, (lo, hi) in knock.KNOCK_RANGES.items():
        vals = np.array([float(c.get(key)) for c in draws])
        assert vals.min() >= lo and vals.max() <= hi
        # uniform over the whole range: both ends are reached
        assert vals.min() < lo + 0.1 * (hi - lo) and vals.max() > hi - 0.1 * (hi - lo)
    assert resolve_calibration("knocked") == k


@pytest.mark.parametrize("change, key", [
    ({"robot": {"front": "round"}}, "robot.front"),
    ({"posts": {"angles_deg": [1, 2]}}, "posts.angles_deg"),
    ({"supersample": 3}, "supersample"),
    ({"colour": 1}, "colour"),
    ({"lighting": {"exposure": -1}}, "lighting.exposure"),
    ({"noise": {"sigma": 1}}, "noise.sigma"),
    ({"jpeg_quality": 0}, "jpeg_quality"),
    ({"obstacles": [{"x_mm": 1000}]}, "obstacles[0].y_mm"),
    ({"obstacles": [{"x_mm": 1000, "y_mm": 0, "size_mm": 0}]}, "obstacles[0].size_mm"),
    ({"obstacles": [{"x_mm": 1000, "y_mm": 0, "colour": 1}]}, "obstacles[0].colour"),
    ({"obstacles": {"x_mm": 1000}}, "obstacles"),
])
def test_bad_scenes(change, key):
    import yaml

    doc = {"scene": 1, **change}
    with pytest.raises(SceneError) as ei:
        loads_scene(yaml.safe_dump(doc), "s.yaml")
    assert str(ei.value).startswith(f"s.yaml: {key}: ")


def test_scene_checks_against_the_calibration():
    scene = load_scene("reference").replace(**{"robot.top_height_mm": 800.0})
    with pytest.raises(SceneError, match="top_height_mm.*pinhole"):
        render("reference", scene, supersample=1)
    # an obstacle standing on the robot itself
    scene = load_scene("reference").replace(obstacles=[{"x_mm": 300.0, "y_mm": 0.0}])
    with pytest.raises(SceneError, match=r"obstacles\[0\].*clear of the robot"):
        render("reference", scene, supersample=1)
    # a post across the rim (35 mm) is neither seen directly nor in the mirror
    scene = load_scene("reference").replace(**{"posts.distance_mm": 35.0, "posts.width_mm": 4.0})
    with pytest.raises(SceneError, match=r"posts.distance_mm.*inside the mirror rim.*or beyond it"):
        render("reference", scene, supersample=1)


def test_posts_beyond_the_rim_are_seen_in_the_mirror():
    """Posts 62 mm from the axis (rim 35 mm) stand on the robot's top: the
    camera sees them only in the mirror, dark on the carpet between the body
    and the rim, masked, and their truth says so."""
    scene = load_scene("reference").replace(**{"posts.distance_mm": 62.0, "posts.width_mm": 4.0})
    img, t = render("reference", scene, supersample=1)
    assert bool(t["posts_in_mirror"])
    lab, mask = t["labels"], t["mask"]
    c, r = t["lens_center_px"], t["rim_radius_px"]
    vv, uu = np.mgrid[:lab.shape[0], :lab.shape[1]]
    inside = np.hypot(uu - t["rim_center_px"][0], vv - t["rim_center_px"][1]) < r
    post = (lab == POST) & inside
    assert post.sum() > 1000 and not mask[post].any()
    lum = luminance(img)
    for a in t["post_angles_deg"]:
        ar = math.radians(a)
        for f in (0.55, 0.75):
            u0, v0 = c[0] + f * r * math.cos(ar), c[1] - f * r * math.sin(ar)
            assert lum[int(round(v0)), int(round(u0))] < 50
    # the reference robot's posts at 60, 180, 300 degrees: their reflections are radial lines there
    np.testing.assert_allclose(np.sort(t["post_angles_deg"]), [30.0, 150.0, 270.0], atol=0.05)


def test_an_obstacle_hides_the_ground_behind_it():
    """A block on the field: its pixels are labelled as the obstacle, in its
    colour, in the directions of its corners and out to the horizon (it is
    taller than the camera); the ground's map does not change."""
    base = load_scene("reference")
    block = {"x_mm": 1200.0, "y_mm": 0.0, "size_mm": 500.0, "height_mm": 800.0, "rgb": [200, 30, 30]}
    img0, t0 = render("reference", base, supersample=1)
    img1, t1 = render("reference", base.replace(obstacles=[block]), supersample=1)
    hit = t1["labels"] == OBSTACLE
    assert hit.sum() > 2000 and not (t0["labels"] == OBSTACLE).any()
    assert np.mean(t0["labels"][hit] == GROUND) > 0.5     # the carpet it stands on, before
    red = img1[hit].astype(float)
    assert np.median(red[:, 0] - red[:, 1]) > 60
    # the ground under and behind it, where the map looks: ahead of the robot (+x), from
    # the block's near face (950 mm) outwards, within its sides' directions
    ok = t1["status"] == trace.VALID
    x, y = t1["x_mm"], t1["y_mm"]
    behind = ok & (x > 1000.0) & (np.abs(y) < 0.2 * x)
    assert np.mean(hit[behind]) > 0.95
    np.testing.assert_array_equal(t0["x_mm"], t1["x_mm"])


def test_render_command(tmp_path, capsys):
    out, tr = tmp_path / "a.png", tmp_path / "a.npz"
    rc = cli_main(["render", "reference", "-o", str(out), "--truth", str(tr), "--field", "cambada-lab",
                   "--pose", "0,0,45", "--seed", "7", "--supersample", "1", "--noise-scale", "0.5"])
    assert rc == 0 and out.exists() and tr.exists()
    t = load_truth(tr)
    assert t["field_name"] == "cambada-lab"
    np.testing.assert_allclose(t["pose"], [0, 0, math.radians(45)])
    # bad options: exit 2, a message naming the option, nothing written
    for argv, words in ((["--pose", "1,2"], "--pose"), (["--scene", "nope"], "nope"),
                        (["--field", str(tmp_path / "f.yaml")], "f.yaml"), (["--supersample", "2"], "supersample")):
        o = tmp_path / "b.png"
        rc = cli_main(["render", "reference", "-o", str(o)] + argv)
        assert rc == 2 and not o.exists()
        assert words in capsys.readouterr().err


def test_scene_names_its_calibration(tmp_path):
    """A scene file's calibration path is relative to the scene file; the
    command line's calibration wins over it."""
    k = knock.knocked_preset()
    k.save(tmp_path / "robot.yaml")
    (tmp_path / "s.yaml").write_text("scene: 1\ncalibration: robot.yaml\nfield: cambada-lab\nsupersample: 1\n")
    assert cli_main(["render", "-o", str(tmp_path / "a.png"), "--scene", str(tmp_path / "s.yaml"),
                     "--truth", str(tmp_path / "a.npz")]) == 0
    assert calib_mod.loads(load_truth(tmp_path / "a.npz")["calibration_yaml"]) == k
    assert cli_main(["render", "reference", "-o", str(tmp_path / "b.png"), "--scene", str(tmp_path / "s.yaml"),
                     "--truth", str(tmp_path / "b.npz")]) == 0
    assert calib_mod.loads(load_truth(tmp_path / "b.npz")["calibration_yaml"]) == calib_mod.reference()


def test_flipped_camera_keeps_the_physics():
    """A camera that delivers flipped frames: the front stays at the top, and
    the robot's left moves to the image's left (posts mirror about the
    vertical)."""
    calib = calib_mod.reference().with_values({"camera.flip_horizontal": True})
    img, t = render(calib, "reference", supersample=1)
    assert t["heading_deg"] == pytest.approx(90.0, abs=1e-6)
    # robot-frame 60, 180, 300 degrees -> image 150, 270, 30 when not reversed
    np.testing.assert_allclose(t["post_angles_deg"], [150.0, 270.0, 30.0], atol=1e-6)
    f = load_field(t["field_name"])
    uv = t["line_points_px"]
    x, y, st = trace.ground_from_pixel(calib, uv[:, 0], uv[:, 1])
    X, Y = field_from_robot(t["pose"], x, y)
    assert np.max(f.distance_to_lines(X, Y)) < 0.5 * f.line_width_mm


def test_deterministic_across_processes(tmp_path):
    """The command in a fresh process writes the same pixels as an
    in-process render with the same seed."""
    import subprocess
    import sys

    from catamap.util.fileio import read_image

    out = tmp_path / "p.png"
    subprocess.run([sys.executable, "-m", "catamap", "render", "reference", "--scene", "corner",
                    "--supersample", "1", "--seed", "11", "-o", str(out)], check=True, capture_output=True)
    here, _ = render("reference", load_scene("corner").replace(seed=11), supersample=1)
    assert np.array_equal(read_image(out), here)


@pytest.mark.parametrize("angle", [30.0, 120.0, 0.0, 95.0])
def test_rim_ellipse_convention(angle):
    """rim_ellipse's angle is the image angle (counter-clockwise from +u with
    v down) of the major axis, a >= b."""
    from catamap.util.fit2d import ellipse_params

    s = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    th = math.radians(angle)
    du, dv = math.cos(th), -math.sin(th)          # the major axis on screen
    u = 300 + 100 * np.cos(s) * du - 60 * np.sin(s) * dv
    v = 200 + 100 * np.cos(s) * dv + 60 * np.sin(s) * du
    cx, cy, a, b, ang = ellipse_params(u, v)
    assert (cx, cy, a, b) == (pytest.approx(300, abs=1e-3), pytest.approx(200, abs=1e-3),
                              pytest.approx(100, abs=1e-2), pytest.approx(60, abs=1e-2))
    assert abs((ang - angle + 90) % 180 - 90) < 0.01
