"""Field models: exact distances, FIELD.md dimensions, file validation, poses."""

import math

import numpy as np
import pytest

from catamap.synth.field import (
    BUILTIN_FIELDS,
    FieldError,
    field_from_dict,
    field_from_robot,
    load_field,
    loads_field,
    robot_from_field,
)


def small_field(**extra):
    doc = {"field": 1, "name": "t", "length_mm": 4000, "width_mm": 3000, "line_width_mm": 100,
           "segments": [{"from_mm": [0, 0], "to_mm": [1000, 0]}],
           "arcs": [{"center_mm": [0, 0], "radius_mm": 500, "from_deg": 0, "to_deg": 90}]}
    doc.update(extra)
    return field_from_dict(doc, "t.yaml")


def test_distance_to_lines_hand_computed():
    f = small_field()
    pts = np.array([[500, 300], [2000, 0], [-600, -10], [0, -500], [0, 700], [400, 0]], float)
    d = f.distance_to_lines(pts[:, 0], pts[:, 1])
    expect = [
        math.hypot(500, 300) - 500,          # inside the arc's span: |rho - r| = 83.095
        1000.0,                              # beyond the segment's end (1000, 0)
        math.hypot(600, 10),                 # nearest: the segment's start (0, 0)
        500.0,                               # below the origin: segment start; the arc does not go there
        200.0,                               # above the arc's end (0, 500)
        0.0,                                 # on the segment
    ]
    np.testing.assert_allclose(d, expect, rtol=0, atol=1e-9)
    # any shape, broadcast
    assert f.distance_to_lines(np.zeros((2, 3)), 5.0).shape == (2, 3)


def test_full_circle_and_wrapping_arc():
    f = field_from_dict({"field": 1, "length_mm": 100, "width_mm": 100, "line_width_mm": 10,
                         "circles": [{"center_mm": [0, 0], "outer_radius_mm": 1005}],
                         "arcs": [{"center_mm": [5000, 0], "radius_mm": 1000, "from_deg": 270, "to_deg": 450}]},
                        "c.yaml")
    # outer radius 1005, line width 10 -> centre-line radius 1000
    a = np.radians(np.arange(0, 360, 7.0))
    np.testing.assert_allclose(f.distance_to_lines(1000 * np.cos(a), 1000 * np.sin(a)), 0, atol=1e-9)
    # arc 270..450 deg is the right half of its circle: (6000, 0) on it, (4000, 0) not
    d = f.distance_to_lines([6000.0, 4000.0], [0.0, 0.0])
    assert d[0] == pytest.approx(0, abs=1e-9)
    assert d[1] == pytest.approx(math.hypot(1000, 1000), abs=1e-9)   # the arc's ends (5000, +-1000)


def test_msl2023_matches_field_md():
    f = load_field("msl2023")
    h = 62.5
    # touch line: outer edge at y = 7 m, so its centre is 62.5 mm inside
    assert f.distance_to_lines(3000.0, 7000.0) == pytest.approx(h, abs=1e-9)
    assert f.distance_to_lines(3000.0, 7000.0 - h) == pytest.approx(0, abs=1e-9)
    # goal line outer edge at x = 11 m
    assert f.distance_to_lines(11000.0, 5000.0) == pytest.approx(h, abs=1e-9)
    # centre circle diameter 4 m to the outer edge
    c = math.cos(math.radians(40))
    s = math.sin(math.radians(40))
    assert f.distance_to_lines(2000.0 * c, 2000.0 * s) == pytest.approx(h, abs=1e-9)
    # penalty area 2.25 m deep to the outer edges: inner edge of its front line at 11 - 2.25 + 0.125
    x_front = 11000 - 2250 + h
    assert f.distance_to_lines(x_front, 0.0) == pytest.approx(0, abs=1e-9)
    assert len(f.goals) == 2 and {g["direction"] for g in f.goals} == {1, -1}
    assert all(g["width_mm"] == 2400 and g["height_mm"] == 1000 for g in f.goals)
    # marks: centre and two penalty marks, 150 mm across, not lines
    assert f.marks.shape == (3, 3) and np.allclose(f.marks[:, 2], 75)


