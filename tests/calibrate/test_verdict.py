"""The verdict on a calibration, the spin from the user's heading or the
motion, and the field choice: on built fit results, and end to end on a
rendered frame (a wrong field must be warned about and exit 3)."""

import math

import numpy as np
import pytest

from catamap.calibrate import field_choice, from_features, pipeline, spin, verdict
from catamap.calibrate.errors import StepError
from catamap.calibrate.field_fit import FitResult
from catamap.cli import main
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import knocked_preset
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import write_png


def _fit(e_px, az=None, rng_mm=None, moves=None) -> FitResult:
    n = len(e_px)
    az = np.linspace(-math.pi, math.pi, n, endpoint=False) if az is None else az
    rng_mm = np.linspace(500, 6000, n) if rng_mm is None else rng_mm
    params = [{"key": k, "start": 0.0, "value": m * s, "sigma": 0.1 * s, "prior_sigma": s, "determined": True}
              for k, m, s in (moves or [("ground.mirror_height_mm", 0.5, 40.0)])]
    e = np.asarray(e_px, float)
    return FitResult(calib=None, poses=[(0.0, 0.0, 0.0)], params=params, held=[], cost_px={}, residuals_mm=[10 * e],
                     residuals_px=[e], ranges_mm=[np.asarray(rng_mm)], azimuth_rad=[np.asarray(az)],
                     timings_ms={}, ambiguous_poses=[[]], n_points=[n])


def test_a_fit_that_explains_its_lines_is_good():
    v = verdict.judge(_fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200))), field_name="msl2023")
    assert v.ok, v.reasons
    assert v.evidence["explained_share"] > 0.9
    assert v.evidence["sectors_covered"] == 12
    assert v.summary().startswith("verdict: good")


def test_an_unknown_mirror_fitted_with_a_fisheye_wide_lens_says_the_optics_are_not_the_robots():
    """The lines draw the same map with the mirror a few mm from the pinhole
    and a 0.4 mm lens: the rim then lies about 55 to 70 degrees off the lens
    axis, which no pinhole lens reaches. A note, not a reason: the map stands."""
    fit = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    fit.calib = calib_mod.reference()
    v = verdict.judge(fit, mirror_unknown=True)
    assert v.ok and 14.0 < v.evidence["rim_angle_deg"] < 17.0 and not any("lens sees" in n for n in v.notes)
    fit.calib = calib_mod.reference().with_values({"mirror.apex_height_mm": 9.0, "camera.focal_mm": 1.2})
    v = verdict.judge(fit, mirror_unknown=True)
    assert v.ok and v.evidence["rim_angle_deg"] > 45.0
    assert any("lens sees the mirror's rim" in n and "not the robot's" in n for n in v.notes), v.notes


def test_most_pixels_off_the_lines_is_a_wrong_field():
    e = np.r_[np.zeros(300), np.full(900, 7.0)]    # a quarter on the lines: a small median is not enough
    np.random.default_rng(1).shuffle(e)
    v = verdict.judge(_fit(e), field_name="lab6x4")
    assert not v.ok
    assert any("lab6x4" in r and "field" in r for r in v.reasons)


def test_a_parameter_pushed_far_beyond_its_prior_is_doubtful():
    v = verdict.judge(_fit(np.zeros(1000), moves=[("ground.mirror_height_mm", -11.6, 40.0)]))
    assert not v.ok
    assert any("ground.mirror_height_mm" in r for r in v.reasons)


def test_lines_seen_on_one_side_only_or_only_near_are_doubtful():
    n = 1000
    one_side = verdict.judge(_fit(np.zeros(n), az=np.linspace(0, 1.0, n)))
    assert any("directions" in r for r in one_side.reasons)
    near_only = verdict.judge(_fit(np.zeros(n), rng_mm=np.linspace(300, 1500, n)))
    assert any("extrapolation" in r for r in near_only.reasons)



