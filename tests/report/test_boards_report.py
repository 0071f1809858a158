"""The HTML report of ``catamap boards`` from a synthetic REPORT.json dict:
the page parses, holds the figures and tables, one picture per frame given
(plus the two charts), and neither a board-less image, missing frames nor a
failed OpenCV run break it."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser

import cv2
import numpy as np
import pytest

from catamap.report.boards import (
    DETECTED_RGB,
    boards_report_html,
    corner_errors,
    errors_per_image_png,
    image_picture,
    write_boards_report,
)

W, H = 320, 240
CENTRE = (160.0, 120.0)


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.open: list[str] = []
        self.count: dict[str, int] = {}
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.count[tag] = self.count.get(tag, 0) + 1
        if tag not in ("img", "meta", "br"):
            self.open.append(tag)

    def handle_endtag(self, tag):
        assert self.open and self.open[-1] == tag, f"</{tag}> closes <{self.open[-1] if self.open else None}>"
        self.open.pop()

    def handle_data(self, data):
        self.text.append(data)


def _parse(text: str) -> _Tags:
    p = _Tags()
    p.feed(text)
    p.close()
    assert p.open == [], f"unclosed tags {p.open}"
    return p


def _entry(k: int, rng: np.random.Generator) -> dict:
    """A 4 x 3 grid of corners around a point on a ring about CENTRE, with
    reprojections off by a known amount (0.1 * (k + 1) px along u)."""
    az = 2 * np.pi * k / 3
    c = np.array(CENTRE) + 70 * np.array([np.cos(az), np.sin(az)])
    i, j = np.meshgrid(np.arange(4), np.arange(3), indexing="ij")
    det = c + 8.0 * np.c_[i.ravel() - 1.5, j.ravel() - 1.0] + rng.normal(0, 0.2, (12, 2))
    rep = det + [0.1 * (k + 1), 0.0]
    return {"file": f"frame{k}.png", "corners_px": det.tolist(),
            "board_mm": (30.0 * np.c_[i.ravel(), j.ravel()]).tolist(), "R": np.eye(3).tolist(),
            "t_mm": [0.0, 0.0, 500.0], "mean_error_px": 0.1 * (k + 1), "reprojected_px": rep.tolist(),
            "reason": "board found"}


def _report() -> dict:
    rng = np.random.default_rng(1)
    images = [_entry(k, rng) for k in range(3)]
    images.append({"file": "empty.png", "corners_px": None, "board_mm": [], "R": None, "t_mm": None,
                   "mean_error_px": None, "reprojected_px": None, "reason": "no board: no saddle grid found"})
    return {"mean_error_px": 0.2, "rms_px": 0.2346, "median_error_px": 0.2, "images": images,
            "validation": {"mean_error_px": 0.2567, "per_image_mean_px": [0.12, 0.25, 0.4, None]},
            "opencv_omnidir": {"rms_px": 0.3456, "mean_error_px": 0.3012},
            "parameters": [
                {"name": "camera.focal_mm", "value": 4.6123, "sigma": 0.0021, "unit": "mm", "held": False,
                 "truth": 4.61},
                {"name": "mirror.rim_radius_mm", "value": 40.0, "sigma": None, "unit": "mm", "held": True}],
            "image_size": [W, H], "centre_px": list(CENTRE),
            "anchors": [{"name": "Urban's bundle adjustment", "mean_error_px": 0.304}]}


def _frames() -> dict[str, np.ndarray]:
    grey = np.full((H, W), 90, np.uint8)
    cv2.circle(grey, (160, 120), 110, 200, -1)
    colour = np.dstack([grey, grey // 2, grey // 3])
    return {"frame0.png": grey, "frame1.png": colour, "empty.png": grey}  # frame2 not given


def _pngs(text: str) -> list[np.ndarray]:
    return [cv2.imdecode(np.frombuffer(base64.b64decode(m), np.uint8), cv2.IMREAD_COLOR)
            for m in re.findall(r'src="data:image/png;base64,([^"]+)"', text)]


def test_the_page_parses_and_holds_the_figures(tmp_path):
    path = tmp_path / "boards.html"
    write_boards_report(path, _report(), _frames())
    text = path.read_text()
    tags = _parse(text)
    words = " ".join(tags.text)
    assert tags.count["table"] == 3  # summary, per image, parameters
    for figure in ("0.2", "0.235", "0.257", "0.346", "0.301", "0.304", "Urban's bundle adjustment",
                   "4.612", "0.0021", "held", "no board: no saddle grid found"):
        assert figure in words, figure
    assert tags.count["img"] == 2 + 3  # the two charts, then one per frame given (frame2.png was not)
    pictures = _pngs(text)
    assert len(pictures) == 5 and all(p is not None and p.size for p in pictures)
    assert [p.name for p in tmp_path.iterdir()] == ["boards.html"]


def test_without_frames_only_the_charts_and_a_failed_opencv_run_is_said():
    rep = _report()
    rep["opencv_omnidir"] = {"error": "OpenCV omnidir: no image of the 3 given could be initialised"}
    text = boards_report_html(rep, None)
    tags = _parse(text)
    assert tags.count["img"] == 2
    assert "could be initialised" in " ".join(tags.text)


def test_a_report_with_no_board_at_all_still_writes():
    rep = _report()
    rep["images"] = [rep["images"][-1]]
    rep["validation"] = {"mean_error_px": None, "per_image_mean_px": []}
    rep["mean_error_px"] = rep["rms_px"] = rep["median_error_px"] = None
    text = boards_report_html(rep, _frames())
    assert _parse(text).count["img"] == 2 + 1


def test_corner_errors_are_the_distances_and_radii_from_the_centre():
    rep = _report()
    idx, rad, err = corner_errors(rep)
    assert len(err) == 36 and set(idx) == {0, 1, 2}
    for k in range(3):
        assert err[idx == k] == pytest.approx(0.1 * (k + 1))
    det = np.concatenate([np.asarray(e["corners_px"]) for e in rep["images"][:3]])
    assert rad == pytest.approx(np.hypot(det[:, 0] - CENTRE[0], det[:, 1] - CENTRE[1]))


def test_the_enlarged_board_marks_each_detected_corner():
    e = _report()["images"][0]
    pic = image_picture(e, _frames()["frame0.png"])
    assert pic.shape[0] == 300 and pic.shape[1] > 400  # the frame, then the enlarged board beside it
    right = pic[:, 406:].astype(int)  # the enlarged board (the 400 px frame and a 6 px gap before it)
    r, g, b = right[..., 0], right[..., 1], right[..., 2]
    green = ((g > r + 60) & (g > b + 60)).astype(np.uint8)  # the detected corners' circles, on a grey frame
    n, _ = cv2.connectedComponents(cv2.dilate(green, np.ones((7, 7), np.uint8)))  # the crosses cut the circles
    assert n - 1 == 12  # one circle per corner (label 0 is the background)
    assert DETECTED_RGB[1] > DETECTED_RGB[0] + 60 and DETECTED_RGB[1] > DETECTED_RGB[2] + 60
    assert image_picture(_report()["images"][-1], _frames()["empty.png"]).shape == (300, 400, 3)


def test_opencv_per_image_errors_join_the_bars_when_given():
    rep = _report()

    def grey_bar_pixels(img):  # CV_RGB blended at 35 % over white: (208, 208, 208)
        return int(np.all(np.abs(img.astype(int) - 208) <= 2, axis=2).sum())

    without = grey_bar_pixels(errors_per_image_png(rep))
    rep["opencv_omnidir"]["per_image_mean_px"] = [0.3, 0.3, 0.3]  # the three images with a board
    assert grey_bar_pixels(errors_per_image_png(rep)) > without + 1000
