"""The ground truth that goes with a rendered frame, and its file.

:func:`frame_truth` gathers everything a test or a bench compares a
detector or a calibration with: the distance map and the mask, the rim, the
lens centre, the robot's centre, front and outline, the posts, the visible
line-centre points and the pose.  :func:`save_truth` and :func:`load_truth`
write and read it as ``.npz``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import project, project_scene, trace
from catamap.synth.field import Field, robot_from_field
from catamap.synth.render.labels import GROUND, MASKED_LABELS
from catamap.synth.render.shading import shade
from catamap.synth.render.world import World, front_geometry
from catamap.synth.scene import Scene
from catamap.util.fileio import InputError, write_with
from catamap.util.fit2d import ellipse_params, image_angle_deg

_STR_KEYS = ("calibration_yaml", "scene_yaml", "field_name")


def frame_truth(calib: calib_mod.Calibration, scene: Scene, field: Field, world: World, labels: np.ndarray,
                samples: int, noise_scale: float, line_step_mm: float) -> dict:
    """The truth of one rendered frame (the keys :func:`save_truth` writes).

    Parameters
    ----------
    calib, scene, field, world
        What was rendered.
    labels : (H, W) uint8
        The label of every pixel centre.
    samples : int
        Samples per pixel of the render.
    noise_scale : float
    line_step_mm : float
        Spacing of the line-centre truth points along the lines (mm).

    Returns
    -------
    dict of arrays, floats and strings (see the module docstring)
    """
    mask = (~np.isin(labels, MASKED_LABELS)).astype(np.uint8)
    dmap = compute_map(calib, mask=mask)
    rim = analysis.rim_in_image(calib)
    lens_c = np.array(analysis.lens_centre_in_image(calib))
    scene_doc = scene.to_dict()
    scene_doc["supersample"] = samples
    truth = {
        "calibration_yaml": calib.to_yaml(),
        "scene_yaml": yaml.safe_dump(scene_doc, sort_keys=False, default_flow_style=None),
        "noise_scale": float(noise_scale),
        "x_mm": dmap.x_mm, "y_mm": dmap.y_mm, "status": dmap.status,
        "mask": mask, "labels": labels.astype(np.uint8),
        "rim_center_px": np.array(rim["center_px"]), "rim_radius_px": float(rim["radius_px"]),
        "rim_ellipse": np.array(ellipse_params(rim["u"], rim["v"])),
        "rim_points_px": np.c_[rim["u"], rim["v"]],
        "lens_center_px": lens_c,
    }
    truth.update(_robot_truth(calib, scene, world))
    truth.update(_post_truth(calib, world, lens_c))
    truth.update(_line_truth(calib, field, world, mask, line_step_mm))
    truth.update({
        "pose": np.array([world.pose[0], world.pose[1], world.pose[2]]),
        "field_name": field.name,
        "line_width_mm": float(field.line_width_mm),
    })
    return truth


def top_points(world, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points of the robot's top (square to the mirror
    axis, at y = world.top_y) that the axis carries down to the robot-frame
    ground points (x_mm, y_mm)."""
    q = world.O + np.c_[x_mm, y_mm] @ world.R[:2]
    q[:, 1] = world.top_y
    return q


def _robot_truth(calib, scene, world) -> dict:
    """The robot's centre, heading and outline, on the plane of its top."""
    front_x = front_geometry(scene.robot)[2]
    outline = world.outline_points()
    pts = top_points(world, np.r_[0.0, front_x, outline[:, 0]], np.r_[0.0, 0.0, outline[:, 1]])
    pu, pv, _ = project_scene.pixel_from_scene_point(calib, pts)
    return {"robot_center_px": np.array([pu[0], pv[0]]),
            "body_outline_px": np.c_[pu[2:], pv[2:]],
            "robot_top_height_mm": float(world.top_h),
            "heading_deg": float(image_angle_deg(pu[1] - pu[0], pv[1] - pv[0]))}


def _post_truth(calib, world, lens_c) -> dict:
    """Image of each post's axis where it meets the mirror; width from its
    two edges.  Posts seen in the mirror: at the middle of the part of the
    post the mirror shows, their tops' image NaN when it is not shown."""
    if world.posts_in_mirror:
        return _mirror_post_truth(calib, world, lens_c)
    P = world.post_c
    ytop = world.post_top
    dirn = P / np.linalg.norm(P, axis=1, keepdims=True)
    perp = np.c_[-dirn[:, 1], dirn[:, 0]] * world.post_r
    pts = np.concatenate([P, P + perp, P - perp])
    pts3 = np.c_[pts[:, 0], np.full(len(pts), ytop), pts[:, 1]]
    qu, qv = project.pixel_from_camera_point(calib, pts3)
    ang = image_angle_deg(qu - lens_c[0], qv - lens_c[1])
    e1, e2 = ang[3:6], ang[6:9]
    return {"post_angles_deg": np.asarray(ang[:3], float),
            "post_widths_deg": np.asarray(np.abs((e1 - e2 + 180.0) % 360.0 - 180.0), float),
            "post_tops_px": np.c_[qu[:3], qv[:3]], "posts_in_mirror": False}