def test_an_unknown_mirror_with_no_line_near_the_robot_is_doubtful():
    # lines from 2.6 m out only: a known mirror's profile carries the map inwards, a fitted one does not
    far_only = _fit(np.zeros(1000), rng_mm=np.linspace(2600, 9000, 1000))
    assert verdict.judge(far_only).ok
    v = verdict.judge(far_only, mirror_unknown=True)
    assert not v.ok
    assert any("no nearer than 2.9 m" in r and "inner zone" in r for r in v.reasons), v.reasons
    assert v.evidence["explained_near_mm"] == pytest.approx(2920.0, abs=1.0)
    # explained lines from 1 m out are enough; near pixels off every line do not count
    e = np.r_[np.full(200, 5.0), np.zeros(1000)]
    near = _fit(e, rng_mm=np.r_[np.linspace(500, 1500, 200), np.linspace(1000, 9000, 1000)])
    assert verdict.judge(near, mirror_unknown=True).ok
    off_near = _fit(e, rng_mm=np.r_[np.linspace(500, 1500, 200), np.linspace(2500, 9000, 1000)])
    assert not verdict.judge(off_near, mirror_unknown=True).ok
    # nothing explained: the explained share says so, and the evidence has no nearest range
    none = verdict.judge(_fit(np.full(1000, 5.0)), mirror_unknown=True)
    assert none.evidence["explained_near_mm"] is None
    assert not none.ok and not any("no nearer" in r for r in none.reasons)

def test_an_uncertain_spin_is_doubtful_and_so_is_an_unmeasured_one():
    ev = verdict.spin_evidence("front", 2.0, 12.0)       # 35 mm at 1 m against 12 mm/px
    v = verdict.judge(_fit(np.zeros(1000)), spin=ev)
    assert not v.ok and any("spin" in r for r in v.reasons)
    # no front: the spin is the base's, off by up to the knock range (5 deg, 87 mm at 1 m)
    v = verdict.judge(_fit(np.zeros(1000)), spin=verdict.spin_evidence("image-top", None, 12.0))
    assert not v.ok and any("no front found" in r and "--front-deg" in r for r in v.reasons), v.reasons
    # a front seen in the image that no spin search could place on the robot-top plane: unmeasured too
    v = verdict.judge(_fit(np.zeros(1000)), spin=verdict.spin_evidence("front-unread", None, 12.0))
    assert not v.ok and any("could not be read on the robot-top plane" in r for r in v.reasons), v.reasons
    # the user's front is a measurement: judged by its own spread
    v = verdict.judge(_fit(np.zeros(1000)), spin=verdict.spin_evidence("user", 0.1, 12.0))
    assert v.ok, v.reasons
    # with no resolution to compare (no field fitted), a note
    v = verdict.judge(_fit(np.zeros(1000)), spin=verdict.spin_evidence("image-top", None, None))
    assert v.ok and any("no front found" in n for n in v.notes)


def test_two_fits_that_explain_the_lines_alike_but_map_apart_are_doubtful():
    """An unknown mirror's evidence (catamap.calibrate.unknown_mirror.determinacy):
    another fit as good as the kept one, its map 57 mm away at 1 m."""
    good = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    far = {"indistinct": 1, "spread_1m_mm": 57.0, "resolution_1m_mm": 12.0}
    v = verdict.judge(good, field_name="msl2008", determinacy=far)
    assert not v.ok and any("does not pin" in r for r in v.reasons), v.reasons
    assert v.evidence["determinacy"] == far
    near = {"indistinct": 1, "spread_1m_mm": 5.0, "resolution_1m_mm": 12.0}
    assert verdict.judge(good, field_name="msl2008", determinacy=near).ok


