"""A small self-contained HTML report: headings, paragraphs, tables and
embedded PNG pictures (base64 data URIs), one file with nothing beside it.

    rep = Report("catamap calibrate")
    rep.section("Features")
    rep.paragraph("The rim was found on 96 % of its visible length.")
    rep.table(["key", "value"], [["mtf", "110.0 mm"]])
    rep.image(rgb_array, "overlay")          # (H, W[, 3]) uint8, or PNG bytes
    rep.write("report.html")                 # atomic (catamap.util.fileio)

Any tool may reuse it; text is HTML-escaped, raw HTML goes through
:meth:`Report.html`.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from catamap.util.fileio import png_bytes, write_text_atomic

_STYLE = """
body{font-family:system-ui,sans-serif;max-width:980px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}
th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:.8em 0}figcaption{font-size:.9em;color:#555}img{max-width:100%;image-rendering:auto}
.bad{color:#a00}.good{color:#070}
"""


def _cell(v) -> tuple[str, bool]:
    if isinstance(v, (float, np.floating)):
        return (f"{v:.4g}" if abs(v) < 1e-3 and v != 0 else f"{v:,.3f}".rstrip("0").rstrip(".")), True
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(v), True
    return html.escape(str(v)), False


class Report:
    """An HTML document built in order; :meth:`to_html` gives the text."""

    def __init__(self, title: str):
        self.title = title
        self.parts: list[str] = [f"<h1>{html.escape(title)}</h1>"]

    def section(self, title: str) -> Report:
        """A heading."""
        self.parts.append(f"<h2>{html.escape(title)}</h2>")
        return self

    def paragraph(self, text: str, cls: str | None = None) -> Report:
        """A paragraph of text (escaped), with an optional CSS class."""
        c = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{c}>{html.escape(text)}</p>")
        return self

    def html(self, raw: str) -> Report:
        """Raw HTML, not escaped (for sections other tools build)."""
        self.parts.append(raw)
        return self

    def table(self, header: list, rows: list) -> Report:
        """A table: ``header`` cells and ``rows`` of cells (numbers right-aligned)."""
        out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>"]
        for row in rows:
            cells = []
            for v in row:
                text, num = _cell(v)
                cells.append(f'<td class="num">{text}</td>' if num else f"<td>{text}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        out.append("</table>")
        self.parts.append("\n".join(out))
        return self

    def image(self, image: np.ndarray | bytes, caption: str = "", width_px: int | None = None) -> Report:
        """Embed a picture: a uint8 (H, W) or (H, W, 3|4) RGB array, or PNG bytes."""
        data = image if isinstance(image, (bytes, bytearray)) else png_bytes(image)
        b64 = base64.b64encode(bytes(data)).decode("ascii")
        w = f' width="{int(width_px)}"' if width_px else ""
        self.parts.append(f'<figure><img alt="{html.escape(caption)}"{w} src="data:image/png;base64,{b64}">'
                          f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        return self

    def to_html(self) -> str:
        """The whole document."""
        body = "\n".join(self.parts)
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head>\n"
                f"<body>\n{body}\n</body></html>\n")

    def write(self, path: str | Path) -> None:
        """Write the document to ``path`` atomically."""
        write_text_atomic(path, self.to_html())
