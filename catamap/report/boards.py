"""The HTML report of ``catamap boards``: one self-contained page (pictures
embedded) read from the REPORT.json dict that the boards fit writes.

It shows the summary beside OpenCV's omnidir and the published anchors,
each image with its detected and reprojected corners, the error per image
(fit and leave-one-out), the error per corner against its distance from
where the mirror axis images, and the parameters with their uncertainties
and which of them the data held at their prior.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from catamap.report.html import Report
from catamap.report.plot import plot_png
from catamap.util.fileio import write_text_atomic

DETECTED_RGB = (30, 190, 60)     # detected corners: circles
REPROJECTED_RGB = (230, 30, 30)  # reprojected corners: crosses
RESIDUAL_RGB = (250, 200, 0)     # residual vectors, magnified
FIT_RGB, LOO_RGB, CV_RGB = (40, 90, 200), (240, 140, 30), (120, 120, 120)
THUMB_H = 300                    # px, the height of each image's picture
RESIDUAL_GAIN = 20.0             # px drawn per px of residual in the enlarged crop
RADIUS_BIN_PX = 20.0             # bin width of the median line in the radius plot


def _points(v) -> np.ndarray | None:
    """(N, 2) float array from a JSON list, or None for null / empty."""
    if v is None:
        return None
    a = np.asarray(v, float).reshape(-1, 2)
    return a if len(a) else None


def _fmt(v, digits: int = 4) -> str:
    """A number as text with ``digits`` significant digits; '-' for None or NaN."""
    if v is None or isinstance(v, bool):
        return "-" if v is None else str(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{f:.{digits}g}" if math.isfinite(f) else "-"


def _num(v) -> float | str:
    """An error for a table cell: a float (right-aligned, 3 decimals by Report) or '-'."""
    if v is None or isinstance(v, bool) or not math.isfinite(float(v)):
        return "-"
    return float(v)


def _rgb(image: np.ndarray) -> np.ndarray:
    """uint8 RGB (H, W, 3) from a grey, RGB or RGBA array of any numeric type."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        a = np.clip(np.nan_to_num(a.astype(float)), 0, 255).astype(np.uint8)
    if a.ndim == 2:
        return np.repeat(a[:, :, None], 3, axis=2)
    return np.ascontiguousarray(a[:, :, :3])


def _sub(p) -> tuple[int, int]:
    """A point for OpenCV's drawing with 4 fractional bits (shift=4)."""
    return int(round(p[0] * 16)), int(round(p[1] * 16))


def _crop_box(pts: np.ndarray, W: int, H: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) px: the corners' bounding box, padded, inside the image."""
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.15 * (hi - lo).max() + 10
    x0, y0 = max(0, int(lo[0] - pad)), max(0, int(lo[1] - pad))
    x1, y1 = min(W, int(math.ceil(hi[0] + pad)) + 1), min(H, int(math.ceil(hi[1] + pad)) + 1)
    return (x0, y0, max(x1, x0 + 1), max(y1, y0 + 1))


def _draw_crop(rgb: np.ndarray, det: np.ndarray, rep: np.ndarray | None) -> np.ndarray:
    """The board's region enlarged, detected corners as circles, reprojected
    as crosses and the residual vectors magnified RESIDUAL_GAIN times."""
    H, W = rgb.shape[:2]
    x0, y0, x1, y1 = _crop_box(det if rep is None else np.r_[det, rep[np.all(np.isfinite(rep), 1)]], W, H)
    m = min(THUMB_H / (y1 - y0), 1.6 * THUMB_H / (x1 - x0))
    crop = cv2.resize(rgb[y0:y1, x0:x1], (max(1, round((x1 - x0) * m)), max(1, round((y1 - y0) * m))),
                      interpolation=cv2.INTER_CUBIC if m > 1 else cv2.INTER_AREA)

    def to_crop(p):  # pixel centres: source i maps to (i + 0.5) m - 0.5
        return (np.asarray(p) - (x0, y0) + 0.5) * m - 0.5

    for k, d in enumerate(det):
        a = to_crop(d)
        cv2.circle(crop, _sub(a), 5 * 16, DETECTED_RGB, 1, cv2.LINE_AA, shift=4)
        if rep is not None and np.all(np.isfinite(rep[k])):
            b = to_crop(rep[k])
            cv2.line(crop, _sub(a), _sub(a + RESIDUAL_GAIN * (rep[k] - d)), RESIDUAL_RGB, 1, cv2.LINE_AA, shift=4)
            for dx, dy in ((4, 4), (4, -4)):
                cv2.line(crop, _sub(b - (dx, dy)), _sub(b + (dx, dy)), REPROJECTED_RGB, 1, cv2.LINE_AA, shift=4)
    return crop


