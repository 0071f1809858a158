"""Scenes for the renderer: where the robot stands, what it looks like, and
how its camera delivers the picture.  A scene is a small YAML file; presets
ship in ``catamap/data/scenes`` (``reference``, ``knocked``, ``corner``,
``lab``, ``poor-light``).

File format (``scene: 1``; every section and key is optional and defaults
to the value shown; unknown keys and bad values raise :class:`SceneError`
naming the file and key)::

    scene: 1
    name: reference
    calibration: null            # null, reference, knocked or a path (CLI's CALIB wins)
    field: msl2023               # built-in field name or a field file path
    pose: {x_mm: 0, y_mm: 0, heading_deg: 0}   # robot in the field frame
    seed: 1                      # textures, surroundings and noise
    supersample: 4               # samples per pixel: 1, 4, 9, 16 (k x k grid)
    lighting: {exposure: 1.0, white_balance: [1.0, 1.0, 1.0]}
    noise: {sigma_dn: 2.5, shot_dn: 4.0}      # read noise; shot noise at full scale (8-bit DN)
    blur: {aperture_mm: 3.0, focus_mm: 112.0, base_px: 0.45}  # aperture, in-focus distance, lens softness
    vignetting: 0.35             # relative fall-off at the frame corner
    jpeg_quality: null           # 1..100 to pass the image through JPEG
    carpet: {rgb: [48, 118, 70], texture: 0.10, line_rgb: [232, 236, 230]}
    robot: {radius_mm: 250, front: flat, front_size_mm: 300, notch_depth_mm: 80,
            top_height_mm: null, rgb: [30, 30, 34]}   # null: 250 mm below the pinhole
    lens: {radius_mm: 14, top_mm: 3, rgb: [238, 238, 234]}
    posts: {angles_deg: [60, 180, 300], distance_mm: 15, width_mm: 1.2,
            bottom_mm: 6, rgb: [22, 22, 24]}
    surroundings: {wall_gap_mm: 1200, wall_height_mm: 2600, people: 14,
                   furniture: 24, floor_rgb: [120, 118, 112], wall_rgb: [215, 205, 200],
                   ceiling_rgb: [225, 225, 220]}
    mount_rgb: [14, 14, 16]      # the dark ring beyond the mirror rim
    obstacles: []                # objects on the field: [{x_mm, y_mm, size_mm: 500,
                                 #   height_mm: 800, rgb: [25, 25, 28]}, ...]

Obstacles: other robots, people, a box on the field, each a square block
``size_mm`` wide and ``height_mm`` tall centred at (x_mm, y_mm) in the field
frame, its sides along the field's axes; they hide the lines behind them.

Robot front: ``flat`` (a chord ``front_size_mm`` long), ``notch`` (a
slot ``front_size_mm`` wide and ``notch_depth_mm`` deep), ``bump`` (a block
``front_size_mm`` wide standing ``notch_depth_mm`` out of the circle) or
``none`` (a round top).

Posts: angles in the robot frame (degrees counter-clockwise from the front,
about +z), ``distance_mm`` from the mirror axis, vertical along the camera's
+Y from ``bottom_mm`` above the pinhole up to the mirror surface.
The lens body is a white cylinder of ``radius_mm`` about the lens axis, its
top ``top_mm`` above the pinhole, reaching down to the robot's top.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from catamap.synth.documents import parse_yaml
from catamap.util.fileio import InputError, read_builtin_or_path
from catamap.util.limits import MAX_SCENE_OBJECTS, MAX_SUPERSAMPLE
from catamap.util.validate import Spec, check_value

FORMAT_VERSION = 1
PRESETS = ("reference", "knocked", "corner", "lab", "poor-light")


class SceneError(InputError):
    """A scene file is invalid; the message names the file and key."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key = source, key
        super().__init__(f"{source}: {key}: {message}")


