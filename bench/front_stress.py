"""The robot's front and centre from the features chain, on frames catamap
did not make and on random catamap renders.

    python bench/front_stress.py            # CATAMAP_FRONT_FRAMES=4 renders per front kind

Per frame: whether a front was found (kind, significance z), the sensor
spin's error against the truth (deg), its 1-sigma from the fit, and the
robot-centre error (mm), from catamap.detect.features.find_features and
catamap.calibrate.from_features.parameters_from_features started from the
reference calibration, with the robot top assumed 250 mm below the pinhole
and, for the independent frames, also at its true height (190 mm below the
apex).

- ../shared/data/independent/synth0..5: another renderer's robot top (a disc
  r = 240 mm cut flat at 0.8 R, a 4 mm post standing in front of the flat).
  Baseline (the 30-degree-sector heuristic before this bench): spin off by
  5.35, 0.93, 1.77, 0.9, 4.55, 7.98 deg; centre up to 14 mm off.
- random knocks (catamap.model.presets.random_knock, MODEL.md's ranges) on
  the knocked scene with fronts notch, flat (posts at 0, 120, 240 deg: one
  stands in front of the flat), bump and none.  With no front, the spin is
  held at 0 and its error is the true spin itself (one frame cannot tell).
- ../shared/data/real/nubot-robot1-field-a/-b.png: a round hole, whose
  front must not be found.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate.body_plane import body_on_plane, post_exclusion, top_from_body_radius
from catamap.calibrate.from_features import parameters_from_features
from catamap.detect.features import find_features
from catamap.detect.front import Z_FRONT, fit_front
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.scene import load_scene

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
N_FRAMES = int(os.environ.get("CATAMAP_FRONT_FRAMES", "4"))
REF = calib_mod.reference()


def _read(path):
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _chain(img, top=None):
    t0 = time.perf_counter()
    feats = find_features(img, REF)
    ps, c = parameters_from_features(REF, feats, top_below_pinhole_mm=top)
    return feats, ps, c, time.perf_counter() - t0


def _row(name, feats, ps, c, true, dt):
    b = feats.body or {}
    spin = c.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]
    dc = np.subtract(c.robot.center_offset_mm, true.robot.center_offset_mm)
    sd = ps.derived.get("front", {}).get("spin_sd_deg")
    top = ps.derived.get("robot_top", {})
    print(f"{name:28s} found={str(b.get('front_found')):5s} kind={b.get('front_kind', '-'):5s} "
          f"z={b.get('front_strength', float('nan')):7.1f} spin_err={spin:+6.2f} deg "
          f"(sd {sd if sd is None else round(sd, 2)}) centre_err={float(np.hypot(*dc)):5.1f} mm "
          f"centre/100mm top={top.get('centre_mm_per_100mm', float('nan')):4.1f} mm  {dt:4.1f} s")
    return abs(spin), float(np.hypot(*dc)), bool(b.get("front_found"))


def _null(n=200):
    """The front statistic z on outlines with no front: circles (radius 120
    px, 1440 rays) with white noise of 0.3 px, or the same smoothed over 15
    rays (a correlated ripple), each with or without a 1 px ellipse (a
    second harmonic the circle base does not model)."""
    rng = np.random.default_rng(11)
    phi = np.arange(0.0, 360.0, 0.25)
    for label, corr, ell_px in (("white", False, 0.0), ("correlated", True, 0.0),
                                ("white + ellipse", False, 1.0), ("correlated + ellipse", True, 1.0)):
        zs, found = [], 0
        for _ in range(n):
            noise = rng.normal(0.0, 0.3, phi.size)
            if corr:
                noise = np.convolve(np.r_[noise, noise[:15]], np.ones(15) / np.sqrt(15), "valid")[:phi.size]
            ell = ell_px * np.cos(2 * np.radians(phi - rng.uniform(0, 180)))
            fr = fit_front(phi, 120.0 + 2.0 * np.cos(np.radians(phi)) + noise + ell, refine=False)
            zs.append(fr["front_strength"])
            found += fr["front_found"]
        q = np.quantile(zs, [0.5, 0.99])
        print(f"-- null, {label:21s} ({n} outlines): z median {q[0]:4.1f}, 99 % {q[1]:4.1f}, max {max(zs):4.1f}; "
              f"front found on {found} (Z_FRONT = {Z_FRONT})")


def _disc_centre(d):
    """Where the other renderer's disc lies: its centre on the true plane
    through the true calibration, in the robot frame (mm), beside the
    midpoint of the mirror axis's foot (-ox, -oy) and the axis's point at
    the top's height."""
    print("-- independent frames: the disc's centre through the true calibration (robot frame, mm)")
    for i in range(6):
        true = calib_mod.load(d / f"synth{i}.yaml")
        f = find_features(_read(d / f"synth{i}.png"), true)
        top = 190.0 - true.mirror.apex_height_mm
        bp = body_on_plane(true, f.body["outline_px"], top, post_exclusion(f))
        R, O = trace.robot_from_camera(true)
        mcx, mcz = true.mirror.axis_offset_mm
        ax = R @ (np.array([mcx, true.mirror.apex_height_mm - 190.0, mcz]) - O)
        mid = 0.5 * (ax[:2] - np.asarray(true.robot.center_offset_mm))
        print(f"synth{i}: disc centre ({bp['cx']:6.1f}, {bp['cy']:6.1f}), robot centre (0, 0), "
              f"midpoint of axis foot and axis at the top ({mid[0]:6.1f}, {mid[1]:6.1f}); "
              f"top from the disc's radius 240 mm: {top_from_body_radius(true, f.body['outline_px'], 240.0):.1f} "
              f"(true {top:.1f})")


