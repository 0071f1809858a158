"""``catamap boards`` as a user runs it: on render-boards' frames against
their truth (REPORT.json's poses checked through the independent tracer),
on given corners, on the shared real set, and its clear errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import scalar_tracer

from catamap.cli import main
from catamap.model import calibration as calib_mod

OCAM = Path(__file__).resolve().parents[3] / "shared" / "data" / "ocamcalib"
needs_ocam = pytest.mark.skipif(not (OCAM / "vmr" / "corners.json").is_file(),
                                reason="../shared/data/ocamcalib is absent")


def run(*args) -> int:
    return main([str(a) for a in args]) or 0


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    d = tmp_path_factory.mktemp("boards")
    assert run("render-boards", "knocked", "--board", "7x11", "--square-mm", 30, "--count", 10,
               "--seed", 3, "-o", d / "set") == 0
    return d


@pytest.fixture(scope="module")
def fitted(renders):
    d = renders
    rc = run("boards", d / "set", "--board", "7x11", "--square-mm", 30, "--base", "reference",
             "-o", d / "optics.yaml", "--json", d / "report.json", "--report", d / "report.html",
             "--truth", d / "set" / "truth.json")
    return rc, json.loads((d / "report.json").read_text())


def test_boards_fit_renders_and_meet_the_truth(fitted, renders):
    rc, doc = fitted
    assert rc == 0
    assert doc["boards_used"] >= 8 and doc["mean_error_px"] < 0.2
    assert doc["validation"]["mean_error_px"] < 1.5 * doc["mean_error_px"]
    assert "rms_px" in doc["opencv_omnidir"]
    for row in doc["truth"]["map"]:
        assert row["error_over_resolution"] < 0.6, row
    assert (renders / "report.html").read_text().count("<img") >= doc["boards_used"]
    assert {"name", "value", "sigma", "held", "truth"} <= set(doc["parameters"][0])


def _reflected_ray(p, u, v):
    d = scalar_tracer.lens_ray(p, u, v)
    hit = scalar_tracer.mirror_hit(p, d)
    n = scalar_tracer.normal_at(p, hit)
    k = 2 * sum(a * b for a, b in zip(d, n))
    return np.array(hit), np.array([a - k * b for a, b in zip(d, n)])


def test_report_poses_reproject_through_the_independent_tracer(fitted, renders):
    """REPORT.json's contract: the reprojected pixel of each corner, traced by
    a tracer written from MODEL.md alone, passes through R [X, Y, 0] + t."""
    _, doc = fitted
    p = scalar_tracer.params_from_calib(calib_mod.load(renders / "optics.yaml"))
    worst = 0.0
    for im in doc["images"]:
        if im["R"] is None:
            continue
        R, t = np.array(im["R"]), np.array(im["t_mm"])
        for (u, v), (X, Y) in list(zip(im["reprojected_px"], im["board_mm"]))[::9]:
            hit, r = _reflected_ray(p, u, v)
            q = R @ np.array([X, Y, 0.0]) + t - hit
            worst = max(worst, float(np.linalg.norm(q - (q @ r) / (r @ r) * r)))
    assert worst < 0.05     # mm: the report's 4-decimal pixels at ~0.3 mm/px on the boards


def test_given_corners_fit_to_their_rounding(renders, tmp_path):
    rc = run("boards", "--corners", renders / "set" / "corners.json", "--base", "reference",
             "-o", tmp_path / "o.yaml", "--json", tmp_path / "r.json")
    doc = json.loads((tmp_path / "r.json").read_text())
    assert rc == 0 and doc["mean_error_px"] < 0.01 and doc["boards_used"] == 10


def _corners_moved_off(renders, tmp_path) -> tuple[Path, dict]:
    """The renders' corners.json with one board's corners all 1 px to the
    right and twelve corners of another moved into their squares' middles
    (as a toolbox's grid can be); image paths absolute, the json elsewhere."""
    doc = json.loads((renders / "set" / "corners.json").read_text())
    names = sorted(n for n, e in doc["images"].items() if e.get("corners_px") is not None)
    doc["images"] = {str((renders / "set" / n).resolve()): e for n, e in doc["images"].items()}
    a, b = (doc["images"][str((renders / "set" / n).resolve())] for n in names[:2])
    a["corners_px"] = [[u + 1.0, v] for u, v in a["corners_px"]]
    cols, rows = doc["board"]["inner_corners"]
    g = np.array(b["corners_px"]).reshape(rows, cols, 2)
    for i, j in [(r, c) for r in (1, 3, 5, 7) for c in (1, 3, 5)]:
        g[i, j] = 0.25 * (g[i, j] + g[i + 1, j] + g[i, j + 1] + g[i + 1, j + 1])
    b["corners_px"] = g.reshape(-1, 2).tolist()
    path = tmp_path / "moved.json"
    path.write_text(json.dumps(doc))
    return path, json.loads((renders / "set" / "corners.json").read_text())


def test_given_corners_off_the_junctions_are_named_and_refined_on_request(renders, tmp_path, capsys):
    path, original = _corners_moved_off(renders, tmp_path)
    names = sorted(n for n, e in original["images"].items() if e.get("corners_px") is not None)
    rc = run("boards", "--corners", path, "--base", "reference", "-o", tmp_path / "o.yaml",
             "--json", tmp_path / "r.json")
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "r.json").read_text())
    rows = {Path(r["file"]).name: r for r in doc["given_corners"]["images"]}
    assert rc in (0, 3) and not doc["given_corners"]["refined"]
    assert rows[names[1]]["off_junction"] == 12 and rows[names[0]]["off_junction"] == 0
    assert 0.8 < rows[names[0]]["median_offset_px"] < 1.2
    assert f"{names[1]} 12 of 77" in out and f"{names[0]} 1." in out and "--refine-corners" in out

    rc = run("boards", "--corners", path, "--base", "reference", "--refine-corners", "-o", tmp_path / "o2.yaml",
             "--json", tmp_path / "r2.json")
    doc = json.loads((tmp_path / "r2.json").read_text())
    assert rc == 0 and doc["given_corners"]["refined"] and doc["mean_error_px"] < 0.1
    images = {Path(e["file"]).name: e for e in doc["images"]}
    assert len(images[names[1]]["corners_px"]) == 77 - 12
    # the shifted board's corners back on their junctions (the truth's, to its rounding and the saddle fit)
    moved_back = np.array(images[names[0]]["corners_px"])
    truth = np.array(original["images"][names[0]]["corners_px"])
    assert np.median(np.linalg.norm(moved_back - truth, axis=1)) < 0.2


