"""Starting values for the board fit: each board's pose from a model, and
the family of single-viewpoint mirrors that a board set with an unknown
mirror starts from.

A board's pose: the corners' rays from the model (:mod:`catamap.model.trace`)
nearly share one viewpoint, so they are turned into the image of a virtual
perspective camera looking along their mean direction, and OpenCV's planar
PnP (IPPE) solves it.  The board's labelling is tried in its four grid
symmetries (the mirror reverses handedness, and a detector cannot tell a
board from its half-turn); the one that reprojects best is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import yaml

from catamap.model import calibration as calib_mod
from catamap.model import project_scene, trace
from catamap.model.geometry import CalibrationLike, geometry

MIN_CORNERS = 6


@dataclass
class Pose:
    """A board's pose: camera point p = R [X, Y, 0] + t (mm)."""

    R: np.ndarray        # (3, 3)
    t_mm: np.ndarray     # (3,)
    board_mm: np.ndarray  # (N, 2) the labelling the pose belongs to
    error_px: float      # mean reprojection error at this pose


def board_points(board_mm: np.ndarray) -> np.ndarray:
    """(N, 3) board points on the plane Z = 0."""
    b = np.asarray(board_mm, dtype=np.float64)
    return np.column_stack([b, np.zeros(len(b))])


def labellings(board_mm: np.ndarray) -> list[np.ndarray]:
    """The board positions under the grid's four symmetries (identity, flip
    X, flip Y, half-turn), each (N, 2) in the corners' order."""
    b = np.asarray(board_mm, dtype=np.float64)
    lo, hi = b.min(axis=0), b.max(axis=0)
    fx = np.column_stack([lo[0] + hi[0] - b[:, 0], b[:, 1]])
    fy = np.column_stack([b[:, 0], lo[1] + hi[1] - b[:, 1]])
    return [b, fx, fy, lo + hi - b]


def _virtual_camera(d: np.ndarray) -> np.ndarray:
    """Columns e1, e2, e3 of a frame whose e3 is the rays' mean direction."""
    e3 = d.mean(axis=0)
    e3 /= np.linalg.norm(e3)
    a = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(a, e3)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(e3, e1), e3])