def _independent():
    d = DATA / "independent"
    if not d.is_dir():
        print("../shared/data/independent is absent: skipped")
        return
    for label, top_of in (("top assumed 250 mm", lambda t: None), ("top at its true height", lambda t: 190.0 - t)):
        print(f"-- independent frames, {label}")
        spins, centres = [], []
        for i in range(6):
            true = calib_mod.load(d / f"synth{i}.yaml")
            f, ps, c, dt = _chain(_read(d / f"synth{i}.png"), top_of(true.mirror.apex_height_mm))
            s, e, _ = _row(f"synth{i}", f, ps, c, true, dt)
            spins.append(s)
            centres.append(e)
        print(f"   median |spin err| {np.median(spins):.2f} deg (max {max(spins):.2f}), "
              f"median centre err {np.median(centres):.1f} mm (max {max(centres):.1f})")
    print("-- independent frames, top from the disc's radius (240 mm) through the features' calibration")
    for i in range(6):
        true = calib_mod.load(d / f"synth{i}.yaml")
        feats = find_features(_read(d / f"synth{i}.png"), REF)
        ps, c = parameters_from_features(REF, feats, body_radius_mm=240.0)
        rt = ps.derived["robot_top"]
        dc = np.subtract(c.robot.center_offset_mm, true.robot.center_offset_mm)
        print(f"synth{i}: top {rt['top_below_pinhole_mm']:.1f} mm (true {190.0 - true.mirror.apex_height_mm:.1f}), "
              f"centre err {float(np.hypot(*dc)):.1f} mm")
    _disc_centre(d)


def _renders():
    base = load_scene("knocked")
    rng = np.random.default_rng(2026)
    for front in ("notch", "flat", "bump", "none"):
        print(f"-- catamap renders, front {front}")
        spins, centres, found = [], [], []
        for k in range(N_FRAMES):
            true = random_knock(REF, rng)
            ch = {"robot": dict(base.robot, front=front)}
            if front == "flat":
                ch["posts"] = dict(base.posts, angles_deg=[0.0, 120.0, 240.0])
            img, _ = render.render(true, base.replace(**ch))
            f, ps, c, dt = _chain(img)
            s, e, fo = _row(f"{front}{k}", f, ps, c, true, dt)
            spins.append(s)
            centres.append(e)
            found.append(fo)
        print(f"   front found {sum(found)}/{len(found)}; median |spin err| {np.median(spins):.2f} deg "
              f"(max {max(spins):.2f}), median centre err {np.median(centres):.1f} mm (max {max(centres):.1f})")


def _nubot():
    d = DATA / "real"
    if not d.is_dir():
        print("../shared/data/real is absent: skipped")
        return
    print("-- real frames (no base calibration)")
    for name in ("nubot-robot1-field-a.png", "nubot-robot1-field-b.png", "cnc-carpet-rings.png"):
        f = find_features(_read(d / name))
        b = f.body or {}
        print(f"{name:28s} found={b.get('front_found')} candidate z={b.get('front_strength', float('nan')):.1f} "
              f"runner-up z={b.get('front_runner_up_strength', float('nan')):.1f}")


def main() -> int:
    _null()
    _independent()
    _nubot()
    _renders()
    return 0


if __name__ == "__main__":
    sys.exit(main())