def test_an_asphere_whose_map_lies_far_from_the_conics_is_doubtful():
    """The asphere kept over the conic on the same lines (unknown_mirror.profile_spread):
    their maps 45 mm apart at 3 m against 61 mm/px is within the resolution; 150 mm is not."""
    good = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    rows = [{"r_mm": 1000.0, "spread_mm": 7.0, "resolution_mm_per_px": 12.0},
            {"r_mm": 2000.0, "spread_mm": 20.0, "resolution_mm_per_px": 30.0},
            {"r_mm": 3000.0, "spread_mm": 45.0, "resolution_mm_per_px": 61.0}]
    det = {"indistinct": 0, "spread_1m_mm": 0.0, "resolution_1m_mm": 12.0, "profile_spread": rows}
    assert verdict.judge(good, determinacy=det).ok
    rows[2]["spread_mm"] = 150.0
    v = verdict.judge(good, determinacy=det)
    assert not v.ok
    assert any("150 mm apart at 3 m" in r and "mirror's shape" in r for r in v.reasons), v.reasons


def test_the_tops_two_builds_are_named_when_they_make_the_spins_uncertainty():
    """A ground tilt turns the front read on a top level with the ground
    from the one read square to the mirror axis: when that gap is the
    larger part of the spin's spread, the reason says so; a small gap, not."""
    ev = verdict.spin_evidence("front", 1.1, 12.0, top_gap_deg=1.05)
    assert ev["top_plane_gap_deg"] == 1.05
    v = verdict.judge(_fit(np.zeros(1000)), spin=ev)
    assert not v.ok and any("the robot's top" in r and "1.05 deg" in r for r in v.reasons), v.reasons
    v = verdict.judge(_fit(np.zeros(1000)), spin=verdict.spin_evidence("front", 1.1, 12.0, top_gap_deg=0.1))
    assert not v.ok and not any("the robot's top" in r for r in v.reasons), v.reasons


def test_a_robot_centre_the_body_does_not_measure_is_doubtful():
    """A body read on the mirror axis (as a top carried by the mirror's
    mount always is) or no body at all leaves the robot centre to the
    knock's 20 mm each way, more than the resolution at 1 m; a body off the
    axis or the user's centre measures it; a coarse resolution leaves a note."""
    fit = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    for source, offset in (("concentric", (0.6, -0.5)), ("none", (0.0, 0.0))):
        v = verdict.judge(fit, centre=verdict.centre_evidence(source, offset, 12.0))
        assert not v.ok and len(v.reasons) == 1
        assert "robot centre" in v.reasons[0] and "--center-offset-mm" in v.reasons[0], v.reasons
        assert v.evidence["centre"] == {"source": source, "offset_mm": list(offset), "resolution_1m_mm": 12.0}
    assert "centred on the mirror axis (0.8 mm off it)" in verdict.judge(
        fit, centre=verdict.centre_evidence("concentric", (0.6, -0.5), 12.0)).reasons[0]
    for source in ("body", "user"):
        assert verdict.judge(fit, centre=verdict.centre_evidence(source, (14.0, -3.0), 12.0)).ok
    coarse = verdict.judge(fit, centre=verdict.centre_evidence("concentric", (0.1, 0.1), 40.0))
    assert coarse.ok and any("--center-offset-mm" in n for n in coarse.notes)


def test_a_centre_read_on_an_assumed_top_depth_counts_that_depths_spread():
    """The body's centre, read on a robot-top plane whose depth was assumed,
    is uncertain by its shift for TOP_DEPTH_SIGMA_MM: beyond the resolution
    alone, or in quadrature with the spin and the fit's parameters."""
    fit = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    v = verdict.judge(fit, centre=verdict.centre_evidence("body", (14.0, -3.0), 12.0, top_sigma_mm=13.0))
    assert not v.ok and len(v.reasons) == 1 and "--top-below-pinhole-mm" in v.reasons[0], v.reasons
    assert v.evidence["centre"]["top_sigma_mm"] == 13.0
    centre = verdict.centre_evidence("body", (14.0, -3.0), 12.0, top_sigma_mm=8.0)
    assert verdict.judge(fit, centre=centre).ok
    spin = verdict.spin_evidence("front", 0.4, 12.0)          # 7.0 mm at 1 m
    rows = [{"r_mm": 1000.0, "points": 36, "sigma_mm": 6.0, "resolution_mm_per_px": 12.0}]
    assert verdict.judge(fit, spin=spin, map_sigma=rows).ok    # 9.2 mm without the centre
    v = verdict.judge(fit, spin=spin, map_sigma=rows, centre=centre)
    assert not v.ok and len(v.reasons) == 1, v.reasons
    assert "the robot centre on the top's assumed depth (8.0 mm)" in v.reasons[0]
    assert "together leave the map 12.2 mm uncertain at 1 m" in v.reasons[0], v.reasons
    given = verdict.centre_evidence("body", (14.0, -3.0), 12.0)
    assert "top_sigma_mm" not in given and verdict.judge(fit, spin=spin, map_sigma=rows, centre=given).ok