def test_refine_corners_needs_given_corners(renders, tmp_path, capsys):
    rc = run("boards", renders / "set", "--board", "7x11", "--square-mm", 30, "--refine-corners",
             "-o", tmp_path / "o.yaml")
    assert rc == 2 and "--refine-corners" in capsys.readouterr().err
    assert not (tmp_path / "o.yaml").exists()


def test_a_folder_without_boards_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "frames").mkdir()
    for k in range(3):
        cv2.imwrite(str(tmp_path / "frames" / f"f{k}.png"), np.full((480, 640), 90 + k, np.uint8))
    rc = run("boards", tmp_path / "frames", "--board", "7x11", "--square-mm", 30, "-o", tmp_path / "o.yaml")
    err = capsys.readouterr().err
    assert rc == 2 and "found in 0 of 3 images" in err and "Traceback" not in err
    assert not (tmp_path / "o.yaml").exists()


def test_a_wrong_board_size_says_what_was_seen(renders, tmp_path, capsys):
    rc = run("boards", renders / "set", "--board", "8x12", "--square-mm", 30, "-o", tmp_path / "o.yaml")
    err = capsys.readouterr().err
    assert rc == 2 and "8x12" in err and "7x11" in err
    assert not (tmp_path / "o.yaml").exists()


def test_an_output_over_an_input_is_refused(renders, capsys):
    corners = renders / "set" / "corners.json"
    before = corners.read_bytes()
    rc = run("boards", "--corners", corners, "-o", corners)
    assert rc == 2 and "input" in capsys.readouterr().err
    assert corners.read_bytes() == before


@needs_ocam
def test_the_vmr_set_beats_its_anchors(tmp_path):
    rc = run("boards", "--corners", OCAM / "vmr" / "corners.json", "-o", tmp_path / "o.yaml",
             "--json", tmp_path / "r.json")
    doc = json.loads((tmp_path / "r.json").read_text())
    assert rc == 0
    assert doc["mean_error_px"] <= 0.336                               # OCamCalib with sub-pixel corners
    assert doc["mean_error_px"] < doc["opencv_omnidir"]["mean_error_px"]
    assert doc["validation"]["mean_error_px"] <= 1.5 * doc["mean_error_px"]
    assert math.isfinite(doc["rms_px"]) and doc["images_given"] == 10


@needs_ocam
def test_the_mei_set_with_its_corners_refined_beats_its_anchor(tmp_path):
    """Three of the toolbox's Mei grids lie off the image's junctions
    (docs/decisions.md); refined, the set meets OpenCV omnidir's 0.384 px."""
    rc = run("boards", "--corners", OCAM / "mei" / "corners.json", "--refine-corners", "-o", tmp_path / "o.yaml",
             "--json", tmp_path / "r.json")
    doc = json.loads((tmp_path / "r.json").read_text())
    off = {Path(r["file"]).name: r["off_junction"] for r in doc["given_corners"]["images"]}
    assert rc == 0 and off["imgMei_004.jpg"] > 0 and off["imgMei_008.jpg"] > 0 and off["imgMei_001.jpg"] == 0
    assert doc["mean_error_px"] <= 0.384
    assert doc["mean_error_px"] < doc["opencv_omnidir"]["mean_error_px"]
    assert doc["validation"]["mean_error_px"] <= 1.5 * doc["mean_error_px"]


def test_a_known_mirror_needs_its_base(renders, tmp_path, capsys):
    rc = run("boards", renders / "set", "--board", "7x11", "--square-mm", 30, "--mirror", "known",
             "-o", tmp_path / "o.yaml")
    assert rc == 2 and "--base" in capsys.readouterr().err
    assert not (tmp_path / "o.yaml").exists()
