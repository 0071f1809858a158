"""An independent, plain-Python scalar tracer of MODEL.md, for tests only.

Written from the spec, not from catamap.trace: exact trigonometry for the
lens (no polynomial), the mirror hit by bisection on y - sag(r) along the ray
(no quadratic), the normal from the sag's slope, normalised vectors.
"""

import math


def _rot_x(a, p):
    c, s = math.cos(a), math.sin(a)
    return (p[0], c * p[1] - s * p[2], s * p[1] + c * p[2])


def _rot_y(a, p):
    c, s = math.cos(a), math.sin(a)
    return (c * p[0] + s * p[2], p[1], -s * p[0] + c * p[2])


def _rot_z(a, p):
    c, s = math.cos(a), math.sin(a)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1], p[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _mul(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _unit(a):
    n = math.sqrt(_dot(a, a))
    return _mul(1.0 / n, a)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def hyperbolic_sag(A, B):
    a = math.sqrt(A)
    return (lambda r: math.sqrt(A + r * r * A / B) - a,
            lambda r: (r * A / B) / math.sqrt(A + r * r * A / B))


def lens_ray(p, u, v):
    """World-side unit ray for pixel (u, v); p: dict of plain parameters."""
    W, H = p["size"]
    Xu, Xv = u - (W - 1) / 2, v - (H - 1) / 2
    sign = 1.0 if p.get("flip", False) else -1.0
    q = (p["dx"] + sign * Xu * p["su"], 0.0, p["dz"] + Xv * p["sv"])
    alpha, beta, gamma = p["rot"]
    q = _rot_z(gamma, _rot_x(beta, _rot_y(alpha, q)))
    Pp = (q[0], q[1] - p["htf"], q[2])
    d = _unit(_mul(-1.0, Pp))
    h = math.hypot(d[0], d[2])
    theta = math.atan2(h, d[1])
    k0, k1, k2, k3 = p["k"]
    t2 = theta + k0 + k1 * theta + k2 * theta ** 2 + k3 * theta ** 3
    if h == 0:
        return (0.0, 1.0, 0.0)
    return (d[0] / h * math.sin(t2), math.cos(t2), d[2] / h * math.sin(t2))


def mirror_hit(p, d):
    """Hit point (camera frame) of the ray from the pinhole, or None."""
    sag, _ = p["sag"]
    mcx, mcz = p["mc"]
    mtf, rim = p["mtf"], p["rim"]

    def f(t):
        x, y, z = t * d[0] - mcx, t * d[1] - mtf, t * d[2] - mcz
        return y - sag(math.hypot(x, z))

    if d[1] <= 0:
        return None
    t_hi = (mtf + sag(rim)) / d[1]
    if f(t_hi) < 0:
        return None
    lo, hi = 0.0, t_hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0:
            lo = mid
        else:
            hi = mid
    t = 0.5 * (lo + hi)
    hit = _mul(t, d)
    if math.hypot(hit[0] - mcx, hit[2] - mcz) > rim:
        return None
    return hit


def normal_at(p, hit):
    _, slope = p["sag"]
    mcx, mcz = p["mc"]
    x, z = hit[0] - mcx, hit[2] - mcz
    r = math.hypot(x, z)
    s = slope(r)
    if r == 0:
        return (0.0, -1.0, 0.0)
    return _unit((s * x / r, -1.0, s * z / r))


def ground(p, u, v):
    """(status, x_mm, y_mm) in the robot frame."""
    d = lens_ray(p, u, v)
    hit = mirror_hit(p, d)
    if hit is None:
        return 1, None, None
    n = normal_at(p, hit)
    r = _sub(d, _mul(2 * _dot(d, n), n))
    mcx, mcz = p["mc"]
    G0 = (mcx, p["mtf"] - p["hmf"], mcz)
    tx, tz = p["tilt"]
    gn = _rot_z(tz, _rot_x(tx, (0.0, 1.0, 0.0)))
    den = _dot(r, gn)
    if den >= 0:
        return 2, None, None
    s = _dot(_sub(G0, hit), gn) / den
    Q = _add(hit, _mul(s, r))
    Z = (0.0, 0.0, 1.0)
    ex = _unit(_sub(Z, _mul(_dot(Z, gn), gn)))
    ey = _cross(gn, ex)
    O = _add(G0, _add(_mul(p["o"][0], ex), _mul(p["o"][1], ey)))
    return 0, _dot(_sub(Q, O), ex), _dot(_sub(Q, O), ey)


def params_from_calib(c):
    """Plain parameters of a hyperbolic-mirror Calibration."""
    cam, m, g = c.camera, c.mirror, c.ground
    return {
        "size": cam.image_size_px, "su": cam.pixel_pitch_mm[0], "sv": cam.pixel_pitch_mm[1],
        "htf": cam.focal_mm, "flip": cam.flip_horizontal,
        "dx": cam.ccd_offset_mm[0], "dz": cam.ccd_offset_mm[1],
        "rot": tuple(math.radians(a) for a in cam.ccd_rotation_deg),
        "k": c.lens.radial_correction,
        "sag": hyperbolic_sag(m.shape["A_mm2"], m.shape["B_mm2"]),
        "mtf": m.apex_height_mm, "mc": m.axis_offset_mm, "rim": m.rim_radius_mm,
        "hmf": g.mirror_height_mm, "tilt": tuple(math.radians(a) for a in g.tilt_deg),
        "o": c.robot.center_offset_mm,
    }
