"""The calibration's parameters as sliders: one control per scalar, grouped
by the file's sections, with a range that is sensible around the value.

Ranges are MODEL.md's "knocked robot" ranges widened (about twice as wide),
so that any knocked robot can be trimmed back; a value outside its range
widens the range to include it (with a margin of a quarter of the range).
Keys without a physical knock range (pixel pitch, mirror shape, rim radius)
get +-25 % (+-50 % for the shape) about the current value.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from catamap.model import mirror as mirror_mod
from catamap.util.limits import MAX_APP_VIEW_SIDE_PX, MAX_CIRCLES, MAX_GRID_LINES
from catamap.util.validate import Spec, check_value

# key (with component index) -> (low, high, step) for the reference robot.
# Why these: twice MODEL.md's knock ranges, centred on the nominal values.
KNOCK_RANGES = {
    "camera.focal_mm": (4.0, 5.2, 0.001),
    "camera.ccd_offset_mm[0]": (-0.3, 0.3, 0.0005),
    "camera.ccd_offset_mm[1]": (-0.3, 0.3, 0.0005),
    "camera.ccd_rotation_deg[0]": (-10.0, 10.0, 0.01),
    "camera.ccd_rotation_deg[1]": (-4.0, 4.0, 0.01),
    "camera.ccd_rotation_deg[2]": (-4.0, 4.0, 0.01),
    "lens.radial_correction[0]": (-0.01, 0.01, 0.00001),
    "lens.radial_correction[1]": (-0.05, 0.05, 0.0001),
    "lens.radial_correction[2]": (-0.002, 0.004, 0.00001),
    "lens.radial_correction[3]": (-0.006, 0.012, 0.00001),
    "mirror.apex_height_mm": (80.0, 140.0, 0.05),
    "mirror.axis_offset_mm[0]": (-4.0, 4.0, 0.01),
    "mirror.axis_offset_mm[1]": (-4.0, 4.0, 0.01),
    "ground.mirror_height_mm": (520.0, 840.0, 0.5),
    "ground.tilt_deg[0]": (-3.0, 3.0, 0.01),
    "ground.tilt_deg[1]": (-3.0, 3.0, 0.01),
    "robot.center_offset_mm[0]": (-40.0, 40.0, 0.1),
    "robot.center_offset_mm[1]": (-40.0, 40.0, 0.1),
}

COMPONENT_NAMES = {
    "camera.image_size_px": ("W", "H"),
    "camera.pixel_pitch_mm": ("su", "sv"),
    "camera.ccd_offset_mm": ("dx", "dz"),
    "camera.ccd_rotation_deg": ("alpha", "beta", "gamma"),
    "lens.radial_correction": ("k0", "k1", "k2", "k3"),
    "mirror.axis_offset_mm": ("mcx", "mcz"),
    "ground.tilt_deg": ("tau_x", "tau_z"),
    "robot.center_offset_mm": ("ox", "oy"),
}
SYMBOLS = {"camera.focal_mm": "htf", "mirror.apex_height_mm": "mtf", "ground.mirror_height_mm": "hmf"}

# sequences longer than this (tabulated sag profiles) are edited in the file
MAX_COMPONENTS = 8
SECTIONS = ("camera", "lens", "mirror", "ground", "robot")


def unit_of(name: str) -> str:
    """The unit a file key carries in its name (``focal_mm`` -> ``mm``)."""
    for suffix, unit in (("_mm2", "mm²"), ("_mm", "mm"), ("_deg", "deg"), ("_px", "px")):
        if name.endswith(suffix):
            return unit
    return "rad" if name == "radial_correction" else ""


def _nice_step(span: float) -> float:
    raw = span / 2000.0
    p = 10.0 ** math.floor(math.log10(raw))
    return min((m * p for m in (1, 2, 5, 10) if m * p >= raw), default=raw)


def slider_range(key: str, value: float) -> tuple[float, float, float]:
    """(low, high, step) of the slider for one scalar at ``key`` (dotted,
    with ``[i]`` for a component) whose current value is ``value``."""
    if key == "camera.ccd_rotation_deg[0]":
        # the spin is a mounting's as well as a knock's: the knock's range about the value
        lo, hi, step = KNOCK_RANGES[key]
        return (max(-180.0, value + lo), min(180.0, value + hi), step)
    if key in KNOCK_RANGES:
        lo, hi, step = KNOCK_RANGES[key]
    elif key.startswith("camera.image_size_px"):
        return (max(1.0, round(value * 0.5)), round(value * 2.0), 1.0)
    else:
        frac = 0.5 if key.startswith("mirror.") and not key.startswith("mirror.rim") else 0.25
        half = abs(value) * frac or 1.0
        lo, hi = value - half, value + half
        step = _nice_step(hi - lo)
    if value < lo or value > hi:
        margin = 0.25 * (hi - lo)
        lo, hi = min(lo, value - margin), max(hi, value + margin)
    return (lo, hi, step)


def parameter_specs(doc: dict) -> list[dict]:
    """One entry per control, in file order.

    Parameters
    ----------
    doc : dict
        A calibration document (``Calibration.to_dict()``).

    Returns
    -------
    list of dict
        ``key`` (dotted, ``[i]`` for components), ``section``, ``name``,
        ``label``, ``unit``, ``kind`` (``float``, ``int``, ``bool``,
        ``choice`` or ``fixed``), ``value`` and, for numbers, ``min``,
        ``max``, ``step``.
    """
    specs = []
    for section in SECTIONS:
        for name, value in doc[section].items():
            base = f"{section}.{name}"
            unit = unit_of(name)
            entry = {"section": section, "name": name, "unit": unit}
            if isinstance(value, bool):
                specs.append(dict(entry, key=base, label=name, kind="bool", value=value))
            elif isinstance(value, str):
                choices = [value]
                if base == "mirror.profile":
                    choices = list(mirror_mod.PROFILES)
                # a profile change needs other keys: done in the file, shown here
                specs.append(dict(entry, key=base, label=name, kind="fixed", value=value, choices=choices))
            elif isinstance(value, (list, tuple)):
                if len(value) > MAX_COMPONENTS or any(isinstance(v, (list, tuple)) for v in value):
                    specs.append(dict(entry, key=base, label=f"{name} ({len(value)} values)", kind="fixed",
                                      value=f"{len(value)} values: edit in the file"))
                    continue
                names = COMPONENT_NAMES.get(base, tuple(str(i) for i in range(len(value))))
                for i, v in enumerate(value):
                    key = f"{base}[{i}]"
                    kind = "int" if isinstance(v, int) and not isinstance(v, bool) else "float"
                    lo, hi, step = slider_range(key, float(v))
                    specs.append(dict(entry, key=key, label=f"{name}[{i}] {names[i]}", kind=kind, value=v,
                                      min=lo, max=hi, step=step))
            else:
                kind = "int" if isinstance(value, int) else "float"
                lo, hi, step = slider_range(base, float(value))
                label = f"{name} {SYMBOLS[base]}" if base in SYMBOLS else name
                specs.append(dict(entry, key=base, label=label, kind=kind, value=value, min=lo, max=hi, step=step))
    return specs


# The view options of /api/update: name -> (what it must be, default).
# Why these: the bird's-eye side is bounded by MAX_APP_VIEW_SIDE_PX, the
# grid by MAX_GRID_LINES lines and MAX_CIRCLES circles; a curve step below
# 5 mm only costs time.
OPTION_SPECS = {
    "mm_per_px": (Spec("float", None, 0.5, 1000.0, True, True), 10.0),
    "extent_mm": (Spec("float", None, 100.0, 100000.0, True, True), 6000.0),
    "grid_spacing_mm": (Spec("float", None, 0.0, 100000.0, True, True), 500.0),
    "grid_step_mm": (Spec("float", None, 5.0, 1000.0, True, True), 20.0),
    "pose_x_mm": (Spec("float", None, -100000.0, 100000.0, True, True), 0.0),
    "pose_y_mm": (Spec("float", None, -100000.0, 100000.0, True, True), 0.0),
    "pose_heading_deg": (Spec("float", None, -3600.0, 3600.0, True, True), 0.0),
    "draft": (Spec("bool"), False),
}
CIRCLE_SPEC = Spec("float", None, 0.0, 50000.0, False, True)
# Why: projecting a curve point costs about 5 us (measured, docs/decisions.md):
# 250 000 points is about 1.3 s, the page's largest default view 30 000
MAX_CURVE_SAMPLES = 250_000


class OptionError(ValueError):
    """An invalid view option (the server answers 400 with the message)."""

    def __init__(self, source: str, key: str, message: str):
        super().__init__(f"options.{key}: {message}")


def check_options(opts: object, field_name: Callable[[object], str]) -> dict:
    """The view options of /api/update, validated and bounded.

    Parameters
    ----------
    opts : dict
        As sent by the page (see ``Engine.update``).
    field_name : callable
        Checks the ``field`` option (a built-in name or a file of the
        working folder) and returns what the engine should load.

    Returns
    -------
    dict with every key of :data:`OPTION_SPECS`, ``grid_circles_mm`` (tuple)
    and ``field`` (str or None).

    Raises
    ------
    OptionError
        Naming the option; also for a view or grid past the limits.
    """
    if not isinstance(opts, dict):
        raise OptionError("", "<options>", f"expected a mapping, got {type(opts).__name__}")
    unknown = sorted(set(opts) - set(OPTION_SPECS) - {"grid_circles_mm", "field"})
    if unknown:
        raise OptionError("", unknown[0], "unknown option")
    out = {k: (check_value("", k, opts[k], spec, OptionError) if k in opts else default)
           for k, (spec, default) in OPTION_SPECS.items()}
    side = out["extent_mm"] / out["mm_per_px"]
    if side > MAX_APP_VIEW_SIDE_PX:
        raise OptionError("", "mm_per_px", f"extent_mm / mm_per_px = {side:.0f} px; expected at most "
                                            f"{MAX_APP_VIEW_SIDE_PX} px a side")
    sp = out["grid_spacing_mm"]
    if sp and out["extent_mm"] / sp > MAX_GRID_LINES:
        raise OptionError("", "grid_spacing_mm", f"{sp:g} mm gives over {MAX_GRID_LINES} lines across "
                                                 f"{out['extent_mm']:g} mm")
    circles = opts.get("grid_circles_mm", (1000.0, 2000.0))
    if not isinstance(circles, (list, tuple)) or len(circles) > MAX_CIRCLES:
        raise OptionError("", "grid_circles_mm", f"expected a list of at most {MAX_CIRCLES} radii")
    out["grid_circles_mm"] = tuple(check_value("", f"grid_circles_mm[{i}]", c, CIRCLE_SPEC, OptionError)
                                   for i, c in enumerate(circles))
    samples = _curve_samples(out["extent_mm"], sp, out["grid_circles_mm"], out["grid_step_mm"])
    if samples > MAX_CURVE_SAMPLES:
        raise OptionError("", "grid_step_mm", f"the grid would have {samples:.0f} curve points; expected at most "
                                              f"{MAX_CURVE_SAMPLES} (a larger spacing or step)")
    out["field"] = field_name(opts["field"]) if opts.get("field") else None
    return out


def _curve_samples(extent_mm: float, spacing_mm: float, circles_mm: tuple, step_mm: float) -> float:
    """Points the grid's curves are sampled at: x and y lines across the extent, and the circles."""
    lines = 2 * (extent_mm / spacing_mm + 1) if spacing_mm else 0
    return (lines * extent_mm + sum(2 * math.pi * r for r in circles_mm)) / step_mm
