"""The calibration file: one robot's camera, lens, mirror, ground and robot.

A calibration is a plain YAML document (see ``reference.yaml`` in this
package, the reference robot of MODEL.md).  Loading validates every key:
unknown keys, missing keys, wrong types, NaN and out-of-range values each
raise one :class:`CalibrationError` that names the file, the key and what was
expected.

Parameters, in file order (lengths in mm, angles in degrees in the file and
radians in code)::

    camera.image_size_px       [W, H]
    camera.pixel_pitch_mm      [su, sv]
    camera.focal_mm            htf, pinhole to sensor
    camera.flip_horizontal     bool, camera delivers mirror-flipped frames
    camera.ccd_offset_mm       [dx, dz], image centre relative to the lens axis
    camera.ccd_rotation_deg    [alpha about Y, beta about X, gamma about Z]
    lens.radial_correction     [k0, k1, k2, k3], C(theta), theta in radians
    mirror.profile             hyperbolic | conic | asphere | tabulated
    mirror.<profile keys>      see catamap.model.mirror
    mirror.rim_radius_mm       radius of the usable surface
    mirror.apex_height_mm      mtf, apex above the pinhole
    mirror.axis_offset_mm      [mcx, mcz], mirror axis from the lens axis
    ground.mirror_height_mm    hmf, mirror apex to ground along the axis
    ground.tilt_deg            [tau_x, tau_z], ground normal from mirror axis
    robot.center_offset_mm     [ox, oy], robot centre from the axis foot
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from catamap.model import mirror as mirror_mod
from catamap.model.errors import CalibrationError
from catamap.util.fileio import write_text_atomic
from catamap.util.limits import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX
from catamap.util.safeyaml import load_bounded
from catamap.util.validate import Spec, check_value

__all__ = ["FORMAT_VERSION", "CalibrationError", "Camera", "Lens", "Mirror", "Ground", "Robot", "Calibration",
           "from_dict", "loads", "load", "reference", "builtin", "load_or_reference", "BUILTIN_NAMES"]

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Camera:
    """The camera section: sensor size, pitch, focal length and CCD misalignment (mm, degrees)."""

    image_size_px: tuple[int, int] = (640, 480)
    pixel_pitch_mm: tuple[float, float] = (0.00465, 0.00465)
    focal_mm: float = 4.56
    flip_horizontal: bool = False
    ccd_offset_mm: tuple[float, float] = (0.0, 0.0)
    ccd_rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Lens:
    """The lens section: the radial correction C(theta) = k0 + k1 t + k2 t^2 + k3 t^3 (radians)."""

    radial_correction: tuple[float, float, float, float] = (0.0, 0.0, 0.001, 0.0045)


@dataclass(frozen=True)
class Mirror:
    """The mirror section: the profile, its keys (``shape``), rim, apex height and axis offset (mm)."""

    profile: str = "hyperbolic"
    # profile-specific keys, validated by catamap.model.mirror (kept in file order)
    shape: dict = field(default_factory=lambda: {"A_mm2": 1000.0, "B_mm2": 1000.0})
    rim_radius_mm: float = 35.0
    apex_height_mm: float = 110.0
    axis_offset_mm: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Ground:
    """The ground section: the apex's height above the ground and the ground's tilt (mm, degrees)."""

    mirror_height_mm: float = 680.0
    tilt_deg: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Robot:
    """The robot section: the robot centre's offset from the mirror axis's foot (mm)."""

    center_offset_mm: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Calibration:
    """A complete, validated calibration.  Immutable: use :meth:`with_values`."""

    camera: Camera = field(default_factory=Camera)
    lens: Lens = field(default_factory=Lens)
    mirror: Mirror = field(default_factory=Mirror)
    ground: Ground = field(default_factory=Ground)
    robot: Robot = field(default_factory=Robot)
    # Extra top-level sections the file carried (kept verbatim on save).
    extra: dict = field(default_factory=dict, compare=False)
    source: str = field(default="<memory>", compare=False)

    # -- derived ---------------------------------------------------------
    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) in pixels."""
        return self.camera.image_size_px

    def profile(self) -> mirror_mod.Profile:
        """The mirror's surface profile object."""
        return mirror_mod.profile_from_keys(
            self.mirror.profile, self.mirror.shape, self.source, self.mirror.rim_radius_mm
        )

    # -- flat parameter access (for fitting and the interactive tool) ----
    def get(self, key: str) -> Any:
        """Value at a dotted key, e.g. ``"camera.ccd_offset_mm"`` or
        ``"camera.ccd_offset_mm[1]"`` for one component."""
        section, name, index = _split_key(key)
        sec = getattr(self, section)
        if section == "mirror" and name in sec.shape:
            value = sec.shape[name]
        else:
            value = getattr(sec, name)
        return value if index is None else value[index]

    def with_values(self, values: dict[str, Any], validate: bool = True) -> Calibration:
        """A copy with the given dotted keys replaced (``"camera.focal_mm"``,
        ``"ground.tilt_deg[1]"``).  Validated like a file unless
        ``validate=False``, the fast path for fitting loops, which only
        checks that the keys exist."""
        if not validate:
            return self._replaced(values)
        doc = self.to_dict()
        for key, value in values.items():
            section, name, index = _split_key(key)
            if section not in doc or name not in doc[section]:
                raise CalibrationError(self.source, key, "no such parameter")
            if index is None:
                doc[section][name] = value
            else:
                seq = list(doc[section][name])
                seq[index] = value
                doc[section][name] = seq
        return from_dict(doc, self.source)

    def _replaced(self, values: dict[str, Any]) -> Calibration:
        changes: dict[str, dict[str, Any]] = {}
        for key, value in values.items():
            section, name, index = _split_key(key)
            sec = getattr(self, section, None)
            pending = changes.setdefault(section, {})
            if section == "mirror" and sec is not None and name in sec.shape:
                shape = pending.setdefault("shape", dict(sec.shape))
                if index is None:
                    shape[name] = tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else float(value)
                else:   # one of a list (the asphere's coefficients)
                    cur = list(shape[name])
                    cur[index] = float(value)
                    shape[name] = tuple(cur)
                continue
            if sec is None or not hasattr(sec, name) or name == "shape":
                raise CalibrationError(self.source, key, "no such parameter")
            if index is None:
                pending[name] = tuple(value) if isinstance(value, (list, tuple)) else value
            else:
                cur = list(pending.get(name, getattr(sec, name)))
                cur[index] = float(value)
                pending[name] = tuple(cur)
        return replace(self, **{s: replace(getattr(self, s), **c) for s, c in changes.items()})

    # -- serialisation ---------------------------------------------------
    def to_dict(self) -> dict:
        """The calibration as a plain YAML-ready document, keys in file order."""
        c, l, m, g, r = self.camera, self.lens, self.mirror, self.ground, self.robot
        doc = {
            "catamap": FORMAT_VERSION,
            "camera": {
                "image_size_px": [int(v) for v in c.image_size_px],
                "pixel_pitch_mm": [float(v) for v in c.pixel_pitch_mm],
                "focal_mm": float(c.focal_mm),
                "flip_horizontal": bool(c.flip_horizontal),
                "ccd_offset_mm": [float(v) for v in c.ccd_offset_mm],
                "ccd_rotation_deg": [float(v) for v in c.ccd_rotation_deg],
            },
            "lens": {"radial_correction": [float(v) for v in l.radial_correction]},
            "mirror": {"profile": m.profile, **_plain(m.shape),
                       "rim_radius_mm": float(m.rim_radius_mm),
                       "apex_height_mm": float(m.apex_height_mm),
                       "axis_offset_mm": [float(v) for v in m.axis_offset_mm]},
            "ground": {"mirror_height_mm": float(g.mirror_height_mm),
                       "tilt_deg": [float(v) for v in g.tilt_deg]},
            "robot": {"center_offset_mm": [float(v) for v in r.center_offset_mm]},
        }
        for k, v in self.extra.items():
            doc[k] = v
        return doc

    def to_yaml(self) -> str:
        """The calibration file's text (computed once per calibration)."""
        # cached: the geometry caches key on it, and dumping is slow next to a trace
        text = self.__dict__.get("_yaml")
        if text is None:
            text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
            object.__setattr__(self, "_yaml", text)
        return text

    def save(self, path: str | Path) -> None:
        """Write atomically (the old file is intact if anything fails)."""
        write_text_atomic(path, self.to_yaml())


