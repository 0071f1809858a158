"""A drawing of a frame's features on the frame, for a person to check: rim
(green circle and its edge points), lens (cyan), body outline (yellow; dotted
where another object hides it) and centre, heading (red arrow), posts
(magenta), masked pixels darkened."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.detect.features import Features
from catamap.detect.mask import FIXED_POINT, edge_from_top

S = FIXED_POINT        # OpenCV drawing with shift=4
RIM = (0, 255, 0)
RIM_POINTS = (255, 255, 0)
LENS = (0, 255, 255)
BODY = (255, 255, 0)
HEADING = (255, 0, 0)
POST = (255, 0, 255)


def _P(u: float, v: float) -> tuple[int, int]:
    return (int(round(u * S)), int(round(v * S)))


def _draw_rim(out, rim, rim_pts):
    cu, cv = rim["center_px"]
    if isinstance(rim_pts, dict) and "u" in rim_pts:
        for u, v in zip(rim_pts["u"][::2], rim_pts["v"][::2]):
            out[int(round(np.clip(v, 0, out.shape[0] - 1))), int(round(np.clip(u, 0, out.shape[1] - 1)))] = RIM_POINTS
    cv2.circle(out, _P(cu, cv), int(round(rim["radius_px"] * S)), RIM, 1, cv2.LINE_AA, 4)
    cv2.drawMarker(out, (int(round(cu)), int(round(cv))), RIM, cv2.MARKER_CROSS, 12, 1)


def _draw_lens(out, lens):
    lu, lv = lens["center_px"]
    cv2.circle(out, _P(lu, lv), int(round(lens["radius_px"] * S)), LENS, 1, cv2.LINE_AA, 4)
    cv2.drawMarker(out, (int(round(lu)), int(round(lv))), LENS, cv2.MARKER_TILTED_CROSS, 8, 1)


def _draw_body(out, body):
    poly = np.round(np.asarray(body["outline_px"]) * S).astype(np.int32)
    seen = np.asarray(body.get("outline_seen") or [True] * len(poly), bool)
    if seen.all():
        cv2.polylines(out, [poly], True, BODY, 1, cv2.LINE_AA, 4)
    else:
        # the measured stretches as lines, the hidden ones (the circle through the rest) dotted
        nxt = np.roll(np.arange(len(poly)), -1)
        for i in np.flatnonzero(seen & seen[nxt]):
            cv2.line(out, tuple(poly[i]), tuple(poly[nxt[i]]), BODY, 1, cv2.LINE_AA, 4)
        for i in np.flatnonzero(~seen)[::8]:
            cv2.circle(out, tuple(poly[i]), S, BODY, -1, cv2.LINE_AA, 4)
    bu, bv = body["center_px"]
    h = math.radians(body["heading_deg"])
    L = 1.6 * body["radius_px"]
    cv2.arrowedLine(out, _P(bu, bv), _P(bu + L * math.cos(h), bv - L * math.sin(h)), HEADING, 2,
                    cv2.LINE_AA, 4, 0.2)


def _draw_post(out, p, rim):
    """A refined post: its two edge lines from the top outward and its round
    top; a coarse one: the two rays of its sector."""
    cu, cv = rim["center_px"]
    R = rim["radius_px"]
    if "left_edge_px" in p and "top_px" in p:
        for key in ("left_edge_px", "right_edge_px"):
            q0, d, t0 = edge_from_top(p, key)
            a = q0 + t0 * d
            b = a + 1.2 * R * d
            cv2.line(out, _P(*a), _P(*b), POST, 1, cv2.LINE_AA, 4)
        cv2.circle(out, _P(*np.asarray(p["top_px"])), int(round(p["half_width_px"] * S)), POST, 1, cv2.LINE_AA, 4)
        return
    for a in (p["angle_deg"] - p["width_deg"] / 2, p["angle_deg"] + p["width_deg"] / 2):
        t = math.radians(a)
        cv2.line(out, _P(cu + 0.2 * R * math.cos(t), cv - 0.2 * R * math.sin(t)),
                 _P(cu + R * math.cos(t), cv - R * math.sin(t)), POST, 1, cv2.LINE_AA, 4)


def overlay(image: np.ndarray, feats: Features | dict, mask: np.ndarray | None = None) -> np.ndarray:
    """The features drawn on the image.

    Parameters
    ----------
    image : ndarray, uint8, (H, W, 3) RGB or (H, W) grey
    feats : Features, or a dict in the FEATURES.json layout
        The rim's edge points are drawn only from a Features.
    mask : ndarray, (H, W), optional
        Pixels where it is 0 are darkened.

    Returns
    -------
    ndarray, uint8, (H, W, 3) RGB
    """
    d = feats.to_dict() if hasattr(feats, "to_dict") else feats
    img = np.asarray(image)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if img.ndim == 2 else img[..., :3].copy()
    if mask is not None:
        out[mask == 0] = (out[mask == 0] * 0.45).astype(np.uint8)
    _draw_rim(out, d["rim"], getattr(feats, "rim", {}))
    if d.get("lens"):
        _draw_lens(out, d["lens"])
    if d.get("body"):
        _draw_body(out, d["body"])
    for p in d.get("posts") or []:
        _draw_post(out, p, d["rim"])
    return out
