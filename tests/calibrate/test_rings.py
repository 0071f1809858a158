"""Ring mats seen by a robot whose mirror is unknown (catamap.ringmat):
a rendered mat with its truth, and the real cnc-msl carpet frame."""

import numpy as np
import pytest
from conftest import SHARED_DATA

from catamap.calibrate import rings as ringmat
from catamap.cli import main
from catamap.model import trace
from catamap.synth.field import field_from_robot

RADII = [1000, 1500, 2000, 2500, 3000, 4000, 5000]
MAT = "field: 1\nname: ring-mat\nlength_mm: 12000\nwidth_mm: 12000\nline_width_mm: 125\nborder_mm: 500\ncircles:\n" + \
    "".join(f"  - {{center_mm: [0, 0], outer_radius_mm: {r + 62.5}}}\n" for r in RADII)


@pytest.fixture(scope="module")
def rendered_mat(tmp_path_factory):
    from catamap.detect.features import find_features
    from catamap.model.presets import knocked_preset
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    d = tmp_path_factory.mktemp("mat")
    (d / "mat.yaml").write_text(MAT)
    scene = load_scene("knocked").replace(field=str(d / "mat.yaml"), **{"pose.x_mm": 80.0, "pose.y_mm": -40.0})
    img, truth = render.render(knocked_preset(), scene)
    res = ringmat.calibrate_ring_mat(img, RADII, find_features(img, None))
    return d, img, truth, res


def test_unknown_mirror_from_a_rendered_mat_gets_the_ranges(rendered_mat):
    """No calibration given: the rings' image radii start a conic set-up,
    the fit refines it.  Rings say nothing about azimuth (the sensor spin is
    the body's job), so the check is the distance from the rings' centre,
    against the truth."""
    _, _, truth, res = rendered_mat
    assert res.ring_px.size == len(RADII) and np.all(np.diff(res.ring_px) > 0)
    assert res.fit.cost_px["median_px"] < 0.3
    assert res.calib.mirror.profile == "conic"
    vv, uu = np.nonzero(truth["status"] == 0)
    x, y, st = trace.ground_from_pixel(res.calib, uu.astype(float), vv.astype(float))
    Xe, Ye = field_from_robot(res.fit.poses[0], x, y)
    Xt, Yt = field_from_robot(truth["pose"], truth["x_mm"][vv, uu], truth["y_mm"][vv, uu])
    r_true = np.hypot(truth["x_mm"][vv, uu], truth["y_mm"][vv, uu])
    err = np.abs(np.hypot(Xe, Ye) - np.hypot(Xt, Yt))
    for R, res_mm in ((1000, 12.2), (2000, 28.5), (3000, 53.0)):
        s = (st == 0) & (np.abs(r_true - R) < 0.1 * R)
        assert np.median(err[s]) < 0.5 * res_mm, (R, np.median(err[s]))


def test_leave_one_ring_out_on_the_rendered_mat(rendered_mat):
    """Each ring, fitted without it, lands within a pixel's resolution; the
    radial-only model does worse on most."""
    _, _, _, res = rendered_mat
    rows = ringmat.leave_one_ring_out(res)
    assert len(rows) == len(RADII)
    for r in rows:
        assert r["full_median_mm"] < r["resolution_mm_per_px"], r
    assert sum(r["full_median_mm"] < r["radial_median_mm"] for r in rows) >= len(rows) - 1


def test_rings_command_unknown_mirror(rendered_mat, capsys):
    from catamap.model import calibration as calib_mod
    from catamap.util.fileio import write_png

    d, img, _, _ = rendered_mat
    write_png(d / "mat.png", img)
    out = d / "rings.yaml"
    assert main(["rings", str(d / "mat.png"), "--unknown-mirror", "--radii-mm", ",".join(map(str, RADII)),
                 "-o", str(out)]) == 0
    assert "from the rings' centre" in capsys.readouterr().out
    assert calib_mod.load(out).mirror.profile == "conic"
    # a calibration and --unknown-mirror together is a usage error; nothing written
    out2 = d / "never.yaml"
    assert main(["rings", str(d / "mat.png"), str(out), "--unknown-mirror", "-o", str(out2)]) != 0
    assert not out2.exists()


REAL = SHARED_DATA / "real" / "cnc-carpet-rings.png"


@pytest.mark.skipif(not REAL.exists(), reason=f"real image not found: {REAL}")
def test_real_carpet_mat_unknown_mirror():
    """The cnc-msl carpet frame (marks at 1 to 7 m): nine rings found in
    order, a conic set-up fitted, and each ring from 1 to 6 m, left out of
    the fit, predicted within its resolution and better than by the
    radial-only model."""
    from catamap.detect.features import find_features
    from catamap.util.fileio import read_image

    img = read_image(REAL)
    radii = [1000, 1500, 2000, 2500, 3000, 4000, 5000, 6000, 7000]
    res = ringmat.calibrate_ring_mat(img, radii, find_features(img, None))
    assert res.ring_px.size == 9 and np.all(np.diff(res.ring_px) > 0)
    assert res.fit.cost_px["median_px"] < 0.4
    rows = ringmat.leave_one_ring_out(res)
    assert [r["ring_mm"] for r in rows][:8] == radii[:8]
    for r in rows:
        assert r["full_median_mm"] < r["resolution_mm_per_px"], r
        assert r["full_median_mm"] < r["radial_median_mm"], r
        if r["ring_mm"] > 1000:   # the innermost ring is extrapolated: 7.2 mm against 7.7 measured
            assert r["full_median_mm"] < 0.5 * r["resolution_mm_per_px"], r