# section -> key -> (kind, default); kinds: num, pos (>0), nonneg, unit (0..1),
# rgb, rgb3f (three positive gains), str, int, opt-num, opt-int, opt-str, front, angles3
_SPEC: dict = {
    "pose": {"x_mm": ("num", 0.0), "y_mm": ("num", 0.0), "heading_deg": ("num", 0.0)},
    "lighting": {"exposure": ("pos", 1.0), "white_balance": ("gains", [1.0, 1.0, 1.0])},
    "noise": {"sigma_dn": ("nonneg", 2.5), "shot_dn": ("nonneg", 4.0)},
    "blur": {"aperture_mm": ("nonneg", 3.0), "focus_mm": ("pos", 112.0), "base_px": ("nonneg", 0.45)},
    "carpet": {"rgb": ("rgb", [48, 118, 70]), "texture": ("unit", 0.10), "line_rgb": ("rgb", [232, 236, 230])},
    "robot": {"radius_mm": ("pos", 250.0), "front": ("front", "flat"), "front_size_mm": ("pos", 300.0),
              "notch_depth_mm": ("pos", 80.0), "top_height_mm": ("opt-pos", None), "rgb": ("rgb", [30, 30, 34])},
    "lens": {"radius_mm": ("pos", 14.0), "top_mm": ("nonneg", 3.0), "rgb": ("rgb", [238, 238, 234])},
    "posts": {"angles_deg": ("angles3", [60.0, 180.0, 300.0]), "distance_mm": ("pos", 15.0),
              "width_mm": ("pos", 1.2), "bottom_mm": ("nonneg", 6.0), "rgb": ("rgb", [22, 22, 24])},
    "surroundings": {"wall_gap_mm": ("pos", 1200.0), "wall_height_mm": ("pos", 2600.0),
                     "people": ("objects", 14), "furniture": ("objects", 24),
                     "floor_rgb": ("rgb", [120, 118, 112]), "wall_rgb": ("rgb", [215, 205, 200]),
                     "ceiling_rgb": ("rgb", [225, 225, 220])},
}
_TOP = {"scene": None, "name": ("str", "scene"), "calibration": ("opt-str", None), "field": ("str", "msl2023"),
        "seed": ("count", 1), "supersample": ("supersample", 4), "vignetting": ("unit", 0.35),
        "jpeg_quality": ("opt-quality", None), "mount_rgb": ("rgb", [14, 14, 16]), "obstacles": ("obstacles", [])}
# an obstacle's keys: (kind, default; None: required)
_OBSTACLE = {"x_mm": ("num", None), "y_mm": ("num", None), "size_mm": ("pos", 500.0),
             "height_mm": ("pos", 800.0), "rgb": ("rgb", [25, 25, 28])}