def _plain(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (list, tuple)):
            out[k] = [_plain_value(x) for x in v]
        else:
            out[k] = _plain_value(v)
    return out


def _plain_value(v):
    if isinstance(v, (list, tuple)):
        return [_plain_value(x) for x in v]
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    return v


@functools.lru_cache(maxsize=1024)     # the fits split the same few keys at every evaluation
def _split_key(key: str) -> tuple[str, str, int | None]:
    index = None
    if key.endswith("]") and "[" in key:
        key, idx = key[:-1].split("[", 1)
        index = int(idx)
    if "." not in key:
        raise CalibrationError("<key>", key, "expected 'section.name'")
    section, name = key.split(".", 1)
    return section, name, index


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------

# section -> key -> what its value must be
_SPEC: dict[str, dict[str, Spec]] = {
    "camera": {
        "image_size_px": Spec("int", 2, 1, MAX_IMAGE_SIDE_PX, True, True),
        "pixel_pitch_mm": Spec("float", 2, 0.0, 1.0, False, True),
        "focal_mm": Spec("float", None, 0.0, 1000.0, False, True),
        "flip_horizontal": Spec("bool", None, None, None, True, True),
        "ccd_offset_mm": Spec("float", 2, -20.0, 20.0, True, True),
        "ccd_rotation_deg": Spec("float", 3, -180.0, 180.0, True, True),
    },
    "lens": {
        "radial_correction": Spec("float", 4, -10.0, 10.0, True, True),
    },
    "mirror": {
        "profile": Spec("str", None, None, None, True, True),
        "rim_radius_mm": Spec("float", None, 0.0, 10000.0, False, True),
        "apex_height_mm": Spec("float", None, 0.0, 10000.0, False, True),
        "axis_offset_mm": Spec("float", 2, -100.0, 100.0, True, True),
    },
    "ground": {
        "mirror_height_mm": Spec("float", None, 0.0, 100000.0, False, True),
        "tilt_deg": Spec("float", 2, -20.0, 20.0, True, True),
    },
    "robot": {
        "center_offset_mm": Spec("float", 2, -5000.0, 5000.0, True, True),
    },
}