def test_the_centre_is_concentric_only_within_a_millimetre_or_so_of_the_axis():
    from catamap.detect.features import Features

    c = knocked_preset()
    feats = Features((640, 480), {}, {}, body={"outline_px": [[1.0, 2.0]] * 10})
    for offset, want in (((0.9, -1.0), "concentric"), ((1.2, 1.2), "body"), ((10.0, -5.0), "body")):
        got = pipeline._centre_source(c.with_values({"robot.center_offset_mm": list(offset)}), feats,
                                      pipeline.Options())
        assert got[1] == (want, None)
    assert pipeline._centre_source(c, Features((640, 480), {}, {}, None), pipeline.Options())[1] == ("none", None)
    given, source = pipeline._centre_source(c, feats, pipeline.Options(center_offset_mm=(3.0, -4.0)),
                                            top_assumed=True)
    assert source == ("user", None) and given.robot.center_offset_mm == (3.0, -4.0)


def test_a_front_in_the_image_that_the_plane_cannot_read_leaves_the_spin_unmeasured():
    """A JPEG render (seed 4242, render04 at quality 40): the body's front
    found in the image, its heading on the plane jumping with the spin, the
    spin held at 0 and 61 mm off at 1 m. It was reported as the front's,
    with no spread."""
    ps = from_features.ParameterSet()
    ps.derived["front"] = {"source": "no front found", "front_found": True}
    held = knocked_preset().with_values({"camera.ccd_rotation_deg[0]": 0.0})
    assert pipeline._front_unread("front", ps, 0.0, held)
    # a search after the fit that placed it moved the spin: measured
    assert not pipeline._front_unread("front", ps, 0.0, held.with_values({"camera.ccd_rotation_deg[0]": 2.7}))
    ps.derived["front"]["source"] = "body front"
    assert not pipeline._front_unread("front", ps, 0.0, held)
    assert not pipeline._front_unread("image-top", ps, 0.0, held)


def test_a_base_of_another_size_is_refused_by_the_library_too():
    """The command makes a start for a frame of another size; the library
    call with a base of the wrong size would trace every pixel about the
    wrong image centre, and said nothing."""
    small = np.zeros((346, 461, 3), np.uint8)
    with pytest.raises(StepError, match=r"461 x 346 px but <reference robot> is for 640 x 480 px"):
        pipeline.calibrate(small, calib_mod.reference())


def test_a_map_the_lines_do_not_pin_to_the_resolution_is_doubtful():
    good = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    rows = [{"r_mm": 1000.0, "points": 36, "sigma_mm": 4.0, "resolution_mm_per_px": 12.0},
            {"r_mm": 3000.0, "points": 36, "sigma_mm": 70.0, "resolution_mm_per_px": 53.0}]
    v = verdict.judge(good, field_name="msl2008", map_sigma=rows)
    assert not v.ok and any("pin the map only to 70.0 mm at 3 m" in r for r in v.reasons), v.reasons
    assert v.evidence["map_sigma"][1]["sigma_mm"] == 70.0
    rows[1]["sigma_mm"] = 20.0
    assert verdict.judge(good, field_name="msl2008", map_sigma=rows).ok
    # a ring that the image does not see is no evidence either way, and no NaN in the document
    unseen = [{"r_mm": 5000.0, "points": 0, "sigma_mm": math.nan, "resolution_mm_per_px": math.nan}]
    v = verdict.judge(good, field_name="msl2008", map_sigma=unseen)
    assert v.ok and v.evidence["map_sigma"][0]["sigma_mm"] is None


