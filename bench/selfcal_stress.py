"""A stress bench that catamap's own renderer cannot flatter.

Frames (at least 40 by default):

- catamap renders of random knocks over all of MODEL.md's ranges
  (catamap.model.presets.random_knock), at random poses anywhere on the
  field, a share of them near the touch lines, the corners and the goals,
  on every built-in field, in the knocked scene, the poor-light scene, with
  JPEG at quality 70 and with double noise;
- the six frames of ``../shared/data/independent/``, from a renderer that is
  not catamap's (their own look, robot top and posts), with their true
  calibrations.

Each frame is calibrated from the frame alone with its field
(``catamap calibrate FRAME --field F``, through the library), and the map
compared with the true map: per frame the median and 95th percentile of the
error at 1, 2, 3 and 5 m, the resolution there, and the verdict; and the
median at 1 m with the true robot-centre offset put into the result (the
body is the image's only evidence of the centre: on the independent frames
the top is not centred where their truth puts the robot).  The table
at the end crosses the verdict with the true outcome:

- ``half``: the median error within half the resolution at 1, 2 and 3 m
  (the target);
- ``res``: within the resolution, not half;
- ``bad``: more than the resolution off somewhere in 1 to 3 m.

A ``good`` verdict on a ``bad`` frame is the failure that must not happen.

With ``--degrade grey,jpeg40,dark`` the renders are calibrated degraded
instead, each way in turn (grey, JPEG at quality 40, half the light), the
true map unchanged.

With ``--scale S`` the renders have S times the reference's pixels each way
(0.72: 461 x 346 px, the NuBot frames' size) and start, as the command
does for a frame of another size, from the frame alone
(``base_for_frame``); the independent frames are left out.

With ``--mirror-unknown`` every frame is calibrated as ``catamap calibrate
FRAME --field F --mirror unknown`` does: no base, the mirror's profile (conic
or even asphere) fitted with the rest.

The chain is called as the command is, with the robot top's depth below
the pinhole not given (assumed 250 mm, catamap's renderer's). With
``--top-depth`` the renders' tops lie 100 to 400 mm below the pinhole
instead, so that the renders do not flatter that assumption; with
``--body-radius`` the chain is given the top's radius (``--body-radius-mm``:
the renders' 250 mm, the other renderer's 240 mm) and reads the depth from
the body.  ``--posts-in-mirror`` stands the posts beyond the rim.

Usage: ``python bench/selfcal_stress.py [--frames N] [--seed S] [--scale S] [--degrade WAYS] [--mirror-unknown]
[--top-depth] [--body-radius] [--posts-in-mirror] [--only NAMES] [--json OUT.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from catamap.calibrate import evaluate, pipeline
from catamap.calibrate.errors import StepError
from catamap.calibrate.start import base_for_frame
from catamap.detect.errors import NoMirrorError
from catamap.detect.features import find_features
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.field import BUILTIN_FIELDS, load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import read_image

INDEPENDENT = Path(__file__).resolve().parents[2] / "shared" / "data" / "independent"
RANGES_MM = (1000.0, 2000.0, 3000.0, 5000.0)
REF = calib_mod.reference()


def _pose(rng: np.random.Generator, field, kind: str) -> dict:
    """A robot pose of ``kind`` (anywhere, touch line, corner, goal) on ``field``."""
    hx, hy = field.length_mm / 2, field.width_mm / 2
    m = 300.0      # how far inside the line the robot's centre may stand
    if kind == "touch line":
        x, y = rng.uniform(-hx, hx), rng.choice([-1, 1]) * (hy - rng.uniform(m, 2 * m))
    elif kind == "corner":
        x, y = rng.choice([-1, 1]) * (hx - rng.uniform(m, 3 * m)), rng.choice([-1, 1]) * (hy - rng.uniform(m, 3 * m))
    elif kind == "goal":
        x, y = rng.choice([-1, 1]) * (hx - rng.uniform(m, 4 * m)), rng.uniform(-1000, 1000)
    else:
        x, y = rng.uniform(-hx, hx), rng.uniform(-hy, hy)
    return {"x_mm": float(x), "y_mm": float(y), "heading_deg": float(rng.uniform(0, 360))}


LOOKS = ("knocked", "poor-light", "jpeg70", "noise x2")
POSES = ("anywhere", "touch line", "corner", "goal")


def scaled_camera(calib: calib_mod.Calibration, scale: float) -> calib_mod.Calibration:
    """The same optics seen by a sensor of ``scale`` times the pixels each way (the pitch divided by it)."""
    d = calib.to_dict()
    W, H = d["camera"]["image_size_px"]
    d["camera"]["image_size_px"] = [int(round(W * scale)), int(round(H * scale))]
    d["camera"]["pixel_pitch_mm"] = [p / scale for p in d["camera"]["pixel_pitch_mm"]]
    return calib_mod.from_dict(d, f"<{scale:g} x {calib.source}>")


TOP_DEPTHS_MM = (100.0, 400.0)   # --top-depth: the robot top's depth below the pinhole, drawn in this range


def rendered_cases(n: int, seed: int, scale: float = 1.0, posts_in_mirror: bool = False, top_depth: bool = False):
    """(name, image, true calibration, field, description) of ``n`` catamap
    renders (their sensor ``scale`` times the reference's pixels each way;
    ``posts_in_mirror``: the posts stand beyond the rim, 1.3 to 2.2 rim radii
    from the axis and 3 to 6 mm wide, and are seen in the mirror;
    ``top_depth``: the robot's top lies TOP_DEPTHS_MM below the pinhole,
    not at the 250 mm that the chain assumes)."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        field_name = BUILTIN_FIELDS[k % len(BUILTIN_FIELDS)]
        field = load_field(field_name)
        look = LOOKS[(k // len(BUILTIN_FIELDS)) % len(LOOKS)]
        kind = POSES[k % len(POSES)] if k % 3 else "anywhere"
        true = random_knock(REF, rng)
        if scale != 1.0:
            true = scaled_camera(true, scale)
        pose = _pose(rng, field, kind)
        scene = load_scene("poor-light" if look == "poor-light" else "knocked")
        changes = {"field": field_name, "pose": pose, "seed": int(rng.integers(1, 10_000))}
        if look == "jpeg70":
            changes["jpeg_quality"] = 70
        if posts_in_mirror:     # drawn apart, so that the knocks and poses are the same draw's
            prng = np.random.default_rng([seed, k, 7])
            changes["posts"] = dict(scene.posts, distance_mm=float(prng.uniform(1.3, 2.2) * true.mirror.rim_radius_mm),
                                    width_mm=float(prng.uniform(3.0, 6.0)))
        top = ""
        if top_depth:           # drawn apart too
            depth = float(np.random.default_rng([seed, k, 11]).uniform(*TOP_DEPTHS_MM))
            R, O = trace.robot_from_camera(true)
            changes["robot"] = dict(scene.robot, top_height_mm=float(-(R @ O)[2]) - depth)
            top = f", top {depth:.0f} mm below the pinhole"
        scene = scene.replace(**changes)
        desc = (f"{field_name}, {look}, {kind} ({pose['x_mm']:.0f}, {pose['y_mm']:.0f}, {pose['heading_deg']:.0f})"
                + top)
        yield f"render{k:02d}", _renderer(true, scene, 2.0 if look == "noise x2" else 1.0), field, desc


def _renderer(true, scene, noise_scale):
    """The frame and its true map, rendered when asked for (``full``: and the renderer's whole truth)."""
    def make(full=False):
        img, truth = render.render(true, scene, noise_scale=noise_scale)
        out = img, (truth["x_mm"], truth["y_mm"], truth["status"]), true
        return out + (truth,) if full else out
    return make


def independent_cases():
    """The six frames of the independent renderer, when ../shared/data is there."""
    if not INDEPENDENT.is_dir():
        return
    for i in range(6):
        png = INDEPENDENT / f"synth{i}.png"
        if not png.exists():
            continue
        yield f"indep{i}", _reader(png, INDEPENDENT / f"synth{i}.yaml"), load_field("msl2008"), \
            "independent renderer, msl2008"


def _reader(png, yaml_path):
    def make():
        true = calib_mod.load(yaml_path)
        tm = compute_map(true)
        return read_image(png), (tm.x_mm, tm.y_mm, tm.status), true
    return make


def _degraded(img: np.ndarray, how: str) -> np.ndarray:
    """The frame as a camera the bench does not render might give it:
    ``grey``, ``jpeg40`` (JPEG at quality 40), ``dark`` (half the light),
    ``warm`` (red up a quarter, blue down a quarter), ``teal`` (the carpet's
    green pulled towards blue) or ``vignette`` (0.4 of the light left in
    the corners)."""
    f = img.astype(np.float32)
    if how == "grey":
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if how == "jpeg40":
        _, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 40])
        return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    if how == "dark":
        out = f * 0.5
    elif how == "warm":
        out = f * np.array([1.25, 1.0, 0.75], np.float32)
    elif how == "teal":
        out = np.dstack([f[..., 0], 0.8 * f[..., 1] + 0.2 * f[..., 2], 0.45 * f[..., 1] + 0.55 * f[..., 2]])
    elif how == "vignette":
        H, W = img.shape[:2]
        vv, uu = np.mgrid[0:H, 0:W]
        r2 = ((uu - W / 2) ** 2 + (vv - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        out = f * (1.0 - 0.6 * r2)[..., None].astype(np.float32)
    else:
        raise ValueError(f"--degrade: expected grey, jpeg40, dark, warm, teal or vignette, got {how!r}")
    return np.clip(out, 0, 255).astype(np.uint8)


def degraded_cases(cases, ways):
    """Each case once per way of :func:`_degraded` (the true map unchanged)."""
    for name, make, field, desc in cases:
        for how in ways:
            def make_degraded(make=make, how=how):
                img, truth, true = make()
                return _degraded(img, how), truth, true
            yield f"{name}-{how}", make_degraded, field, f"{desc}, {how}"


def outcome(rows: list) -> str:
    """``half``, ``res`` or ``bad`` from the map error rows at 1, 2 and 3 m."""
    near = [r for r in rows if r["r_mm"] <= 3000.0]
    if any(not math.isfinite(r["median_mm"]) or r["median_mm"] > r["resolution_mm_per_px"] for r in near):
        return "bad"
    if all(r["median_mm"] <= 0.5 * r["resolution_mm_per_px"] for r in near):
        return "half"
    return "res"


# --body-radius: the robot top's radius that a user would measure (the other renderer's disc: data README)
BODY_RADIUS_MM = {"indep": 240.0, "render": load_scene("knocked").robot["radius_mm"]}


def run_case(name, make, field, desc, mirror_unknown: bool = False, body_radius: bool = False) -> dict:
    img, truth, true = make()
    t0 = time.perf_counter()
    radius = BODY_RADIUS_MM["indep" if name.startswith("indep") else "render"] if body_radius else None
    try:
        if mirror_unknown:      # catamap calibrate FRAME --field F --mirror unknown: no base
            res = pipeline.calibrate(img, None, compute_map=False,
                                     options=pipeline.Options(fields=(field,), mirror_unknown=True,
                                                              body_radius_mm=radius))
        else:
            # a frame of another size starts as the command does (catamap calibrate with no base)
            size = (img.shape[1], img.shape[0])
            base = REF if size == tuple(REF.image_size) else base_for_frame(size, find_features(img, None))
            # the robot top's depth not given, as on the command line
            res = pipeline.calibrate(img, base, compute_map=False,
                                     options=pipeline.Options(fields=(field,), body_radius_mm=radius))
    except (StepError, NoMirrorError) as exc:
        return {"frame": name, "desc": desc, "verdict": "error", "outcome": "error", "error": str(exc),
                "seconds": round(time.perf_counter() - t0, 2)}
    rows = evaluate.map_error_by_distance(res.calib, *truth, radii_mm=RANGES_MM)
    # the robot centre cannot be checked in the image beyond its body: the 1 m error with the true one put in
    centred = res.calib.with_values({"robot.center_offset_mm": list(true.robot.center_offset_mm)})
    c1 = evaluate.map_error_by_distance(centred, *truth, radii_mm=RANGES_MM[:1])[0]["median_mm"]
    return {"frame": name, "desc": desc, "verdict": res.verdict.status, "outcome": outcome(rows),
            "reasons": res.verdict.reasons, "seconds": round(time.perf_counter() - t0, 2),
            "errors": [{"r_m": r["r_mm"] / 1000, "median_mm": round(r["median_mm"], 1),
                        "p95_mm": round(r["p95_mm"], 1), "res_mm": round(r["resolution_mm_per_px"], 1)}
                       for r in rows],
            "true_centre_1m_median_mm": round(c1, 1), "spin": res.verdict.evidence.get("spin"),
            "centre": res.verdict.evidence.get("centre"), "robot_top": res.parameters.derived.get("robot_top"),
            "explained_near_mm": res.verdict.evidence.get("explained_near_mm"),
            "median_residual_px": res.verdict.evidence.get("median_residual_px"),
            "explained_share": res.verdict.evidence.get("explained_share"),
            "map_sigma": res.verdict.evidence.get("map_sigma"),
            "profile_spread": (res.verdict.evidence.get("determinacy") or {}).get("profile_spread"),
            "spin_error_deg": round(float(res.calib.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]), 3),
            "focal_mm": [round(float(res.calib.camera.focal_mm), 3), round(float(true.camera.focal_mm), 3)],
            "apex_height_mm": [round(float(res.calib.mirror.apex_height_mm), 1),
                               round(float(true.mirror.apex_height_mm), 1)]}


def _print_row(r: dict) -> None:
    if r["verdict"] == "error":
        print(f"{r['frame']:9s} {'error':9s} {'':5s} {r['seconds']:5.1f}s  {r['desc']}: {r['error']}")
        return
    errs = "  ".join(f"{e['median_mm']:6.1f}/{e['p95_mm']:6.1f} ({e['res_mm']:4.1f})" for e in r["errors"])
    print(f"{r['frame']:9s} {r['verdict']:9s} {r['outcome']:5s} {r['seconds']:5.1f}s  {errs}  "
          f"{r['true_centre_1m_median_mm']:6.1f}  {r['desc']}")
    if r["verdict"] != "good":
        print(f"{'':9s}   why: {'; '.join(r['reasons'])[:200]}")


def _print_table(results: list) -> dict:
    verdicts = ("good", "doubtful", "error")
    outcomes = ("half", "res", "bad", "error")
    table = {v: {o: 0 for o in outcomes} for v in verdicts}
    for r in results:
        table[r["verdict"]][r["outcome"]] += 1
    print("\nverdict \\ true outcome  " + "  ".join(f"{o:>6s}" for o in outcomes))
    for v in verdicts:
        print(f"{v:22s}  " + "  ".join(f"{table[v][o]:6d}" for o in outcomes))
    n = len(results)
    silent = table["good"]["bad"]
    half = sum(1 for r in results if r["outcome"] == "half")
    print(f"\n{n} frames: {half} within half the resolution at 1-3 m; {silent} exit 0 with a map more than "
          f"the resolution off ({100 * silent / max(n, 1):.1f} %)")
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=34, help="catamap renders (the 6 independent frames come on top)")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--json", help="also write the results as JSON")
    ap.add_argument("--only", help="comma-separated frame names to run (the others are skipped)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="render with a sensor of this many times the reference's pixels each way (0.72: 461 x 346)")
    ap.add_argument("--degrade", help="comma-separated ways to degrade the renders instead (grey, jpeg40, dark, "
                                      "warm, teal, vignette); "
                                      "the independent frames are left out")
    ap.add_argument("--posts-in-mirror", action="store_true",
                    help="render the posts beyond the rim, seen in the mirror (as the other renderer's and the real "
                         "CNC robot's)")
    ap.add_argument("--top-depth", action="store_true",
                    help=f"render the robot's top {TOP_DEPTHS_MM[0]:g} to {TOP_DEPTHS_MM[1]:g} mm below the pinhole "
                         "(the renderer's default, 250 mm, is what the chain assumes)")
    ap.add_argument("--body-radius", action="store_true",
                    help="give the chain the robot top's radius, as --body-radius-mm does (the renders' 250 mm, the "
                         "other renderer's 240 mm): the top's depth is then read from the body")
    ap.add_argument("--mirror-unknown", action="store_true",
                    help="calibrate as --mirror unknown does: no base, the mirror's profile fitted")
    args = ap.parse_args(argv)
    print("frame     verdict   true  time    median/p95 mm (resolution) at 1, 2, 3, 5 m"
          "                                   1 m, true centre")
    results = []
    only = set(args.only.split(",")) if args.only else None
    rendered = list(rendered_cases(args.frames, args.seed, args.scale, args.posts_in_mirror, args.top_depth))
    cases = (list(independent_cases()) if args.scale == 1.0 else []) + rendered
    if args.degrade:
        cases = list(degraded_cases(rendered, args.degrade.split(",")))
    for case in cases:
        if only is not None and case[0] not in only:
            continue
        r = run_case(*case, mirror_unknown=args.mirror_unknown, body_radius=args.body_radius)
        _print_row(r)
        sys.stdout.flush()
        results.append(r)
    table = _print_table(results)
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results, "table": table}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