# Why these ranges: a sensor tilt above 30 degrees or a ground tilt above 20
# degrees is not a misalignment but a different set-up, and almost always a
# value typed in the wrong unit (radians, or degrees where mm were meant).
# The spin alpha takes any angle: a camera may be mounted at any turn to the
# robot's front.
MAX_SENSOR_TILT_DEG = 30.0


def _check_sensor_tilts(source: str, rotation_deg: tuple) -> None:
    for i in (1, 2):
        if abs(rotation_deg[i]) > MAX_SENSOR_TILT_DEG:
            raise CalibrationError(source, f"camera.ccd_rotation_deg[{i}]",
                                   f"expected a sensor tilt from {-MAX_SENSOR_TILT_DEG} to {MAX_SENSOR_TILT_DEG} deg, "
                                   f"got {rotation_deg[i]!r} (the spin, [0], may take any angle from -180 to 180)")


def _check_image_area(source: str, size: tuple[int, int]) -> None:
    """Refuse a frame the maps and views could not hold (catamap.util.limits)."""
    if size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise CalibrationError(source, "camera.image_size_px",
                               f"expected at most {MAX_IMAGE_PIXELS} pixels (W x H), got {size[0]} x {size[1]}")


def from_dict(doc: Any, source: str = "<memory>") -> Calibration:
    """Validate a parsed document and build a :class:`Calibration`."""
    if not isinstance(doc, dict):
        raise CalibrationError(source, "<document>", "expected a YAML mapping at the top level")
    if "catamap" not in doc:
        raise CalibrationError(source, "catamap", "missing key; expected 'catamap: 1' (the format version)")
    if doc["catamap"] != FORMAT_VERSION or isinstance(doc["catamap"], bool):
        raise CalibrationError(source, "catamap", f"expected format version {FORMAT_VERSION}, got {doc['catamap']!r}")
    values: dict[str, dict[str, Any]] = {}
    for section, keys in _SPEC.items():
        sec = doc.get(section)
        if sec is None:
            raise CalibrationError(source, section, "missing section")
        if not isinstance(sec, dict):
            raise CalibrationError(source, section, f"expected a mapping, got {sec!r}")
        out = {}
        for key, spec in keys.items():
            if key not in sec:
                raise CalibrationError(source, f"{section}.{key}", "missing key")
            out[key] = check_value(source, f"{section}.{key}", sec[key], spec, CalibrationError)
        values[section] = out
        if section == "camera":
            _check_image_area(source, out["image_size_px"])
            _check_sensor_tilts(source, out["ccd_rotation_deg"])
        if section == "mirror":
            prof = out["profile"]
            if prof not in mirror_mod.PROFILES:
                raise CalibrationError(source, "mirror.profile",
                                       f"expected one of {', '.join(mirror_mod.PROFILES)}, got {prof!r}")
            shape_spec = mirror_mod.PROFILES[prof].KEYS
            shape = {}
            for key, spec in shape_spec.items():
                if key not in sec:
                    raise CalibrationError(source, f"mirror.{key}", f"missing key (profile {prof})")
                shape[key] = mirror_mod.check_key(source, f"mirror.{key}", sec[key], spec)
            unknown = set(sec) - set(keys) - set(shape_spec)
            out["shape"] = shape
        else:
            unknown = set(sec) - set(keys)
        if unknown:
            k = sorted(unknown)[0]
            known = list(keys) + (list(mirror_mod.PROFILES[values["mirror"]["profile"]].KEYS)
                                  if section == "mirror" else [])
            raise CalibrationError(source, f"{section}.{k}", f"unknown key; expected one of {', '.join(known)}")
    extra = {k: v for k, v in doc.items() if k not in _SPEC and k != "catamap"}
    for k, v in extra.items():
        if not isinstance(v, dict):
            raise CalibrationError(source, k, "unknown key; extra top-level sections must be mappings")
    m = values["mirror"]
    calib = Calibration(
        camera=Camera(**values["camera"]),
        lens=Lens(**values["lens"]),
        mirror=Mirror(profile=m["profile"], shape=m["shape"], rim_radius_mm=m["rim_radius_mm"],
                      apex_height_mm=m["apex_height_mm"], axis_offset_mm=m["axis_offset_mm"]),
        ground=Ground(**values["ground"]),
        robot=Robot(**values["robot"]),
        extra=extra,
        source=source,
    )
    # Whole-profile checks (a sag table that is not monotonic, a conic whose
    # surface ends before the rim, ...): the profile raises with the key.
    calib.profile()
    return calib


