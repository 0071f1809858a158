"""Calibrating a real robot whose mirror is unknown: the NuBot frames of
../shared/data, compared with the team's own calibration.

The NuBot mirror is not the reference hyperboloid and its size, height and
lens are not published, so the set-up is fitted as a general conic mirror
(apex radius and conic constant free) with the rest. One scale is arbitrary
(a mirror twice as large and twice as far makes the same image): the rim
radius and the pixel pitch stay at the reference robot's, which fixes it.

Steps (:func:`calibrate_nubot`):

1. the start: conic, focal length, mtf and hmf fitted so that the trace
   reproduces the team's radial model (distance_cm = 100 a tan(b rho) about
   their optical centre, which becomes the CCD offset) along eight image
   radii and the rim's image radius; then mtf and the mirror-axis offset
   solved so that the predicted rim circle is the one found in the frame;
2. the field fit (catamap.calibrate.field_fit) with the conic's two parameters free too,
   on the lines of the 6 x 4 m lab field that are certain: the outer
   rectangle, the halfway line and the 0.6 m centre circle (the penalty
   areas' sizes are not published; their pixels are outliers under the
   bounded cost), for the camera delivering the image as is and flipped,
   keeping the better;
3. the comparison (:func:`compare`): the team's hand-picked line pixels
   (whites.txt) and catamap's own, those near the certain lines, mapped
   with each calibration, each with its own best pose: distance to the
   nearest line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from catamap.calibrate.field_fit import FIT_PARAMS, fit_field
from catamap.calibrate.frames import prepare_frame
from catamap.calibrate.rings import conic_start
from catamap.detect.mask import mask_from_features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.geometry import Geometry
from catamap.synth.field import Field, field_from_robot

# the team's calibration of robot 1 (../shared/data/real/nubot-robot1-mirror_calib.xml)
TEAM = {"cu": 242.956393312, "cv": 241.067025704, "a_mm": 2152.00565803, "b_per_px": 0.00576246907249}


def team_ground_from_pixel(u, v):
    """The team's radial model: robot-frame x, y (mm) of pixels, about their
    optical centre, image up = front and image right = left."""
    du, dv = np.asarray(u, float) - TEAM["cu"], np.asarray(v, float) - TEAM["cv"]
    rho = np.hypot(du, dv)
    r = TEAM["a_mm"] * np.tan(TEAM["b_per_px"] * rho)
    s = np.where(rho > 0, r / np.where(rho > 0, rho, 1.0), 0.0)
    return -dv * s, du * s


def certain_lab_lines(line_width_mm: float = 50.0) -> Field:
    """The 6 x 4 m lab field's lines whose sizes are known (centre-lines)."""
    w = line_width_mm
    hx, hy = 3000.0 - w / 2, 2000.0 - w / 2
    seg = np.array([[-hx, -hy, hx, -hy], [hx, -hy, hx, hy], [hx, hy, -hx, hy], [-hx, hy, -hx, -hy],
                    [0.0, -hy, 0.0, hy]])
    arcs = np.array([[0.0, 0.0, 600.0 - w / 2, 0.0, 2 * math.pi]])
    return Field(name="lab6x4 (certain lines)", length_mm=6000.0, width_mm=4000.0, line_width_mm=w,
                 border_mm=500.0, segments=seg, arcs=arcs)


def fit_pose(x, y, field: Field, pose0, c_mm: float = 100.0):
    """The pose that puts robot-frame points on the field's lines (bounded cost)."""
    def fun(p):
        d = field.distance_to_lines(*field_from_robot(p, x, y))
        d = np.where(np.isfinite(d), d, 1e4)
        return c_mm * d / np.sqrt(c_mm * c_mm + d * d)

    return least_squares(fun, np.asarray(pose0, float), x_scale=[100.0, 100.0, 0.05]).x


def search_pose(x, y, field: Field):
    """Best pose over a coarse grid of starts (the team model's frame)."""
    best = None
    for h in np.radians(np.arange(0, 360, 15)):
        for x0 in (-1000.0, 0.0, 1000.0):
            for y0 in (-700.0, 0.0, 700.0):
                p = fit_pose(x, y, field, (x0, y0, h))
                d = float(np.median(field.distance_to_lines(*field_from_robot(p, x, y))))
                if best is None or d < best[1]:
                    best = (p, d)
    return best[0]