def _viewpoint(hit: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The point nearest (least squares) to all rays hit + s d (d unit):
    sum (I - d d^T) o = sum (I - d d^T) hit."""
    A = len(d) * np.eye(3) - d.T @ d
    b = hit.sum(axis=0) - d.T @ np.einsum("ij,ij->i", d, hit)
    return np.linalg.lstsq(A, b, rcond=None)[0]


def initial_pose(calib: CalibrationLike, corners_px: np.ndarray, board_mm: np.ndarray) -> Pose | None:
    """A board's pose for a model: virtual-perspective PnP over the grid's
    labellings.  None when the model sees fewer than six of the corners."""
    g = geometry(calib)
    c = np.asarray(corners_px, dtype=np.float64)
    st, hit, d = trace.mirror_rays_from_pixel(g, c[:, 0], c[:, 1])
    ok = st == 0
    if ok.sum() < MIN_CORNERS:
        return None
    d = d[ok] / np.linalg.norm(d[ok], axis=-1, keepdims=True)
    o = _viewpoint(hit[ok], d)
    V = _virtual_camera(d)
    local = d @ V
    if (local[:, 2] < 0.05).any():
        return None
    img = (local[:, :2] / local[:, 2:]).reshape(-1, 1, 2)
    poses = []
    for lab in labellings(board_mm):
        obj = board_points(lab[ok]).reshape(-1, 1, 3)
        found, rv, tv = cv2.solvePnP(obj, img, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
        if found:
            poses.append((V @ cv2.Rodrigues(rv)[0], o + V @ tv.ravel(), lab))
    if not poses:
        return None
    # every labelling's reprojection in one projection
    X = np.concatenate([board_points(lab) @ R.T + t for R, t, lab in poses])
    u, v, status = project_scene.pixel_from_scene_point(g, X)
    err = np.where(status == 1, np.inf, np.hypot(u - np.tile(c[:, 0], len(poses)), v - np.tile(c[:, 1], len(poses))))
    scores = np.minimum(err, 1e3).reshape(len(poses), -1).mean(axis=1)
    k = int(np.argmin(scores))     # the first of equal scores, as one labelling after another would keep
    R, t, lab = poses[k]
    return Pose(R, t, lab, float(scores[k]))


def conic_mirror(calib: calib_mod.Calibration, radius_mm: float, conic_constant: float,
                 apex_height_mm: float | None = None) -> calib_mod.Calibration:
    """``calib`` with a conic mirror of vertex radius ``radius_mm`` and conic
    constant ``conic_constant`` (its rim, axis offset kept)."""
    doc = yaml.safe_load(calib.to_yaml())
    m = doc["mirror"]
    keep = {k: m[k] for k in ("rim_radius_mm", "apex_height_mm", "axis_offset_mm")}
    if apex_height_mm is not None:
        keep["apex_height_mm"] = float(apex_height_mm)
    doc["mirror"] = {"profile": "conic", "radius_mm": float(radius_mm),
                     "conic_constant": float(conic_constant), **keep}
    return calib_mod.from_dict(doc, calib.source)


def as_conic(calib: calib_mod.Calibration) -> calib_mod.Calibration:
    """The same mirror as a conic (a hyperbolic profile converted; a conic
    returned as it is).  Other profiles have no conic form: ValueError."""
    m = calib.mirror
    if m.profile == "conic":
        return calib
    if m.profile == "hyperbolic":
        A, B = m.shape["A_mm2"], m.shape["B_mm2"]
        return conic_mirror(calib, B / math.sqrt(A), -(1.0 + B / A))
    raise ValueError(f"mirror profile {m.profile!r} has no conic form")


def conic_part(calib: calib_mod.Calibration) -> calib_mod.Calibration:
    """A conic mirror to start a fit of an unknown mirror from ``calib``'s:
    the conic itself (a hyperbolic profile converted), an even asphere's
    conic without its terms, another profile's best conic over the rim
    (least squares in sag)."""
    m = calib.mirror
    if m.profile in ("conic", "hyperbolic"):
        return as_conic(calib)
    if m.profile == "asphere":
        return conic_mirror(calib, m.shape["radius_mm"], m.shape["conic_constant"])
    from scipy.optimize import least_squares  # deferred: only a start from a tabulated mirror needs it

    r = np.linspace(0.0, m.rim_radius_mm, 64)
    z = calib.profile().sag(r)

    def residual(p):
        c, k = 1.0 / p[0], p[1]
        root = np.sqrt(np.maximum(1.0 - (1.0 + k) * c * c * r * r, 0.0))
        return c * r * r / (1.0 + root) - z

    a = max(np.polyfit(r * r, z, 2)[1], 1e-6)      # sag ~ r^2 / (2 R) near the apex
    fit = least_squares(residual, [1.0 / (2.0 * a), -1.0], bounds=([1e-3, -50.0], [1e4, 50.0]))
    return conic_mirror(calib, float(fit.x[0]), float(fit.x[1]))


def as_asphere(calib: calib_mod.Calibration, n_terms: int = 2) -> calib_mod.Calibration:
    """The mirror as an even asphere: its conic plus ``n_terms`` even terms
    from r^4 (the conic's own terms are kept; new ones start at zero)."""
    m = calib.mirror if calib.mirror.profile in ("asphere", "conic") else as_conic(calib).mirror
    doc = yaml.safe_load(calib.to_yaml())
    old = list(m.shape.get("coefficients", ()))
    doc["mirror"] = {"profile": "asphere", "radius_mm": float(m.shape["radius_mm"]),
                     "conic_constant": float(m.shape["conic_constant"]),
                     "coefficients": (old + [0.0] * n_terms)[:max(n_terms, len(old))],
                     "rim_radius_mm": m.rim_radius_mm, "apex_height_mm": m.apex_height_mm,
                     "axis_offset_mm": list(m.axis_offset_mm)}
    return calib_mod.from_dict(doc, calib.source)


def single_viewpoint_family(calib: calib_mod.Calibration, rim_px: float,
                            shapes: tuple[float, ...] = (0.5, 0.9, 1.6),
                            distances: tuple[float, ...] = (2.0, 3.2, 6.0, 15.0, 50.0)) -> list[calib_mod.Calibration]:
    """Hyperbolic mirrors with the pinhole at their outer focus (a single
    viewpoint), for the start of an unknown mirror.

    Each member has vertex radius ``shape * rim`` and apex height
    ``distance * rim`` (rim: ``calib``'s rim radius, which fixes the scale);
    its eccentricity is then e = 1 + R / mtf, and the focal length is set so
    that the rim images at ``rim_px`` (no lens correction).  The largest
    distances approach a paraboloid seen through a telecentric lens.
    """
    rim = calib.mirror.rim_radius_mm
    su = calib.camera.pixel_pitch_mm[0]
    out = []
    for s in shapes:
        for dist in distances:
            R, mtf = s * rim, dist * rim
            e = 1.0 + R / mtf
            c = conic_mirror(calib, R, -e * e, apex_height_mm=mtf)
            sag = float(c.profile().sag(np.array([rim]))[0])
            htf = rim_px * su * (mtf + sag) / rim
            out.append(c.with_values({"camera.focal_mm": htf, "lens.radial_correction": [0.0, 0.0, 0.0, 0.0]}))
    return out