def loads(text: str, source: str = "<string>") -> Calibration:
    """Parse and validate a calibration from YAML ``text``; ``source`` names it in errors."""
    try:
        doc = load_bounded(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(source, "<document>", f"not valid YAML ({exc})") from None
    return from_dict(doc, source)


# The robots shipped in catamap/data: name -> (file, the source errors name).
_BUILTINS = {"reference": ("data/reference.yaml", "<reference robot>"),
             "knocked": ("data/knocked.yaml", "<knocked robot>")}
BUILTIN_NAMES = tuple(_BUILTINS)


def builtin(name: str) -> Calibration:
    """A calibration shipped with the package: ``reference`` (the reference
    robot of MODEL.md) or ``knocked`` (the renderer's knocked preset)."""
    path, source = _BUILTINS[name]
    return loads(resources.files("catamap").joinpath(path).read_text(), source)


def load(path: str | Path) -> Calibration:
    """Load and validate a calibration file.

    Parameters
    ----------
    path : str or Path
        A YAML file; the words ``reference`` and ``knocked`` (when no such
        file exists) name the built-in robots (:func:`builtin`).

    Raises
    ------
    CalibrationError
        Naming the file and the key, for any invalid or unreadable file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        if str(path) in _BUILTINS:
            return builtin(str(path))
        raise CalibrationError(str(path), "<file>",
                               f"no such file (and not a built-in: {', '.join(BUILTIN_NAMES)})") from None
    except OSError as exc:
        raise CalibrationError(str(path), "<file>", f"cannot read ({exc.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise CalibrationError(str(path), "<file>", "not a text file (expected UTF-8 YAML)") from None
    return loads(text, str(path))


def reference() -> Calibration:
    """The reference robot of MODEL.md, shipped with the package."""
    return builtin("reference")


def load_or_reference(path: str | Path | None) -> Calibration:
    """The calibration at ``path``, or the reference robot when ``path`` is None."""
    return reference() if path is None else load(path)