def image_picture(entry: dict, image: np.ndarray) -> np.ndarray:
    """One image of the report: the whole frame (the board's corners and box
    marked) and, when it has a board, its region enlarged with the detected
    and reprojected corners; RGB uint8 (THUMB_H, W, 3).

    Parameters
    ----------
    entry : dict
        One of REPORT.json's ``images`` (``corners_px``, ``reprojected_px``: (N, 2) px or null).
    image : np.ndarray
        The frame, grey (H, W) or RGB (H, W, 3).
    """
    rgb = _rgb(image)
    H, W = rgb.shape[:2]
    s = THUMB_H / H
    whole = cv2.resize(rgb, (max(1, round(W * s)), THUMB_H), interpolation=cv2.INTER_AREA)
    det, rep = _points(entry.get("corners_px")), _points(entry.get("reprojected_px"))
    if det is None:
        return whole
    if rep is not None and len(rep) != len(det):
        rep = None
    x0, y0, x1, y1 = _crop_box(det, W, H)
    cv2.rectangle(whole, _sub((x0 * s, y0 * s)), _sub((x1 * s, y1 * s)), RESIDUAL_RGB, 1, cv2.LINE_AA, shift=4)
    for d in det:
        cv2.circle(whole, _sub((d + 0.5) * s - 0.5), 16, DETECTED_RGB, -1, cv2.LINE_AA, shift=4)
    crop = _draw_crop(rgb, det, rep)
    gap = np.full((THUMB_H, 6, 3), 255, np.uint8)
    return np.hstack([whole, gap, crop])


