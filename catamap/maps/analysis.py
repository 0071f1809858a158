"""What a calibration implies: resolution, rim and horizon, the distance to
the single-viewpoint set-up, and the sensitivity of ground distances to the
parameters that are measured by hand (``catamap analyse``)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from catamap.maps.distance_map import DistanceMap, compute_map
from catamap.model import project, trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import CalibrationLike, geometry
from catamap.model.project import pixel_of_camera_point
from catamap.model.trace import _mirror_ray
from catamap.util.jit import jit

RADII_MM = (1000.0, 2000.0, 3000.0, 5000.0)

# The source chapter's claims (MODEL.md, last section), printed beside ours.
CHAPTER_RESOLUTION_MM = {1000.0: 20.0, 3000.0: 50.0, 5000.0: 250.0}
CHAPTER_ERROR_MM = {1000.0: 15.0, 2000.0: 40.0, 5000.0: 200.0}


def resolution_table(dmap: DistanceMap, radii: Sequence[float] = RADII_MM) -> list[dict]:
    """Per radius: median, min and max (the spread over azimuth) of the
    radial resolution in mm/px, from pixels within 5 % of the radius."""
    return [dmap.resolution_at(r) for r in radii]


@jit
def _rim_kernel(P, n, R, mcx, y_rim, mcz, u, v):
    """u[k], v[k]: the pixels of the rim points at angles k 2 pi / n."""
    step = 2.0 * math.pi / n
    for k in range(n):
        a = k * step
        u[k], v[k] = pixel_of_camera_point(mcx + R * math.cos(a), y_rim, mcz + R * math.sin(a), P)


@jit
def _kasa_circle(u, v):
    """(cu, cv, r) of the least-squares (Kasa) circle through the points,
    by its normal equations about the points' mean (which keeps them well
    conditioned): the solution :func:`catamap.util.fit2d.fit_circle` gives."""
    n = u.size
    mu, mv = 0.0, 0.0
    for i in range(n):
        mu += u[i]
        mv += v[i]
    mu /= n
    mv /= n
    # rows (2x, 2y, 1) . (a, b, c) = x^2 + y^2: M = A^T A (symmetric), rhs = A^T b
    m00 = m01 = m02 = m11 = m12 = b0 = b1 = b2 = 0.0
    for i in range(n):
        x, y = u[i] - mu, v[i] - mv
        q = x * x + y * y
        m00 += 4.0 * x * x
        m01 += 4.0 * x * y
        m02 += 2.0 * x
        m11 += 4.0 * y * y
        m12 += 2.0 * y
        b0 += 2.0 * x * q
        b1 += 2.0 * y * q
        b2 += q
    m22 = float(n)
    # Cramer's rule on the 3 x 3 system
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    a = (b0 * c00 + b1 * c01 + b2 * c02) / det
    b = (b0 * c01 + b1 * (m00 * m22 - m02 * m02) + b2 * (m02 * m01 - m00 * m12)) / det
    c = (b0 * c02 + b1 * (m01 * m02 - m00 * m12) + b2 * (m00 * m11 - m01 * m01)) / det
    return a + mu, b + mv, math.sqrt(c + a * a + b * b)


def rim_in_image(calib: CalibrationLike, n: int = 720) -> dict:
    """Where the mirror rim falls in the image: the rim circle of the mirror
    projected through the lens (exact, an ellipse under sensor tilt), its
    best-fit circle, and the fraction of it inside the frame.  ``calib`` may
    be a Calibration or a Geometry (fitting loops)."""
    g = geometry(calib)
    prof, calib = g.profile, g.calib
    R = calib.mirror.rim_radius_mm
    mcx, mcz = calib.mirror.axis_offset_mm
    y_rim = calib.mirror.apex_height_mm + float(prof.sag(R))
    u, v = np.empty(n), np.empty(n)
    _rim_kernel(g.P, n, float(R), float(mcx), y_rim, float(mcz), u, v)
    W, H = calib.image_size
    inside = (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)
    cu, cv, r = _kasa_circle(u, v)
    return {"center_px": (float(cu), float(cv)), "radius_px": float(r), "visible_fraction": float(inside.mean()),
            "u": u, "v": v}


@jit(inline="always")
def _lens_miss(u, v, P, kind, coef, lens_top_mm):
    """(status, x, z): where the reflected ray of pixel (u, v) crosses the height lens_top_mm."""
    st, hx, hy, hz, rx, ry, rz = _mirror_ray(u, v, P, kind, coef)
    t = (lens_top_mm - hy) / (ry if abs(ry) > 1e-12 else 1e-12)
    return st, hx + t * rx, hz + t * rz


@jit
def _lens_newton(u, v, P, kind, coef, lens_top_mm):
    """Newton's method (forward differences of 1e-3 px) for the pixel whose
    reflected ray meets the lens axis at lens_top_mm: (u, v)."""
    h = 1e-3
    for _ in range(20):
        s0, x0, z0 = _lens_miss(u, v, P, kind, coef, lens_top_mm)
        s1, x1, z1 = _lens_miss(u + h, v, P, kind, coef, lens_top_mm)
        s2, x2, z2 = _lens_miss(u, v + h, P, kind, coef, lens_top_mm)
        if s0 != 0 or s1 != 0 or s2 != 0:
            break
        j11, j12, j21, j22 = (x1 - x0) / h, (x2 - x0) / h, (z1 - z0) / h, (z2 - z0) / h
        det = j11 * j22 - j12 * j21
        if det == 0.0 or not math.isfinite(det):
            break
        du = (-x0 * j22 + z0 * j12) / det
        dv = (-z0 * j11 + x0 * j21) / det
        u, v = u + du, v + dv
        if abs(du) + abs(dv) < 1e-10:
            break
    return u, v


def lens_centre_in_image(calib: CalibrationLike, start: tuple[float, float] | None = None,
                         return_start: bool = False, lens_top_mm: float = 0.0
                         ) -> tuple[float, float] | tuple[tuple[float, float], tuple[float, float]]:
    """Where the camera sees its own lens: the pixel whose reflected ray
    passes through the lens axis ``lens_top_mm`` above the pinhole (0: the
    ray reflects straight back into the pinhole, the mirror normal passing
    through it; the automatic mode uses the white lens body's top, about
    3 mm up, which moves the point by a few hundredths of a pixel).  With the
    mirror axis offset this is not the apex's image: near the apex the mirror
    is a sphere of radius R about (mcx, mtf + R, mcz), so the point lies ~mcx
    R / (mtf + R) from the apex towards the lens axis (about 4 px for a 2 mm
    offset on the reference robot).

    Newton's method on the reflected ray (compiled) from the apex's image,
    or from ``start`` (a previous answer: fitting loops warm-start with it,
    and ``return_start`` gives it back).  ``calib`` may be a Calibration or a
    Geometry.  Returns (u, v) px."""
    g = geometry(calib)
    if start is None:
        mcx, mcz = g.calib.mirror.axis_offset_mm
        gu, gv = project.pixel_from_camera_point(g, np.array([[mcx, g.calib.mirror.apex_height_mm, mcz]]))
        start = (float(gu[0]), float(gv[0]))
    u, v = _lens_newton(float(start[0]), float(start[1]), g.P, g.kind, g.coef, float(lens_top_mm))
    if return_start:
        return (float(u), float(v)), (float(u), float(v))
    return float(u), float(v)


def horizon(dmap: DistanceMap, centre_px: tuple[float, float]) -> dict:
    """Whether the horizon falls inside the mirror, and at what image radius."""
    st = dmap.status
    ys, xs = np.nonzero(st == trace.HORIZON)
    if xs.size == 0:
        return {"inside_mirror": False}
    rr = np.hypot(xs - centre_px[0], ys - centre_px[1])
    return {"inside_mirror": True, "min_radius_px": float(rr.min()), "pixels": int(xs.size)}


def svp_offset_mm(calib: Calibration) -> float | None:
    """Distance (mm) of the pinhole from the position that would make the
    set-up single-viewpoint (the mirror's outer focus); None for profiles
    without a focus."""
    focus = calib.profile().focus_height_mm(calib.mirror.apex_height_mm)
    if focus is None:
        return None
    mcx, mcz = calib.mirror.axis_offset_mm
    return float(math.sqrt(mcx ** 2 + focus ** 2 + mcz ** 2))


def perturbations(calib: Calibration) -> list[tuple[str, dict]]:
    """The hand-measured parameters and the errors the chapter discusses."""
    g = calib.ground
    f = calib.camera.focal_mm
    tx, tz = g.tilt_deg
    return [
        ("hmf +10 mm", {"ground.mirror_height_mm": g.mirror_height_mm + 10}),
        ("hmf -10 mm", {"ground.mirror_height_mm": g.mirror_height_mm - 10}),
        ("tau_x +1 deg", {"ground.tilt_deg": [tx + 1, tz]}),
        ("tau_x -1 deg", {"ground.tilt_deg": [tx - 1, tz]}),
        ("tau_z +1 deg", {"ground.tilt_deg": [tx, tz + 1]}),
        ("tau_z -1 deg", {"ground.tilt_deg": [tx, tz - 1]}),
        ("focal +1 %", {"camera.focal_mm": f * 1.01}),
        ("focal -1 %", {"camera.focal_mm": f * 0.99}),
    ]


def sensitivity(calib: Calibration, dmap: DistanceMap | None = None,
                radii: Sequence[float] = RADII_MM) -> list[dict]:
    """Relative ground-distance change (%) when one measured parameter is
    off, raw (nothing refitted): for the pixels that the calibration puts at
    each radius, mean and max over azimuth of |r' - r| / r."""
    dmap = dmap if dmap is not None else compute_map(calib)
    rows = []
    rings = []
    for R in radii:
        sel = dmap.valid & (np.abs(dmap.r_mm - R) <= 0.02 * R)
        vv, uu = np.nonzero(sel)
        rings.append((R, uu, vv, dmap.r_mm[sel].astype(float)))
    for name, change in perturbations(calib):
        c2 = calib.with_values(change)
        row = {"change": name}
        for R, uu, vv, r0 in rings:
            if uu.size == 0:
                row[R] = (math.nan, math.nan)
                continue
            x, y, st = trace.ground_from_pixel(c2, uu, vv)
            rel = np.abs(np.hypot(x, y) - r0) / r0 * 100.0
            rel = rel[st == 0]
            row[R] = (float(np.mean(rel)), float(np.max(rel))) if rel.size else (math.nan, math.nan)
        rows.append(row)
    return rows


def report(calib: Calibration) -> str:
    """The text that ``catamap analyse`` prints."""
    dmap = compute_map(calib)
    W, H = calib.image_size
    lines = [f"calibration: {calib.source}", f"image: {W} x {H} px, valid pixels "
             f"{100 * dmap.valid.mean():.1f} %", ""]
    lines.append("radial resolution (mm/px): median, and min..max over azimuth")
    lines.append(f"  {'r':>6}  {'median':>8}  {'spread':>17}  {'chapter claim':>13}")
    for row in resolution_table(dmap):
        claim = CHAPTER_RESOLUTION_MM.get(row["r_mm"])
        cl = f"{claim:.0f}" if claim else "-"
        lines.append(f"  {row['r_mm'] / 1000:>4.0f} m  {row['median']:>8.1f}  "
                     f"{row['min']:>7.1f} .. {row['max']:>6.1f}  {cl:>13}")
    lines.append("  (the chapter's 20 / 50 / 250 mm/px at 1 / 3 / 5 m cannot all hold for one mirror;"
                 " compare the measured column)")
    rim = rim_in_image(calib)
    lines += ["", f"mirror rim in the image: centre ({rim['center_px'][0]:.2f}, {rim['center_px'][1]:.2f}) px, "
              f"radius {rim['radius_px']:.2f} px, {100 * rim['visible_fraction']:.1f} % inside the frame"]
    lc = lens_centre_in_image(calib)
    lines.append(f"lens (its reflection at the mirror centre) in the image: ({lc[0]:.2f}, {lc[1]:.2f}) px")
    hz = horizon(dmap, rim["center_px"])
    if hz["inside_mirror"]:
        lines.append(f"horizon: inside the mirror from {hz['min_radius_px']:.1f} px from the rim centre "
                     f"({hz['pixels']} pixels)")
    else:
        lines.append("horizon: not inside the mirror (every mirror pixel sees the ground)")
    svp = svp_offset_mm(calib)
    if svp is None:
        lines.append("single viewpoint: the profile has no outer focus (not a hyperboloid)")
    else:
        lines.append(f"single viewpoint: the pinhole is {svp:.2f} mm from the mirror's outer focus "
                     f"(0 would make the set-up single-viewpoint)")
    lines += ["", "sensitivity of ground distance to measured parameters, raw (nothing refitted):",
              "  mean / max over azimuth of |dr| / r, in %"]
    head = "  " + f"{'change':<14}" + "".join(f"{f'{R / 1000:.0f} m':>16}" for R in RADII_MM)
    lines.append(head)
    for row in sensitivity(calib, dmap):
        cells = "".join(f"{row[R][0]:>7.2f} / {row[R][1]:>6.2f}" for R in RADII_MM)
        lines.append(f"  {row['change']:<14}{cells}")
    lines.append("  chapter's claim: 10 mm of hmf < 0.2 %, 1 degree of ground tilt < 0.16 %"
                 " (raw figures above; the chapter's hold only after htf and mtf are refitted)")
    return "\n".join(lines)
