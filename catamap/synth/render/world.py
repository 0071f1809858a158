"""A scene placed in 3-D for one calibration (the renderer's world).

:class:`World` puts every object in its own frame: the posts that hold the
mirror (inside the rim, seen directly, or beyond it, seen in the mirror)
and the robot's top (camera frame: the top is square to the mirror
axis, as the posts stand on it; its outline is drawn in robot-frame
coordinates of its points carried along the axis to the ground), the goals as boxes
and net planes, the obstacles on the field as blocks and the room's walls,
furniture, people and lamps (field frame).  :mod:`catamap.synth.render.shading` colours what the rays meet.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.synth.field import Field
from catamap.synth.render.colour import linear_rgb
from catamap.synth.render.noise import ValueNoise
from catamap.synth.scene import Scene, SceneError

TOP_BELOW_PINHOLE_MM = 250.0  # default robot top: this far below the camera's pinhole


FRONT_CODES = {"notch": 0, "flat": 1, "none": 2, "bump": 3}


def front_geometry(robot: dict) -> tuple[int, float, float]:
    """(kind code, half-width mm, cut mm) of the robot top's front: the
    flat's chord at x = cut, the notch's bottom at x = cut (the radius less
    ``notch_depth_mm``), the bump's face at x = cut (the radius plus
    ``notch_depth_mm``); no front ("none") has cut = the radius."""
    R = robot["radius_mm"]
    half = 0.5 * robot["front_size_mm"]
    kind = robot["front"]
    cut = {"flat": math.sqrt(max(R * R - half * half, 0.0)), "notch": R - robot["notch_depth_mm"],
           "bump": R + robot["notch_depth_mm"], "none": R}[kind]
    return FRONT_CODES[kind], half, cut


class World:
    """A scene placed for one calibration: every object in its own frame.

    Parameters
    ----------
    calib : Calibration
    scene : Scene
    field : Field
        The scene's field (lines, goals, carpet size).

    Raises
    ------
    SceneError
        The robot's top is not between the ground and the pinhole, or a
        post straddles the mirror rim.
    """

    def __init__(self, calib: calib_mod.Calibration, scene: Scene, field: Field):
        self.calib, self.scene, self.field = calib, scene, field
        self.R, self.O = trace.robot_from_camera(calib)
        self.pinhole_height = float(-(self.R @ self.O)[2])
        rob = scene.robot
        default_top = self.pinhole_height - TOP_BELOW_PINHOLE_MM
        self.top_h = rob["top_height_mm"] if rob["top_height_mm"] is not None else default_top
        if not 0 < self.top_h < self.pinhole_height - 5.0:
            raise SceneError(scene.source, "robot.top_height_mm",
                             f"expected a height above 0 and below the camera's pinhole "
                             f"({self.pinhole_height:.1f} mm above the ground for {calib.source}), "
                             f"got {self.top_h:.1f}")
        # the top's plane, square to the mirror axis: camera-frame y of its points
        self.top_y = -(self.pinhole_height - self.top_h)
        self.pose = scene.pose_rad()
        self.profile = calib.profile()
        self._posts()
        rng = np.random.default_rng([scene.seed, 0])
        self.noise = ValueNoise(rng)
        self._goals()
        self._surroundings(rng)

    # -- scene parts -------------------------------------------------------
    def _posts(self):
        """The posts that hold the mirror: centres (camera x, z), radius, ends.

        Posts inside the rim stand between the lens and the mirror and are
        seen directly; posts beyond it stand on the robot's top up to the
        rim's plane (where a ring beyond the rim holds the mirror) and are
        seen only in the mirror (``posts_in_mirror``)."""
        mir, p, scene = self.calib.mirror, self.scene.posts, self.scene
        mcx, mcz = mir.axis_offset_mm
        a = np.radians(p["angles_deg"])
        # robot frame angle a (from the front, +x = camera +Z, +y = camera +X)
        self.post_c = np.c_[mcx + p["distance_mm"] * np.sin(a), mcz + p["distance_mm"] * np.cos(a)]
        self.post_r = 0.5 * p["width_mm"]
        rim = mir.rim_radius_mm
        self.posts_in_mirror = p["distance_mm"] - self.post_r > rim
        if self.posts_in_mirror:
            self.post_bottom = self.top_y
            self.post_top = mir.apex_height_mm + float(self.profile.sag(rim))
            return
        self.post_bottom = p["bottom_mm"]
        self.post_top = mir.apex_height_mm + float(self.profile.sag(p["distance_mm"]))
        if p["distance_mm"] + self.post_r > rim:
            raise SceneError(scene.source, "posts.distance_mm",
                             f"expected the posts inside the mirror rim ({rim} mm) or beyond it, "
                             f"got distance {p['distance_mm']} +- half width {self.post_r}")

    def _goals(self):
        """Axis-aligned boxes (frame) and net rectangles, field frame."""
        boxes, nets = [], []
        for g in self.field.goals:
            s, xg, yc = g["direction"], g["x_mm"], g["y_mm"]
            w, hgt, dp, p = g["width_mm"], g["height_mm"], g["depth_mm"], g["post_mm"]
            xa, xb = sorted((xg, xg + s * p))
            for side in (-1, 1):
                y0, y1 = sorted((yc + side * 0.5 * w, yc + side * (0.5 * w + p)))
                boxes.append((xa, xb, y0, y1, 0.0, hgt + p))
            boxes.append((xa, xb, yc - 0.5 * w - p, yc + 0.5 * w + p, hgt, hgt + p))
            xback = xg + s * dp
            x0, x1 = sorted((xg + s * p, xback))
            yl, yr = yc - 0.5 * w - 0.5 * p, yc + 0.5 * w + 0.5 * p
            nets.append((0, xback, yl, yr, 0.0, hgt))     # back: plane x = xback
            nets.append((1, yl, x0, x1, 0.0, hgt))        # sides: plane y = const
            nets.append((1, yr, x0, x1, 0.0, hgt))
            nets.append((2, hgt, x0, x1, yl, yr))          # roof: plane z = hgt
        self.n_goal_boxes = len(boxes)
        self.boxes = np.array(boxes + self._obstacle_boxes(), np.float64).reshape(-1, 6)
        self.nets_arr = np.array(nets, np.float64).reshape(-1, 6)

    def _obstacle_boxes(self) -> list:
        """The obstacles as axis-aligned boxes (field frame), after the goals'."""
        px, py, _ = self.pose
        reach = self.scene.robot["radius_mm"]
        out = []
        for i, ob in enumerate(self.scene.obstacles):
            h = 0.5 * ob["size_mm"]
            # the nearest point of the block to the robot's centre must lie outside its top
            dx = max(abs(ob["x_mm"] - px) - h, 0.0)
            dy = max(abs(ob["y_mm"] - py) - h, 0.0)
            if math.hypot(dx, dy) < reach:
                raise SceneError(self.scene.source, f"obstacles[{i}]",
                                 f"expected an obstacle clear of the robot (radius {reach:g} mm about "
                                 f"({px:g}, {py:g})), got a {ob['size_mm']:g} mm block at "
                                 f"({ob['x_mm']:g}, {ob['y_mm']:g})")
            out.append((ob["x_mm"] - h, ob["x_mm"] + h, ob["y_mm"] - h, ob["y_mm"] + h, 0.0, ob["height_mm"]))
        return out

    def _surroundings(self, rng):
        f, s = self.field, self.scene.surroundings
        hx, hy = f.outer_half_extent()
        self.carpet_half = (hx, hy)
        self.wall_half = (hx + s["wall_gap_mm"], hy + s["wall_gap_mm"])
        self.wall_h = s["wall_height_mm"]
        perim = 4 * (self.wall_half[0] + self.wall_half[1])
        self.perimeter = perim
        # furniture: (s0, s1, z1, rgb linear); people: (s centre, shirt, trousers)
        fur = []
        for _ in range(s["furniture"]):
            s0 = rng.uniform(0, perim)
            fur.append((s0, s0 + rng.uniform(400, 1600), rng.uniform(500, 1900),
                        linear_rgb(rng.uniform(25, 150, 3) * np.array([1.0, 0.9, 0.8]))))
        ppl = []
        for _ in range(s["people"]):
            ppl.append((rng.uniform(0, perim), linear_rgb(rng.uniform(20, 230, 3)), linear_rgb(rng.uniform(15, 90, 3)),
                        rng.uniform(0.85, 1.1)))
        lamps = rng.uniform(-1, 1, size=(8, 2)) * np.array(self.wall_half)
        self.furniture, self.people, self.lamps = fur, ppl, lamps

    def inside_outline(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether robot-frame points lie inside the robot's top outline.

        Parameters
        ----------
        x, y : ndarray, robot frame (mm)

        Returns
        -------
        ndarray of bool, the broadcast shape
        """
        r = self.scene.robot
        R = r["radius_mm"]
        inside = x * x + y * y <= R * R
        code, half, cut = front_geometry(r)
        if code == FRONT_CODES["flat"]:
            inside &= x <= cut
        elif code == FRONT_CODES["notch"]:
            inside &= ~((x > cut) & (np.abs(y) < half))
        elif code == FRONT_CODES["bump"]:
            inside |= (x > 0) & (x <= cut) & (np.abs(y) < half)
        return inside

    def outline_points(self, n: int = 720) -> np.ndarray:
        """Robot-frame points on the top's outline (for the truth).

        Parameters
        ----------
        n : int
            Points, evenly spaced in angle about the robot centre.

        Returns
        -------
        (n, 2) ndarray, x and y in mm
        """
        a = np.linspace(-np.pi, np.pi, n, endpoint=False)
        R = self.scene.robot["radius_mm"]
        rr = np.full(n, R)
        x, y = rr * np.cos(a), rr * np.sin(a)
        code, half, cut = front_geometry(self.scene.robot)
        if code == FRONT_CODES["flat"]:
            x[x > cut] = cut
        elif code == FRONT_CODES["notch"]:
            inn = (x > cut) & (np.abs(y) < half)
            x[inn] = cut
        elif code == FRONT_CODES["bump"]:
            # the rectangle's radius where it reaches beyond the circle
            with np.errstate(divide="ignore"):
                rb = np.where(np.cos(a) > 0, np.minimum(cut / np.cos(a), half / np.abs(np.sin(a))), 0.0)
            rr = np.maximum(rr, rb)
            x, y = rr * np.cos(a), rr * np.sin(a)
        return np.c_[x, y]
