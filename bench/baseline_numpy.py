"""The straightforward float64 numpy trace, as a same-run speed baseline
(conic mirrors only; MODEL.md steps 1-7 in plain array code)."""

import numpy as np

from catamap.model.geometry import geometry
from catamap.model.sensor import ccd_rotation


def ground_from_pixel_numpy(calib, u, v):
    g = geometry(calib)
    cam, m = calib.camera, calib.mirror
    W, H = cam.image_size_px
    su, sv = cam.pixel_pitch_mm
    sign = 1.0 if cam.flip_horizontal else -1.0
    q = np.stack([cam.ccd_offset_mm[0] + sign * (u - (W - 1) / 2) * su, np.zeros_like(u),
                  cam.ccd_offset_mm[1] + (v - (H - 1) / 2) * sv], -1)
    R = ccd_rotation(*np.radians(cam.ccd_rotation_deg))
    Pp = q @ R.T + np.array([0, -cam.focal_mm, 0])
    d = -Pp / np.linalg.norm(Pp, axis=-1, keepdims=True)
    h = np.hypot(d[..., 0], d[..., 2])
    th = np.arctan2(h, d[..., 1])
    k0, k1, k2, k3 = calib.lens.radial_correction
    t2 = th + k0 + k1 * th + k2 * th ** 2 + k3 * th ** 3
    s = np.sin(t2) / np.where(h > 0, h, 1)
    d = np.stack([d[..., 0] * s, np.cos(t2), d[..., 2] * s], -1)
    Rc, k = g.coef[0], g.coef[1]
    e = 1 + k
    o = np.array([-m.axis_offset_mm[0], -m.apex_height_mm, -m.axis_offset_mm[1]])
    a = d[..., 0] ** 2 + d[..., 2] ** 2 + e * d[..., 1] ** 2
    b = o[0] * d[..., 0] + o[2] * d[..., 2] + e * o[1] * d[..., 1] - Rc * d[..., 1]
    c = o[0] ** 2 + o[2] ** 2 + e * o[1] ** 2 - 2 * Rc * o[1]
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0))
    t = (-b + sq) / a  # the far root: the sheet through the apex for this set-up
    p = o + t[..., None] * d
    rr = np.hypot(p[..., 0], p[..., 2])
    ok = (disc >= 0) & (rr <= m.rim_radius_mm)
    n = np.stack([p[..., 0], e * p[..., 1] - Rc, p[..., 2]], -1)
    r = d - 2 * np.sum(d * n, -1, keepdims=True) / np.sum(n * n, -1, keepdims=True) * n
    hit = p - o
    gn = g.P[28:31]
    den = r @ gn
    ok &= den < 0
    sc = ((g.P[25:28] - hit) @ gn) / np.where(ok, den, -1)
    Q = hit + sc[..., None] * r - g.P[31:34]
    x = Q @ g.P[34:37]
    y = Q @ g.P[37:40]
    return np.where(ok, x, np.nan), np.where(ok, y, np.nan), ok


def map_numpy(calib):
    """Map with resolution by central differences, the plain way."""
    W, H = calib.image_size
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    x, y, ok = ground_from_pixel_numpy(calib, u, v)
    r = np.hypot(x, y).astype(np.float32)
    phi = np.arctan2(y, x).astype(np.float32)
    gxu, gxv = np.gradient(x, axis=1), np.gradient(x, axis=0)
    gyu, gyv = np.gradient(y, axis=1), np.gradient(y, axis=0)
    e = 0.5 * (gxu ** 2 + gxv ** 2 + gyu ** 2 + gyv ** 2)
    det = gxu * gyv - gxv * gyu
    res = np.sqrt(e + np.sqrt(np.maximum(e * e - det * det, 0))).astype(np.float32)
    return x.astype(np.float32), y.astype(np.float32), r, phi, ok, res


def pixel_from_ground_numpy(calib, x, y, u0, v0, iters=8):
    """Vectorised Newton on the numpy trace (forward differences)."""
    u, v = u0.copy(), v0.copy()
    h = 1e-4
    for _ in range(iters):
        gx, gy, _ = ground_from_pixel_numpy(calib, u, v)
        ax, ay, _ = ground_from_pixel_numpy(calib, u + h, v)
        bx, by, _ = ground_from_pixel_numpy(calib, u, v + h)
        j11, j21, j12, j22 = (ax - gx) / h, (ay - gy) / h, (bx - gx) / h, (by - gy) / h
        det = j11 * j22 - j12 * j21
        ex, ey = gx - x, gy - y
        u = u - (j22 * ex - j12 * ey) / det
        v = v - (-j21 * ex + j11 * ey) / det
    return u, v