def test_a_spin_and_a_fit_each_within_the_resolution_can_together_be_beyond_it():
    good = _fit(np.abs(np.random.default_rng(0).normal(0, 0.3, 1200)))
    spin = verdict.spin_evidence("front", 0.6, 12.0)          # 10.5 mm at 1 m
    rows = [{"r_mm": 1000.0, "points": 36, "sigma_mm": 9.0, "resolution_mm_per_px": 12.0}]
    v = verdict.judge(good, spin=spin, field_name="msl2008", map_sigma=rows)
    assert not v.ok and len(v.reasons) == 1, v.reasons
    assert "together leave the map 13.8 mm uncertain at 1 m" in v.reasons[0], v.reasons
    rows[0]["sigma_mm"] = 4.0                                  # 11.2 mm together
    assert verdict.judge(good, spin=spin, field_name="msl2008", map_sigma=rows).ok
    # one of them alone beyond it says so once, not twice
    rows[0]["sigma_mm"] = 13.0
    v = verdict.judge(good, spin=spin, field_name="msl2008", map_sigma=rows)
    assert len(v.reasons) == 1 and "pin the map only to 13.0 mm" in v.reasons[0], v.reasons


def test_turning_the_robot_frame_turns_the_mapped_ground():
    c = knocked_preset()
    delta = math.radians(3.0)
    turned = spin.turn_robot_frame(c, delta)
    W, H = c.image_size
    ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    u, v = W / 2 + 150 * np.cos(ang), H / 2 + 150 * np.sin(ang)
    x0, y0, s0 = trace.ground_from_pixel(c, u, v)
    x1, y1, s1 = trace.ground_from_pixel(turned, u, v)
    ok = (s0 == 0) & (s1 == 0)
    d = np.angle(np.exp(1j * (np.arctan2(y1, x1) - np.arctan2(y0, x0))))[ok]
    # about the robot's z axis: the optical axis is off it by the centre offset
    assert np.degrees(np.median(d)) == pytest.approx(3.0, abs=0.1)


def test_heading_and_motion_give_the_turn_or_say_why_not():
    c = knocked_preset()
    out, turn = spin.spin_from_heading(c, math.radians(182.0), 0.0)   # the field's symmetry: 2 deg
    assert turn == pytest.approx(2.0)
    assert out.camera.ccd_rotation_deg[0] != c.camera.ccd_rotation_deg[0]
    with pytest.raises(spin.SpinError, match="heading"):
        spin.spin_from_heading(c, math.radians(60.0), 0.0)
    h, sig = spin.heading_from_motion((0.0, 0.0, 0.1), (800.0, 800.0, 0.11), (3.0, 3.0), (3.0, 3.0))
    assert h == pytest.approx(math.pi / 4) and 0 < sig < 0.5
    with pytest.raises(spin.SpinError, match="moved only"):
        spin.heading_from_motion((0.0, 0.0, 0.0), (100.0, 0.0, 0.0))
    with pytest.raises(spin.SpinError, match="turned"):
        spin.heading_from_motion((0.0, 0.0, 0.0), (1000.0, 0.0, 0.3))
    # the second pose fitted as the field's half-turn twin: the same motion
    h2, _ = spin.heading_from_motion((0.0, 0.0, 0.1), (-800.0, -800.0, 0.1 + math.pi))
    assert h2 == pytest.approx(math.pi / 4)


