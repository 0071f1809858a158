"""Line plots drawn with OpenCV into RGB arrays, for the reports (no
plotting library needed): series, shaded bands, vertical lines, axes with
round ticks, and a legend."""

from __future__ import annotations

import math

import cv2
import numpy as np

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_MARGINS = (78, 18, 34, 50)   # left, right, top, bottom px


def nice_ticks(lo: float, hi: float, n: int = 6) -> np.ndarray:
    """At most about ``n`` round tick values (steps 1, 2, 2.5, 5 x 10^k) from ``lo`` to ``hi``."""
    span = hi - lo
    if span <= 0:
        return np.array([lo])
    step = 10 ** math.floor(math.log10(span / n))
    for m in (1, 2, 2.5, 5, 10):
        if span / (m * step) <= n:
            step *= m
            break
    return np.arange(math.ceil(lo / step) * step, hi + 0.5 * step, step)


def _limits(series, bands, xlim, ylim):
    xs = np.concatenate([np.asarray(s[0], float) for s in series] + [np.asarray(b[0], float) for b in bands])
    ys = np.concatenate([np.asarray(s[1], float) for s in series]
                        + [np.r_[np.asarray(b[1], float), np.asarray(b[2], float)] for b in bands])
    xlim = xlim or (float(np.nanmin(xs)), float(np.nanmax(xs)))
    if ylim is None:
        lo, hi = float(np.nanmin(ys)), float(np.nanmax(ys))
        pad = 0.06 * (hi - lo or 1.0)
        ylim = (lo - pad, hi + pad)
    return xlim, ylim


def _grid(img, px, xlim, ylim, xfmt, yfmt):
    """Grid lines, tick labels and the frame."""
    Hp, Wp = img.shape[:2]
    L, R, T, B = _MARGINS
    for tx in nice_ticks(*xlim):
        (x0, _), = px([tx], [ylim[0]])
        cv2.line(img, (int(x0), T), (int(x0), Hp - B), (232, 232, 232), 1)
        lab = xfmt.format(tx)
        cv2.putText(img, lab, (int(x0) - 4 * len(lab), Hp - B + 16), _FONT, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    for ty in nice_ticks(*ylim):
        (_, y0), = px([xlim[0]], [ty])
        cv2.line(img, (L, int(y0)), (Wp - R, int(y0)), (232, 232, 232), 1)
        lab = yfmt.format(ty)
        cv2.putText(img, lab, (L - 8 - 7 * len(lab), int(y0) + 4), _FONT, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, (L, T), (Wp - R, Hp - B), (90, 90, 90), 1)


def _data(img, px, ylim, series, bands, vlines):
    """Bands (blended), vertical lines and series; returns the new image."""
    Hp = img.shape[0]
    _, _, T, B = _MARGINS
    over = img.copy()
    for x, ylo, yhi, col, _ in bands:
        poly = np.r_[px(x, ylo), px(x, yhi)[::-1]]
        cv2.fillPoly(over, [np.round(poly * 16).astype(np.int32)], col, cv2.LINE_AA, shift=4)
    img = cv2.addWeighted(over, 0.35, img, 0.65, 0)
    for x, col, _ in vlines:
        (x0, _), = px([x], [ylim[0]])
        cv2.line(img, (int(x0), T), (int(x0), Hp - B), col, 1, cv2.LINE_AA)
    for x, y, col, _ in series:
        pts = px(x, y)
        ok = np.all(np.isfinite(pts), axis=1)
        cv2.polylines(img, [np.round(pts[ok] * 16).astype(np.int32)], False, col, 2, cv2.LINE_AA, shift=4)
    return img


def _labels(img, title, xlabel, ylabel, series, bands, vlines):
    """Title, axis labels and the legend."""
    Hp, Wp = img.shape[:2]
    L, R, T, _ = _MARGINS
    cv2.putText(img, title, (L, 22), _FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (L + (Wp - L - R) // 2 - 4 * len(xlabel), Hp - 12), _FONT, 0.45, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, ylabel, (6, T - 8), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    items = [(s[2], s[3]) for s in series if s[3]] + [(b[3], b[4]) for b in bands if b[4]] + \
            [(v[1], v[2]) for v in vlines if v[2]]
    for i, (col, lab) in enumerate(items):
        y0 = T + 16 + 16 * i
        cv2.line(img, (L + 12, y0 - 4), (L + 34, y0 - 4), col, 3)
        cv2.putText(img, lab, (L + 40, y0), _FONT, 0.4, (20, 20, 20), 1, cv2.LINE_AA)


def plot_png(series: list, xlabel: str, ylabel: str, title: str, xlim: tuple | None = None,
             ylim: tuple | None = None, bands: tuple | list = (), vlines: tuple | list = (),
             size: tuple[int, int] = (720, 420), xfmt: str = "{:g}", yfmt: str = "{:g}") -> np.ndarray:
    """A line plot drawn with OpenCV: RGB uint8 (H, W, 3), ``size`` = (W, H) px.

    Parameters
    ----------
    series : list of (x, y, (r, g, b), label)
    xlabel, ylabel, title : str
    xlim, ylim : (lo, hi), optional
        Axis ranges; by default the data's (y padded by 6 %).
    bands : list of (x, y_lo, y_hi, (r, g, b), label)
        Shaded ranges, blended at 35 %.
    vlines : list of (x, (r, g, b), label)
    xfmt, yfmt : str
        Tick label formats.
    """
    Wp, Hp = size
    img = np.full((Hp, Wp, 3), 255, np.uint8)
    L, R, T, B = _MARGINS
    xlim, ylim = _limits(series, bands, xlim, ylim)

    def px(x, y):
        X = L + (np.asarray(x, float) - xlim[0]) / (xlim[1] - xlim[0]) * (Wp - L - R)
        Y = Hp - B - (np.asarray(y, float) - ylim[0]) / (ylim[1] - ylim[0]) * (Hp - T - B)
        return np.c_[X, Y]

    _grid(img, px, xlim, ylim, xfmt, yfmt)
    img = _data(img, px, ylim, series, bands, vlines)
    _labels(img, title, xlabel, ylabel, series, bands, vlines)
    return img
