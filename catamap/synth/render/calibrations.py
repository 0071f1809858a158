"""The calibrations a render uses: the one a scene names, and the "plate"
calibration whose ground is the plane of the robot's top."""

from __future__ import annotations

from pathlib import Path

from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import knocked_preset
from catamap.synth.scene import Scene


def resolve_calibration(name_or_calib: calib_mod.Calibration | str | Path) -> calib_mod.Calibration:
    """A Calibration, the words ``reference`` / ``knocked``, or a YAML path.

    Parameters
    ----------
    name_or_calib : Calibration, str or Path

    Returns
    -------
    Calibration
    """
    if isinstance(name_or_calib, calib_mod.Calibration):
        return name_or_calib
    s = str(name_or_calib)
    if s == "reference":
        return calib_mod.reference()
    if s == "knocked":
        return knocked_preset()
    return calib_mod.load(s)


def scene_calibration(scene: Scene) -> calib_mod.Calibration:
    """The calibration a scene names (``reference``, ``knocked``, or a path
    relative to the scene file); the reference robot when it names none.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    Calibration
    """
    name = scene.calibration
    if name is None or name in ("reference", "knocked"):
        return resolve_calibration(name or "reference")
    path = Path(name)
    if not path.is_absolute() and not scene.source.startswith("<"):
        path = Path(scene.source).parent / path
    return resolve_calibration(path)


def plate_calibration(calib: calib_mod.Calibration, height_mm: float) -> calib_mod.Calibration:
    """The calibration whose "ground" is the plane ``height_mm`` above the
    real ground (parallel to it), with the same robot axes and a robot
    origin straight above the real one: its ``ground_from_pixel`` and
    ``pixel_from_ground`` trace onto that plane (a plane level with the
    ground; the robot's top is square to the mirror axis instead,
    catamap.synth.render.truth.top_points).

    With n the ground normal (camera frame), ex, ey the robot axes:
    hmf' = hmf - h / n_y and (ox', oy') = (ox, oy) - h (ex_y, ey_y) / n_y.

    Parameters
    ----------
    calib : Calibration
    height_mm : float
        Height of the plane above the ground (mm).

    Returns
    -------
    Calibration
    """
    R, _ = trace.robot_from_camera(calib)
    ex, ey, n = R
    h = float(height_mm)
    ox, oy = calib.robot.center_offset_mm
    return calib.with_values({
        "ground.mirror_height_mm": calib.ground.mirror_height_mm - h / n[1],
        "robot.center_offset_mm": [ox - h * ex[1] / n[1], oy - h * ey[1] / n[1]],
    })
