"""The HTML report: escaped text, numeric cells, embedded pictures that
decode to the same pixels, one atomic file."""

import base64
import re

import cv2
import numpy as np

from catamap.report.html import Report


def test_text_is_escaped_and_numbers_are_right_aligned(tmp_path):
    rep = Report("a <b> & c").section("x < y").paragraph("1 < 2 & 3 > 2")
    rep.table(["key", "value"], [["<script>", 1.5], ["n", 3]])
    text = rep.to_html()
    assert "<script>" not in text and "&lt;script&gt;" in text
    assert "a &lt;b&gt; &amp; c" in text and "1 &lt; 2 &amp; 3 &gt; 2" in text
    assert text.count('class="num"') == 2


def test_pictures_round_trip_and_the_file_is_written_whole(tmp_path):
    img = np.zeros((12, 20, 3), np.uint8)
    img[3:9, 5:15] = (200, 30, 90)
    path = tmp_path / "r.html"
    Report("pictures").image(img, "a block").write(path)
    text = path.read_text()
    data = re.search(r'src="data:image/png;base64,([^"]+)"', text).group(1)
    back = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(back[..., ::-1], img)
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]