@dataclass
class Scene:
    """A validated scene.  Sections are plain dicts with every key filled
    (see the module docstring); ``pose`` is (x_mm, y_mm, heading_deg)."""

    name: str
    calibration: str | None
    field: str
    pose: dict
    seed: int
    supersample: int
    lighting: dict
    noise: dict
    blur: dict
    vignetting: float
    jpeg_quality: int | None
    carpet: dict
    robot: dict
    lens: dict
    posts: dict
    surroundings: dict
    mount_rgb: list
    obstacles: list
    source: str = "<memory>"

    def pose_rad(self) -> tuple[float, float, float]:
        """(x_mm, y_mm, heading_rad) for :mod:`catamap.field`."""
        p = self.pose
        return float(p["x_mm"]), float(p["y_mm"]), math.radians(p["heading_deg"])

    def to_dict(self) -> dict:
        """The scene as a document (every key, defaults filled in)."""
        d = {"scene": FORMAT_VERSION}
        for k in ("name", "calibration", "field", "pose", "seed", "supersample", "lighting", "noise",
                  "blur", "vignetting", "jpeg_quality", "carpet", "robot", "lens", "posts",
                  "surroundings", "mount_rgb", "obstacles"):
            d[k] = copy.deepcopy(getattr(self, k))
        return d

    def to_yaml(self) -> str:
        """The scene as YAML text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)

    def replace(self, **changes) -> Scene:
        """A validated copy with top-level keys or ``section.key`` values replaced."""
        doc = self.to_dict()
        for k, v in changes.items():
            if "." in k:
                sec, key = k.split(".", 1)
                doc.setdefault(sec, {})[key] = v
            else:
                doc[k] = v
        return scene_from_dict(doc, self.source)


# the plain number kinds of _SPEC and _TOP, as shared validator specs
_NUMBERS = {"num": Spec("finite"), "pos": Spec("finite", lo=0, lo_inclusive=False),
            "opt-pos": Spec("finite", lo=0, lo_inclusive=False), "nonneg": Spec("finite", lo=0),
            "unit": Spec("finite", lo=0, hi=1), "count": Spec("whole", lo=0),
            "objects": Spec("whole", lo=0, hi=MAX_SCENE_OBJECTS)}


def _check(source, key, v, kind):
    if kind == "opt-pos" and v is None:
        return None
    if kind in _NUMBERS:
        return check_value(source, key, v, _NUMBERS[kind], SceneError)
    if kind in ("rgb", "gains", "angles3"):
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            what = {"rgb": "[r, g, b] from 0 to 255", "gains": "[r, g, b] gains > 0",
                    "angles3": "3 post angles in degrees"}[kind]
            raise SceneError(source, key, f"expected a list of 3 numbers ({what}), got {v!r}")
        out = [_check(source, f"{key}[{i}]", a, "num") for i, a in enumerate(v)]
        if kind == "rgb" and not all(0 <= a <= 255 for a in out):
            raise SceneError(source, key, f"expected colour values from 0 to 255, got {v!r}")
        if kind == "gains" and not all(a > 0 for a in out):
            raise SceneError(source, key, f"expected gains > 0, got {v!r}")
        return out
    if kind in ("str", "opt-str"):
        if kind == "opt-str" and v is None:
            return None
        if not isinstance(v, str) or not v:
            raise SceneError(source, key, f"expected a string, got {v!r}")
        return v
    if kind == "front":
        if v not in ("flat", "notch", "none", "bump"):
            raise SceneError(source, key, f"expected 'flat', 'notch', 'none' or 'bump', got {v!r}")
        return v
    if kind == "supersample":
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_SUPERSAMPLE \
                or math.isqrt(v) ** 2 != v:
            raise SceneError(source, key, f"expected samples per pixel as a square number from 1 to "
                                          f"{MAX_SUPERSAMPLE} (1, 4, 9, 16, ...), got {v!r}")
        return int(v)
    if kind == "obstacles":
        return _check_obstacles(source, key, v)
    if kind == "opt-quality":
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100:
            raise SceneError(source, key, f"expected null or a JPEG quality from 1 to 100, got {v!r}")
        return int(v)
    raise AssertionError(kind)


def _check_obstacles(source, key, v) -> list:
    """A list of obstacles (:data:`_OBSTACLE`'s keys), defaults filled in."""
    if not isinstance(v, (list, tuple)) or len(v) > MAX_SCENE_OBJECTS:
        raise SceneError(source, key, f"expected a list of at most {MAX_SCENE_OBJECTS} obstacles "
                                      f"({{x_mm, y_mm, size_mm, height_mm, rgb}}), got {v!r}")
    out = []
    for i, ob in enumerate(v):
        if not isinstance(ob, dict):
            raise SceneError(source, f"{key}[{i}]", f"expected a mapping with keys {', '.join(_OBSTACLE)}, got {ob!r}")
        bad = sorted(set(ob) - set(_OBSTACLE))
        if bad:
            raise SceneError(source, f"{key}[{i}].{bad[0]}", f"unknown key; expected one of {', '.join(_OBSTACLE)}")
        item = {}
        for k, (kind, default) in _OBSTACLE.items():
            if k not in ob and default is None:
                raise SceneError(source, f"{key}[{i}].{k}", "missing; expected a number (mm, field frame)")
            item[k] = _check(source, f"{key}[{i}].{k}", ob[k], kind) if k in ob else copy.deepcopy(default)
        out.append(item)
    return out


def scene_from_dict(doc: dict, source: str = "<memory>") -> Scene:
    """Validate a parsed scene document, fill defaults, build a :class:`Scene`."""
    if not isinstance(doc, dict):
        raise SceneError(source, "<document>", "expected a YAML mapping at the top level")
    if doc.get("scene") != FORMAT_VERSION or isinstance(doc.get("scene"), bool):
        raise SceneError(source, "scene",
                         f"expected 'scene: {FORMAT_VERSION}' (the format version), got {doc.get('scene')!r}")
    allowed = set(_TOP) | set(_SPEC)
    bad = sorted(set(doc) - allowed)
    if bad:
        raise SceneError(source, bad[0], f"unknown key; expected one of {', '.join(sorted(allowed))}")
    vals = {}
    for k, spec in _TOP.items():
        if spec is None:
            continue
        kind, default = spec
        vals[k] = _check(source, k, doc[k], kind) if k in doc else copy.deepcopy(default)
    for sec, keys in _SPEC.items():
        given = doc.get(sec, {}) or {}
        if not isinstance(given, dict):
            raise SceneError(source, sec, f"expected a mapping with keys {', '.join(keys)}, got {given!r}")
        bad = sorted(set(given) - set(keys))
        if bad:
            raise SceneError(source, f"{sec}.{bad[0]}", f"unknown key; expected one of {', '.join(keys)}")
        vals[sec] = {k: (_check(source, f"{sec}.{k}", given[k], kind) if k in given else copy.deepcopy(d))
                     for k, (kind, d) in keys.items()}
    r = vals["robot"]
    if r["front"] == "flat" and r["front_size_mm"] >= 2 * r["radius_mm"]:
        raise SceneError(source, "robot.front_size_mm",
                         f"expected a flat front narrower than the robot's diameter {2 * r['radius_mm']} mm")
    p = vals["posts"]
    if p["width_mm"] >= p["distance_mm"]:
        raise SceneError(source, "posts.width_mm", f"expected a post narrower than its distance from the axis "
                                                   f"({p['distance_mm']} mm), got {p['width_mm']}")
    return Scene(**vals, source=source)


def loads_scene(text: str, source: str = "<string>") -> Scene:
    """A scene from YAML text (SceneError naming ``source`` if invalid)."""
    return scene_from_dict(parse_yaml(text, source, SceneError), source)


def load_scene(name_or_path: Scene | str | Path) -> Scene:
    """A preset by name (``reference``, ``knocked``, ``corner``, ``lab``,
    ``poor-light``) or a scene YAML file by path."""
    if isinstance(name_or_path, Scene):
        return name_or_path
    return loads_scene(*read_builtin_or_path(name_or_path, PRESETS, "scenes", SceneError, "scene preset"))