def test_builtin_fields():
    for name in BUILTIN_FIELDS:
        f = load_field(name)
        assert f.name == name
        pts = f.sample_centre_points(40.0)
        np.testing.assert_allclose(f.distance_to_lines(pts[:, 0], pts[:, 1]), 0, atol=1e-6)
    lab = load_field("lab6x4")
    assert (lab.length_mm, lab.width_mm) == (6000, 4000)
    # NuBot lab: centre circle radius 0.6 m
    assert lab.distance_to_lines(600.0, 0.0 + 1e-9) <= 0.5 * lab.line_width_mm + 1e-9
    assert lab.arcs[0, 2] == pytest.approx(600 - 0.5 * lab.line_width_mm)
    m08 = load_field("msl2008")
    assert (m08.length_mm, m08.width_mm) == (18000, 12000)
    assert m08.arcs[0, 2] == pytest.approx(2000 - 62.5)
    cam = load_field("cambada-lab")
    # a circle of exactly 1 m outer diameter around mid-field
    r = cam.arcs[:, 2]
    assert np.any(np.isclose(r + 0.5 * cam.line_width_mm, 500.0))


def test_sample_centre_points_spacing_and_no_marks():
    f = load_field("msl2008")
    pts = f.sample_centre_points(50.0)
    # no sample at a mark centre that is off every line (penalty marks)
    for cx, cy, _ in f.marks:
        if f.distance_to_lines(cx, cy) > 100:
            assert np.min(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)) > 100
    # total line length / step ~ number of points
    seg_len = np.hypot(f.segments[:, 2] - f.segments[:, 0], f.segments[:, 3] - f.segments[:, 1]).sum()
    arc_len = (f.arcs[:, 2] * (f.arcs[:, 4] - f.arcs[:, 3])).sum()
    # (each open primitive adds its end point and rounds its count up)
    assert 0 <= len(pts) - (seg_len + arc_len) / 50.0 < 2 * (len(f.segments) + len(f.arcs))
    gaps = np.hypot(*np.diff(pts, axis=0).T)
    assert np.sum(gaps > 50.0 + 1e-9) < len(f.segments) + len(f.arcs)  # only between primitives


def test_distance_table_bilinear_and_gradient():
    f = load_field("lab6x4")
    t = f.distance_table(cell_mm=20.0, margin_mm=1000.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-3500, 3500, 4000)
    y = rng.uniform(-2500, 2500, 4000)
    d, gx, gy = t.lookup(x, y)
    exact = f.distance_to_lines(x, y)
    # distance is 1-Lipschitz: bilinear error below a cell diagonal, and small in the median
    assert np.max(np.abs(d - exact)) < 20 * math.sqrt(2)
    assert np.median(np.abs(d - exact)) < 1.0
    # the gradient of a distance field has unit length away from ridges
    far = exact > 60
    gn = np.hypot(gx, gy)[far]
    assert np.median(np.abs(gn - 1)) < 0.02
    # clamped outside the grid: the edge value
    d_out, _, _ = t.lookup(1e7, 0.0)
    d_edge, _, _ = t.lookup(t.x0 + (t.table.shape[1] - 1) * t.cell_mm, 0.0)
    assert d_out == pytest.approx(d_edge)


def test_poses():
    pose = (1000.0, -500.0, math.radians(90))
    X, Y = field_from_robot(pose, 100.0, 0.0)    # 100 mm in front of a robot facing +y
    assert (X, Y) == (pytest.approx(1000.0), pytest.approx(-400.0))
    X, Y = field_from_robot(pose, 0.0, 100.0)    # to its left: -x
    assert (X, Y) == (pytest.approx(900.0), pytest.approx(-500.0))
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(2, 50)) * 3000
    pose = (123.0, 456.0, 2.5)
    np.testing.assert_allclose(robot_from_field(pose, *field_from_robot(pose, x, y)), [x, y], atol=1e-9)