def _start(size, rim, flip: bool):
    # 1a. the team's radial model along image radii about their optical
    # centre (the lens axis's image), and the rim's radius
    rho = np.linspace(20, 200, 19)
    r_team = np.hypot(*team_ground_from_pixel(TEAM["cu"] + rho, np.full_like(rho, TEAM["cv"])))
    c = conic_start(size, (TEAM["cu"], TEAM["cv"]), rim[2], rho, r_team, flip, "<nubot start>")
    # 1b. the rim circle found in the frame: mtf and the mirror-axis offset
    keys = ["mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]", "mirror.apex_height_mm"]

    def rim_fit(x):
        ri = analysis.rim_in_image(Geometry(c.with_values(dict(zip(keys, x)), validate=False), exact_lens=True))
        return np.array([ri["center_px"][0] - rim[0], ri["center_px"][1] - rim[1], ri["radius_px"] - rim[2]])

    x = least_squares(rim_fit, np.array([c.get(k) for k in keys]), diff_step=1e-5).x
    return c.with_values(dict(zip(keys, x)))


@dataclass
class NubotResult:
    calib: object
    flip_horizontal: bool
    fit: object
    pose_team: np.ndarray
    lines_uv: np.ndarray       # catamap's own line pixels in the frame (N, 2)


def calibrate_nubot(image, whites_uv, features, asphere: bool = False) -> NubotResult:
    """Fit the NuBot set-up to one frame (see the module docstring).  With
    ``asphere`` the conic result is refitted as an even asphere (a4, a6
    free from 0, prior spreads 1e-7 and 1e-9 per mm^3 and mm^5)."""
    H, W = image.shape[:2]
    rim = (float(features.rim["center_px"][0]), float(features.rim["center_px"][1]), float(features.rim["radius_px"]))
    field = certain_lab_lines()
    mask = mask_from_features((W, H), features.to_dict())
    pose_team = search_pose(*team_ground_from_pixel(whites_uv[:, 0], whites_uv[:, 1]), field)
    params = FIT_PARAMS + (("mirror.radius_mm", 2.0, "mm"), ("mirror.conic_constant", 0.3, ""))
    best = None
    for flip in (False, True):
        start = _start((W, H), rim, flip)
        fr, lines = prepare_frame(image, start, mask, field, rim=rim, pose_hint=tuple(pose_team))
        res = fit_field(start, [fr], field, params=params)
        # the robust cost decides: most of this frame's line pixels lie on
        # lines left out of the model, so their median distance says little
        if best is None or res.cost_px["robust"] < best.fit.cost_px["robust"]:
            best = NubotResult(res.calib, flip, res, pose_team, np.c_[lines.u_px, lines.v_px])
    if asphere:
        d = best.calib.to_dict()
        m = d["mirror"]
        d["mirror"] = {"profile": "asphere", "radius_mm": m["radius_mm"], "conic_constant": m["conic_constant"],
                       "coefficients": [0.0, 0.0], "rim_radius_mm": m["rim_radius_mm"],
                       "apex_height_mm": m["apex_height_mm"], "axis_offset_mm": m["axis_offset_mm"]}
        start = calib_mod.from_dict(d, "<nubot asphere start>")
        fr, lines = prepare_frame(image, start, mask, field, rim=rim, pose_hint=tuple(best.fit.poses[0]))
        res = fit_field(start, [fr], field, params=params + (("mirror.coefficients[0]", 1e-7, ""),
                                                                     ("mirror.coefficients[1]", 1e-9, "")))
        best = NubotResult(res.calib, best.flip_horizontal, res, pose_team, np.c_[lines.u_px, lines.v_px])
    return best


def compare(result: NubotResult, whites_uv, near_mm: float = 150.0) -> dict:
    """Line distances (mm) of line pixels near the certain lines, mapped by
    the team's model and by catamap's fit, each with its own best pose: on
    the team's hand-picked pixels (``whites``) and on catamap's own
    (``catamap_pixels``)."""
    field = certain_lab_lines()
    out = {"flip_horizontal": result.flip_horizontal}
    for name, uv in (("whites", whites_uv), ("catamap_pixels", result.lines_uv)):
        tx, ty = team_ground_from_pixel(uv[:, 0], uv[:, 1])
        near = field.distance_to_lines(*field_from_robot(result.pose_team, tx, ty)) < near_mm
        ox, oy, st = trace.ground_from_pixel(result.calib, uv[:, 0], uv[:, 1])
        ok = near & (st == 0)
        tp = fit_pose(tx[ok], ty[ok], field, result.pose_team)
        dt = field.distance_to_lines(*field_from_robot(tp, tx[ok], ty[ok]))
        op = fit_pose(ox[ok], oy[ok], field, result.fit.poses[0])
        do = field.distance_to_lines(*field_from_robot(op, ox[ok], oy[ok]))
        out[name] = {"points": int(ok.sum()),
                     "team_median_mm": float(np.median(dt)), "team_p90_mm": float(np.percentile(dt, 90)),
                     "catamap_median_mm": float(np.median(do)), "catamap_p90_mm": float(np.percentile(do, 90))}
    return out


def load_whites(path: str | Path) -> np.ndarray:
    """The team's line pixels: rows ``column row``."""
    return np.loadtxt(path, ndmin=2)[:, :2]
