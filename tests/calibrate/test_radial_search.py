"""The unknown mirror's global search (catamap.calibrate.radial_search) and
its conic start (catamap.calibrate.rings.conic_start): the radial model's
inverse, the recall that tells a shrunk map from the right one, and a
start that draws a curve unlike the reference mirror's."""

import math

import numpy as np

from catamap.calibrate import radial_search as rs
from catamap.calibrate.rings import conic_start
from catamap.calibrate.start import base_for_frame
from catamap.detect.features import Features
from catamap.detect.lines import LinePixels
from catamap.model import trace
from catamap.synth.field import load_field, robot_from_field


def _cand(scale: float = 1.0, flip: bool = False) -> rs.RadialCandidate:
    # NuBot robot 1's published radial model (bench/nubot_compare.py), at a pose on the lab field
    return rs.RadialCandidate(243.0, 241.0, 2152.0 * scale, 0.005762, (400.0, -300.0, 0.3), 0.0, 0.0, 239.0)


def _lines_of(cand: rs.RadialCandidate, field, flip: bool = False) -> LinePixels:
    """The line pixels the candidate's own model would see: the field's line
    centres every 20 mm, imaged through it."""
    P = field.sample_centre_points(20.0)
    u, v, ok = cand.pixel(*robot_from_field(cand.pose, P[:, 0], P[:, 1]), flip=flip)
    n = int(ok.sum())
    return LinePixels(u[ok], v[ok], np.ones(n), np.ones(n), np.tile([1.0, 0.0], (n, 1)), np.ones(n))


def _coarse(cand: rs.RadialCandidate, field, lines: LinePixels) -> float:
    """coarse_recall with the field's points and the candidate model's mapped pixels, as coarse_search makes them."""
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack(cand.ground(lines.u_px, lines.v_px)))
    return rs.coarse_recall(cand, field.sample_centre_points(rs.COARSE_RECALL_STEP_MM), tree, None)


def test_the_radial_models_pixel_inverts_its_ground():
    for flip in (False, True):
        c = _cand()
        rng = np.random.default_rng(0)
        a, r = rng.uniform(0, 2 * np.pi, 200), rng.uniform(0.12, 0.84, 200) * c.rim_px
        u, v = c.cu + r * np.cos(a), c.cv + r * np.sin(a)
        x, y = c.ground(u, v, flip)
        u2, v2, ok = c.pixel(x, y, flip)
        assert ok.all()
        assert np.max(np.hypot(u2 - u, v2 - v)) < 0.05


def test_the_recall_tells_a_shrunk_map_from_the_right_one():
    """A map shrunk until the pixels lie near some line scores well on
    distance alone (the failure on NuBot's frame); it predicts lines where
    the image shows none, which the recall counts."""
    field = load_field("lab6x4")
    c = _cand()
    lines = _lines_of(c, field)
    from scipy.spatial import cKDTree

    tree = cKDTree(np.c_[lines.u_px, lines.v_px])
    right, n_right = rs.line_recall(c, field, tree, None)
    shrunk = rs.RadialCandidate(c.cu, c.cv, 0.3 * c.a_mm, c.b_per_px, (0.0, 0.0, 0.3), 0.0, 0.0, c.rim_px)
    wrong, n_wrong = rs.line_recall(shrunk, field, tree, None)
    assert right > 0.95 and n_right > 100
    assert wrong < 0.5
    assert _coarse(c, field, lines) > 0.95
    # the coarse recall, on the ground, forgives a coarse pose's error (250 mm here)
    near = rs.RadialCandidate(c.cu, c.cv, c.a_mm, c.b_per_px, (c.pose[0] + 180.0, c.pose[1] - 180.0, c.pose[2]),
                              0.0, 0.0, c.rim_px)
    assert _coarse(near, field, lines) > 0.6
    assert _coarse(shrunk, field, lines) < 0.5


def test_the_conic_start_draws_a_curve_unlike_the_reference_mirrors():
    """NuBot's published curve r = a tan(b rho): the fit from the reference
    mirror alone stalled at 0.76 of it; the screened shapes reach it within
    a few per cent on every radius, with the rim where it is."""
    c = _cand()
    rho = np.linspace(0.1, 0.85, 16) * c.rim_px
    want = c.range_mm(rho)
    # NuBot frame a's rim and lens centre, and the generic start's weak pulls
    feats = Features((482, 464), {"center_px": [250.1, 231.1], "radius_px": 239.1}, {"center_px": [250.3, 236.5]},
                     None)
    base = base_for_frame((482, 464), feats)
    start = conic_start((482, 464), (c.cu, c.cv), c.rim_px, rho, want, base=base, pull=(0.5, 20.0, 150.0),
                        on_axis=True)
    for ang in (0.0, 2.0):
        x, y, st = trace.ground_from_pixel(start, c.cu + rho * math.cos(ang), c.cv + rho * math.sin(ang))
        assert (st == 0).all()
        assert np.max(np.abs(np.hypot(x, y) / want - 1)) < 0.06
    from catamap.maps import analysis
    from catamap.model.geometry import Geometry

    assert abs(analysis.rim_in_image(Geometry(start, exact_lens=True))["radius_px"] - c.rim_px) < 1.0