@pytest.mark.parametrize("change, key, words", [
    ({"field": 2}, "field", "format version"),
    ({"colour": "green"}, "colour", "unknown key"),
    ({"line_width_mm": -5}, "line_width_mm", "> 0"),
    ({"length_mm": "22 m"}, "length_mm", "number"),
    ({"segments": [{"from_mm": [0, 0]}]}, "segments[0].to_mm", "missing"),
    ({"segments": [{"from_mm": [0, 0], "to_mm": [1, 2, 3]}]}, "segments[0].to_mm", "2 numbers"),
    ({"circles": [{"center_mm": [0, 0], "radius_mm": 5}]}, "circles[0].radius_mm", "unknown key"),
    ({"arcs": [{"center_mm": [0, 0], "radius_mm": 5, "from_deg": 90, "to_deg": 10}]}, "arcs[0].to_deg", "from_deg"),
    ({"goals": [{"x_mm": 0, "y_mm": 0, "width_mm": 1, "height_mm": 1, "depth_mm": 1, "direction": 0,
                 "post_mm": 1}]}, "goals[0].direction", "+1"),
    ({"marks": "none"}, "marks", "list"),
])
def test_bad_field_files(change, key, words):
    with pytest.raises(FieldError) as ei:
        small_field(**change)
    msg = str(ei.value)
    assert msg.startswith("t.yaml: ") and f": {key}: " in msg and words in msg


def test_field_file_errors_name_the_file(tmp_path):
    p = tmp_path / "f.yaml"
    p.write_text("field: 1\nlength_mm: 10\nwidth_mm: 10\n")
    with pytest.raises(FieldError, match=r"f\.yaml: line_width_mm: missing key"):
        load_field(p)
    p.write_text("field: [1\n")
    with pytest.raises(FieldError, match=r"f\.yaml: <document>: not valid YAML"):
        load_field(p)
    with pytest.raises(FieldError, match="no such file"):
        load_field(tmp_path / "nope.yaml")
    p.write_text("field: 1\nlength_mm: 1000\nwidth_mm: 800\nline_width_mm: 50\n"
                 "rectangles:\n  - {center_mm: [0, 0], outer_size_mm: [1000, 800]}\n")
    f = load_field(p)
    assert f.distance_to_lines(500.0, 0.0) == pytest.approx(25.0)
    assert loads_field(p.read_text()).segments.shape == (4, 4)


def test_covered_is_on_paint():
    """Field.covered (the renderer's paint test) agrees with the exact
    distances: within half a line width of a line, or inside a mark."""
    rng = np.random.default_rng(3)
    for name in BUILTIN_FIELDS:
        f = load_field(name)
        p = f.sample_centre_points(25.0)
        x = np.r_[rng.uniform(-12000, 12000, 20000), p[:, 0] + rng.normal(0, f.line_width_mm, len(p)),
                  f.marks[:, 0] + 10.0]
        y = np.r_[rng.uniform(-8000, 8000, 20000), p[:, 1] + rng.normal(0, f.line_width_mm, len(p)),
                  f.marks[:, 1]]
        expect = (f.distance_to_lines(x, y) <= 0.5 * f.line_width_mm) | (f.distance_to_marks(x, y) <= 0)
        np.testing.assert_array_equal(f.covered(x, y), expect)
        assert expect.sum() > 100


def test_candidate_grid_gives_the_exact_distance():
    """distance_to_lines looks only at a cell's candidate lines: the result
    equals the search over every line, on the grid, off it and at cell
    corners, for the built-in fields."""
    from catamap.synth.field import _distance_kernel

    rng = np.random.default_rng(3)
    for name in ("msl2023", "msl2008", "lab6x4", "cambada-lab"):
        f = load_field(name)
        x = np.r_[rng.uniform(-15000, 15000, 20000), np.arange(-9000, 9001, 250.0)]
        y = np.r_[rng.uniform(-11000, 11000, 20000), np.arange(-9000, 9001, 250.0)[::-1]]
        got = f.distance_to_lines(x, y)
        want = np.empty(x.size)
        _distance_kernel(x, y, np.ascontiguousarray(f.segments, float), np.ascontiguousarray(f.arcs, float), want)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert np.all(np.isinf(f.distance_to_lines(np.array([np.nan, 0.0]), np.array([0.0, np.inf]))))
