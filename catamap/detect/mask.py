"""The usable-pixel mask of a frame from its features: the mirror's
interior less the lens, the robot body and the support posts."""

from __future__ import annotations

import cv2
import numpy as np

from catamap.util.fit2d import image_angle_deg

FIXED_POINT = 16      # OpenCV drawing with shift=4: coordinates in 1/16 px


def _fixed(p: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(p, float) * FIXED_POINT).astype(np.int32)


def edge_from_top(post: dict, key: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A refined post's edge line (``left_edge_px`` or ``right_edge_px``):
    its point q0 (2,), unit direction d (2,) and the parameter t0 (px) of
    the foot of the post's top on it (the edge starts at q0 + t0 d)."""
    x0, y0, dx, dy = post[key]
    q0 = np.array([x0, y0])
    d = np.array([dx, dy])
    t0 = (np.asarray(post["top_px"], float) - q0) @ d
    return q0, d, t0


def _blank_post_strip(m: np.ndarray, post: dict, far: float) -> None:
    """The strip between the post's two edge lines, from its top out past
    the rim (``far`` px), and the round end at the top."""
    top = np.asarray(post["top_px"], float)
    corners = []
    for key in ("left_edge_px", "right_edge_px"):
        q0, d, t0 = edge_from_top(post, key)
        corners.append((q0 + t0 * d, q0 + (t0 + far) * d))
    poly = np.array([corners[0][0], corners[0][1], corners[1][1], corners[1][0]])
    cv2.fillPoly(m, [_fixed(poly)], 0, lineType=cv2.LINE_8, shift=4)
    cv2.circle(m, (int(round(top[0] * FIXED_POINT)), int(round(top[1] * FIXED_POINT))),
               int(round(post["half_width_px"] * FIXED_POINT)), 0, -1, cv2.LINE_8, 4)


def _blank_posts(m, posts, rim, uu, vv, post_margin_deg):
    """Refined posts as strips; coarse ones as their sectors, widened."""
    cu, cv = rim["center_px"]
    ang = None
    for p in posts:
        if "left_edge_px" in p and "top_px" in p:
            _blank_post_strip(m, p, 2.0 * rim["radius_px"])
            continue
        if ang is None:
            ang = image_angle_deg(uu - cu, vv - cv)
        d = (ang - p["angle_deg"] + 180.0) % 360.0 - 180.0
        m[np.abs(d) <= p["width_deg"] / 2 + post_margin_deg] = 0


def _blank_body(m, body, body_margin_px):
    poly = _fixed(body.get("mask_outline_px") or body["outline_px"])
    cv2.fillPoly(m, [poly], 0, lineType=cv2.LINE_8, shift=4)
    if body_margin_px > 0:
        cv2.polylines(m, [poly], True, 0, thickness=max(1, int(round(2 * body_margin_px))), shift=4)


def mask_from_features(size: tuple[int, int], feats: dict, rim_margin_px: float = 0.0,
                       post_margin_deg: float = 0.5, body_margin_px: float = 0.0) -> np.ndarray:
    """The usable-pixel mask.

    0 outside the rim circle (less ``rim_margin_px``), inside the lens circle
    and the body outline (plus ``body_margin_px``), and on the posts: the
    strip between each refined post's edge lines from its round top outward
    (a post not refined: its sector, widened by ``post_margin_deg``).

    Parameters
    ----------
    size : (W, H) in pixels
    feats : dict
        Features in the FEATURES.json layout (``Features.to_dict``): ``rim``,
        and optionally ``lens``, ``body``, ``posts``.
    rim_margin_px, body_margin_px : float
        Pixels.
    post_margin_deg : float
        Degrees each side of a coarse post.

    Returns
    -------
    ndarray, uint8, (H, W)
        1 usable, 0 ignore.
    """
    W, H = size
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    rim = feats["rim"]
    cu, cv = rim["center_px"]
    m = (np.hypot(uu - cu, vv - cv) <= rim["radius_px"] - rim_margin_px).astype(np.uint8)
    lens = feats.get("lens")
    if lens:
        lu, lv = lens["center_px"]
        m[np.hypot(uu - lu, vv - lv) <= lens["radius_px"] + body_margin_px] = 0
    body = feats.get("body")
    if body and body.get("outline_px"):
        _blank_body(m, body, body_margin_px)
    _blank_posts(m, feats.get("posts") or [], rim, uu, vv, post_margin_deg)
    return m