@pytest.fixture(scope="module")
def msl2023_frame(tmp_path_factory):
    scene = load_scene("knocked")
    true = knocked_preset()
    img, truth = render.render(true, scene)
    path = tmp_path_factory.mktemp("frame") / "knocked.png"
    write_png(path, img)
    return path, img, truth, true, scene


def test_a_wrong_field_is_warned_about_and_exits_3(tmp_path, capsys, msl2023_frame):
    path = msl2023_frame[0]
    out = tmp_path / "c.yaml"
    rc = main(["calibrate", str(path), "--field", "lab6x4", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    assert "doubtful" in err and "lab6x4" in err
    # the calibration is written anyway, for inspection, with the verdict
    doc = calib_mod.load(out)
    assert doc.extra["verdict"]["status"] == "doubtful"


def test_the_right_field_is_good_and_the_heading_gives_the_spin(msl2023_frame):
    _, img, truth, true, scene = msl2023_frame
    heading = scene.pose["heading_deg"]
    res = pipeline.calibrate(img, calib_mod.reference(), compute_map=False, options=pipeline.Options(
        fields=(load_field(scene.field),), heading_deg=heading))
    assert res.verdict.ok, res.verdict.reasons
    assert res.verdict.evidence["spin"]["source"] == "heading"
    assert res.calib.camera.ccd_rotation_deg[0] == pytest.approx(true.camera.ccd_rotation_deg[0], abs=0.3)


def test_field_choice_keeps_the_lowest_robust_residual():
    fields = [load_field("msl2023"), load_field("lab6x4")]

    def fit_one(f):
        e = np.zeros(500) if f.name == "msl2023" else np.full(500, 3.0)
        return f.name, _fit(e)

    best, out, record = field_choice.choose_field(fields, fit_one)
    assert best.name == "msl2023" and out == "msl2023"
    assert record["runner_up"] == "lab6x4" and record["margin"] == pytest.approx(0.9, abs=1e-3)
    assert not record["ambiguous"]


def test_field_choice_fits_all_at_once_the_same_way():
    fields = [load_field("msl2023"), load_field("lab6x4"), load_field("msl2008")]

    def fit_one(f):
        if f.name == "msl2008":
            raise ValueError("no pose explains the lines")
        e = np.zeros(500) if f.name == "msl2023" else np.full(500, 3.0)
        return f.name, _fit(e)

    asked = []

    def fit_all(chosen):        # what the pipeline shares with the worker: values, or the error's message
        asked.append([f.name for f in chosen])
        out = []
        for f in chosen:
            try:
                out.append(fit_one(f))
            except ValueError as exc:
                out.append(str(exc))
        return out

    one = field_choice.choose_field(fields, fit_one)
    alls = field_choice.choose_field(fields, fit_one, fit_all=fit_all)
    assert asked == [["msl2023", "lab6x4", "msl2008"]]
    assert one[0].name == alls[0].name == "msl2023" and one[2] == alls[2]
    assert alls[2]["tried"][2]["error"] == "no pose explains the lines"


def test_the_front_from_motion_gives_the_spin(msl2023_frame):
    """The robot drove 1 m straight forward: the direction between the two
    fitted poses is its front, whatever the body shows."""
    _, img, truth, true, scene = msl2023_frame
    p = scene.pose
    h = math.radians(p["heading_deg"])
    moved = scene.replace(pose={"x_mm": p["x_mm"] + 1000 * math.cos(h), "y_mm": p["y_mm"] + 1000 * math.sin(h),
                                "heading_deg": p["heading_deg"]})
    img2, _ = render.render(true, moved)
    res = pipeline.calibrate(img, calib_mod.reference(), compute_map=False, options=pipeline.Options(
        fields=(load_field(scene.field),), motion_image=img2))
    spin_ev = res.verdict.evidence["spin"]
    assert spin_ev["source"] == "motion" and spin_ev["sigma_deg"] < 0.5
    assert res.calib.camera.ccd_rotation_deg[0] == pytest.approx(true.camera.ccd_rotation_deg[0], abs=0.5)