def corner_errors(report: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per corner of every fitted image: (image index (M,), radius from
    ``centre_px`` (M,) px, |reprojected - detected| (M,) px)."""
    c = np.asarray(report.get("centre_px") or (np.asarray(report.get("image_size", (0, 0)), float) - 1) / 2, float)
    idx, rad, err = [], [], []
    for i, e in enumerate(report.get("images", [])):
        det, rep = _points(e.get("corners_px")), _points(e.get("reprojected_px"))
        if det is None or rep is None or len(rep) != len(det):
            continue
        d = np.linalg.norm(rep - det, axis=1)
        ok = np.isfinite(d)
        idx.append(np.full(int(ok.sum()), i))
        rad.append(np.linalg.norm(det[ok] - c, axis=1))
        err.append(d[ok])
    if not idx:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    return np.concatenate(idx), np.concatenate(rad), np.concatenate(err)


def _along_images(report: dict, vals: list | None) -> list:
    """Per-image values set against ``images`` (None where absent): ``vals``
    follows ``images``, or only the images with a board."""
    images = report.get("images", [])
    vals = list(vals or [])
    if len(vals) == len(images):
        return vals
    with_board = [i for i, e in enumerate(images) if _points(e.get("corners_px")) is not None]
    out: list = [None] * len(images)
    if len(vals) == len(with_board):
        for i, v in zip(with_board, vals):
            out[i] = v
    return out


def _loo_per_image(report: dict) -> list:
    """Leave-one-out mean error per entry of ``images`` (None where absent)."""
    return _along_images(report, (report.get("validation") or {}).get("per_image_mean_px"))


def _bar(x: float, value, half: float, col: tuple, label: str) -> tuple:
    """A bar of plot_png's bands: (x, y_lo, y_hi, colour, label)."""
    return (np.array([x - half, x + half]), np.zeros(2), np.full(2, float(value)), col, label)


def errors_per_image_png(report: dict) -> np.ndarray:
    """Bar chart of the mean error per image (fit, leave-one-out and OpenCV
    omnidir's when REPORT.json has them), image numbers 1..n; the overall
    mean as a line; RGB uint8 (420, 720, 3)."""
    images = report.get("images", [])
    columns = [([e.get("mean_error_px") for e in images], FIT_RGB, "fit"),
               (_loo_per_image(report), LOO_RGB, "leave-one-out")]
    cv = _along_images(report, (report.get("opencv_omnidir") or {}).get("per_image_mean_px"))
    if any(v is not None for v in cv):
        columns.append((cv, CV_RGB, "OpenCV omnidir"))
    half = 0.4 / len(columns)
    bands, top = [], 0.0
    for c, (vals, col, lab) in enumerate(columns):
        dx = (2 * c + 1 - len(columns)) * half
        for i, v in enumerate(vals):
            if v is None or not math.isfinite(float(v)):
                continue
            bands.append(_bar(i + 1 + dx, v, 0.9 * half, col, "" if any(b[4] == lab for b in bands) else lab))
            top = max(top, float(v))
    n = len(images)
    series = []
    if report.get("mean_error_px") is not None:
        m = float(report["mean_error_px"])
        series.append((np.array([0.5, n + 0.5]), np.full(2, m), (20, 20, 20), f"mean over all corners {m:.3f} px"))
        top = max(top, m)
    if not bands and not series:
        series.append((np.array([0.5, n + 0.5]), np.zeros(2), (255, 255, 255), ""))
    return plot_png(series, "image number", "mean (px)", "reprojection error per image",
                    xlim=(0.5, n + 0.5), ylim=(0.0, 1.15 * top or 1.0), bands=bands)


def errors_by_radius_png(report: dict, size: tuple[int, int] = (720, 420)) -> np.ndarray:
    """Scatter of every corner's error against its image radius from
    ``centre_px``, with the median per RADIUS_BIN_PX bin; RGB uint8 (H, W, 3)."""
    _, rad, err = corner_errors(report)
    if not len(err):
        return plot_png([(np.array([0.0, 1.0]), np.zeros(2), (255, 255, 255), "")], "image radius (px)",
                        "error (px)", "no fitted corners", xlim=(0, 1), ylim=(0, 1), size=size)
    xlim, ylim = (0.0, 1.05 * float(rad.max()) + 1.0), (0.0, 1.08 * float(err.max()) + 1e-3)
    # markers as tiny closed diamonds, sized in data units from the plot's scale
    dx, dy = 3.0 * (xlim[1] - xlim[0]) / size[0], 3.0 * (ylim[1] - ylim[0]) / size[1]
    series = []
    for k, (r, e) in enumerate(zip(rad, err)):
        series.append((np.array([r - dx, r, r + dx, r, r - dx]), np.array([e, e + dy, e, e - dy, e]),
                       (110, 150, 220), "corner" if k == 0 else ""))
    edges = np.arange(0.0, float(rad.max()) + RADIUS_BIN_PX, RADIUS_BIN_PX)
    b = np.digitize(rad, edges)
    mids = [(edges[j - 1] + RADIUS_BIN_PX / 2, float(np.median(err[b == j]))) for j in np.unique(b)]
    if len(mids) > 1:
        series.append((np.array([m[0] for m in mids]), np.array([m[1] for m in mids]), (200, 30, 30),
                       f"median in {RADIUS_BIN_PX:g} px bins"))
    return plot_png(series, "image radius from the mirror axis' image (px)", "error (px)",
                    "reprojection error per corner against its image radius", xlim=xlim, ylim=ylim, size=size)


def _summary_rows(report: dict) -> list[list]:
    """Rows of the summary table: ours, leave-one-out, OpenCV omnidir, anchors."""
    rows = [["catamap (physical model), fit", _num(report.get("mean_error_px")), _num(report.get("rms_px")),
             _num(report.get("median_error_px")), ""]]
    val = report.get("validation") or {}
    rows.append(["catamap, leave-one-out", _num(val.get("mean_error_px")), "-", "-",
                 "each image left out of the fit, then only its board's pose fitted"])
    cv = report.get("opencv_omnidir") or {}
    if "error" in cv:
        rows.append(["OpenCV omnidir (Mei's central model)", "-", "-", "-", f"failed: {cv['error']}"])
    elif cv:
        note = "same corners"
        used = cv.get("per_image_used")
        if used is not None and not all(used):
            note += f"; {len(used) - sum(bool(u) for u in used)} image(s) dropped by OpenCV's initialisation"
        rows.append(["OpenCV omnidir (Mei's central model)", _num(cv.get("mean_error_px")), _num(cv.get("rms_px")),
                     "-", note])
    for a in report.get("anchors") or []:
        rows.append([str(a.get("name", "")), _num(a.get("mean_error_px")), _num(a.get("rms_px")), "-",
                     "published"])
    return rows


def _image_rows(report: dict) -> list[list]:
    """Rows of the per-image table."""
    loo = _loo_per_image(report)
    rows = []
    for i, e in enumerate(report.get("images", [])):
        det = _points(e.get("corners_px"))
        rows.append([i + 1, str(e.get("file", "")), 0 if det is None else len(det),
                     _num(e.get("mean_error_px")), _num(loo[i]), str(e.get("reason", ""))])
    return rows


def _parameter_rows(report: dict) -> tuple[list[str], list[list]]:
    """(header, rows) of the parameters table; truth columns when any parameter has a truth."""
    params = report.get("parameters") or []
    truth = any(p.get("truth") is not None for p in params)
    header = ["parameter", "value", "1 sigma", "unit", "held at its prior"] + (
        ["truth", "(value - truth) / sigma"] if truth else [])
    rows = []
    for p in params:
        v, s = p.get("value"), p.get("sigma")
        row = [str(p.get("name", "")), _fmt(v, 6), _fmt(s, 3), str(p.get("unit", "")),
               "held" if p.get("held") else "fitted"]
        if truth:
            t = p.get("truth")
            z = (float(v) - float(t)) / float(s) if (t is not None and v is not None and s) else None
            row += [_fmt(t, 6), _fmt(z, 3)]
        rows.append(row)
    return header, rows


def _find_image(images: dict | None, file: str) -> np.ndarray | None:
    """The picture for ``file`` in ``images`` (by the name as given, or its base name)."""
    if not images or not file:
        return None
    if file in images:
        return images[file]
    return images.get(Path(file).name)


def boards_report_html(report: dict, images: dict[str, np.ndarray] | None = None,
                       title: str = "catamap boards") -> str:
    """The report's HTML text (see :func:`write_boards_report`)."""
    rep = Report(title)
    entries = report.get("images", [])
    with_board = [e for e in entries if _points(e.get("corners_px")) is not None]
    n_corners = sum(len(_points(e["corners_px"])) for e in with_board)
    W, H = (report.get("image_size") or [0, 0])[:2]
    rep.paragraph(f"{len(with_board)} of {len(entries)} images with a board, {n_corners} corners; images "
                  f"{W} x {H} px. Errors are the distance between each detected corner and its reprojection.")
    rep.section("Summary")
    rep.table(["model", "mean error (px)", "RMS (px)", "median (px)", "note"], _summary_rows(report))
    rep.section("Per image")
    rep.table(["#", "file", "corners", "mean error (px)", "leave-one-out (px)", "verdict"], _image_rows(report))
    rep.image(errors_per_image_png(report), "mean error per image: the fit, leave-one-out, and OpenCV omnidir "
              "where REPORT.json gives its per-image figures")
    rep.image(errors_by_radius_png(report), "every corner's error against its distance from centre_px")
    rep.section("Parameters")
    header, rows = _parameter_rows(report)
    rep.table(header, rows)
    rep.paragraph("'held' parameters were not moved by the data from their prior (or were fixed); sigma is "
                  "one standard deviation.")
    rep.section("Images")
    rep.paragraph("Left: the frame with the board's corners; right: the board enlarged, detected corners as "
                  f"green circles, reprojected as red crosses, residuals drawn {RESIDUAL_GAIN:g} times long "
                  "in yellow.")
    shown = 0
    for i, e in enumerate(entries):
        img = _find_image(images, str(e.get("file", "")))
        if img is None:
            continue
        mean = e.get("mean_error_px")
        cap = f"{i + 1}. {e.get('file', '')}: " + (f"mean error {_fmt(mean)} px" if mean is not None else
                                                   str(e.get("reason", "no board")))
        rep.image(image_picture(e, img), cap)
        shown += 1
    if not shown:
        rep.paragraph("No images were given to the report, so none is shown.")
    return rep.to_html()


def write_boards_report(path: Path, report: dict, images: dict[str, np.ndarray] | None = None) -> None:
    """Write the HTML report of ``catamap boards`` (one self-contained file).

    Parameters
    ----------
    path : Path
        The .html file, written atomically.
    report : dict
        The REPORT.json dict: ``mean_error_px``, ``rms_px``, ``median_error_px``,
        ``images`` (``file``, ``corners_px``, ``board_mm``, ``R``, ``t_mm``,
        ``mean_error_px``, ``reprojected_px``, ``reason``), ``validation``,
        ``opencv_omnidir``, ``parameters``, ``image_size`` [W, H], ``centre_px``
        [u, v] and optionally ``anchors``.
    images : dict of str to np.ndarray, optional
        Frames by file name (as in ``images[i]["file"]`` or its base name),
        grey (H, W) or RGB (H, W, 3); without them no pictures of the frames.
    """
    write_text_atomic(path, boards_report_html(report, images))