def _mirror_post_truth(calib, world, lens_c) -> dict:
    """:func:`_post_truth` for posts beyond the rim, seen in the mirror."""
    ys = np.linspace(world.post_bottom, world.post_top, 41)
    ang, width, tops = [], [], []
    for cx, cz in world.post_c:
        axis = np.c_[np.full(ys.size, cx), ys, np.full(ys.size, cz)]
        u, v, st = project_scene.pixel_from_scene_point(calib, axis)
        seen = np.flatnonzero(st == 0)
        if not seen.size:
            ang.append(np.nan), width.append(np.nan), tops.append((np.nan, np.nan))
            continue
        j = seen[seen.size // 2]
        d = np.array([cx, cz]) / np.hypot(cx, cz)
        e = np.array([[cx - d[1] * world.post_r, ys[j], cz + d[0] * world.post_r],
                      [cx + d[1] * world.post_r, ys[j], cz - d[0] * world.post_r]])
        eu, ev, _ = project_scene.pixel_from_scene_point(calib, e)
        a = image_angle_deg(np.r_[u[j], eu] - lens_c[0], np.r_[v[j], ev] - lens_c[1])
        ang.append(float(a[0]))
        width.append(float(abs((a[1] - a[2] + 180.0) % 360.0 - 180.0)))
        tops.append((u[-1], v[-1]) if st[-1] == 0 else (np.nan, np.nan))
    return {"post_angles_deg": np.asarray(ang, float), "post_widths_deg": np.asarray(width, float),
            "post_tops_px": np.asarray(tops, float), "posts_in_mirror": True}


def _line_truth(calib, field, world, mask, line_step_mm) -> dict:
    """Line-centre points that the camera really sees: the exact sub-pixel
    ray reaches the carpet, and the pixel is not masked."""
    W, H = calib.image_size
    pf = field.sample_centre_points(line_step_mm)
    xr, yr = robot_from_field(world.pose, pf[:, 0], pf[:, 1])
    lu, lv, lst = project.pixel_from_ground(calib, xr, yr)
    ok = lst == trace.VALID
    if ok.any():
        _, lab, _ = shade(world, lu[ok], lv[ok], want_rgb=False)
        vis = lab == GROUND
        iu = np.clip(np.rint(lu[ok]).astype(int), 0, W - 1)
        iv = np.clip(np.rint(lv[ok]).astype(int), 0, H - 1)
        vis &= mask[iv, iu] == 1
        ok[np.nonzero(ok)[0][~vis]] = False
    return {"line_points_px": np.c_[lu[ok], lv[ok]],
            "line_points_field_mm": pf[ok],
            "line_points_robot_mm": np.c_[xr[ok], yr[ok]]}




def save_truth(path: str | Path, truth: dict) -> None:
    """Write a truth dict as ``.npz`` (atomically; strings as 0-d arrays).

    Parameters
    ----------
    path : str or Path
    truth : dict
        As returned by :func:`catamap.synth.render.render`.
    """
    arrays = {k: np.asarray(v) for k, v in truth.items()}

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    write_with(path, write)


def load_truth(path: str | Path) -> dict:
    """Read a truth file written by :func:`save_truth`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict: strings back as ``str``, scalars as ``float``, arrays as arrays

    Raises
    ------
    InputError
        No such file, not an ``.npz``, or not a catamap truth file.
    """
    path = Path(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except Exception as exc:
        raise InputError(f"{path}: not a catamap truth file (.npz): {exc}") from None
    with npz:
        missing = [k for k in ("calibration_yaml", "scene_yaml", "mask", "line_points_px") if k not in npz.files]
        if missing:
            raise InputError(f"{path}: missing key {missing[0]!r}; not a truth file written by catamap render")
        out = {}
        for k in npz.files:
            a = npz[k]
            if k in _STR_KEYS:
                out[k] = str(a)
            elif a.ndim == 0:
                out[k] = float(a)
            else:
                out[k] = a
    return out
