"""Any mirror from the frame alone (catamap.calibrate.unknown_mirror) against
a team's own calibration and against the truth.

1. Real frames: the NuBot robot-1 frames a and b of ../shared/data/real (the
   6 x 4 m lab field; only its certain lines: the outer rectangle, the
   halfway line and the 0.6 m centre circle, since the penalty areas' sizes
   are not published).  The team's radial model (distance = a tan(b rho)
   about their optical centre, found by a 10-minute genetic search) against
   ``--mirror unknown`` with no base: the team's hand-picked line pixels
   (whites.txt) near the certain lines, mapped by each, each with its own
   best pose, median distance (mm) to the nearest line; and the angle (deg)
   between the two robot frames (both: top of the image = front).  The
   frame is used as given (the line detector learns the blue-green carpet).
2. Frames with truth: catamap renders with non-reference mirrors (a conic
   and an even asphere, random knocks, random poses; supersample 1 to keep
   the bench short) and the six frames of ../shared/data/independent (a
   renderer that is not catamap's): the map error against the true map at
   1, 2 and 3 m (median mm, with the resolution there) and the time per
   frame (wall and process CPU seconds: the machine is shared).  The
   sensor spin and the robot-centre offset are the body's (or the user's)
   job, not the lines': both are given from the truth here.
3. The same frames through the whole command as a user runs it
   (``catamap calibrate FRAME --mirror unknown --field msl2008``, through
   the library: spin and centre from the body): the map error at 1, 2 and
   3 m, the verdict, and the verdict crossed with the true outcome (within
   half the resolution at 1 to 3 m, within it, beyond it).  A good verdict
   on a frame beyond the resolution is the failure that must not happen.

Run: ``PYTHONPATH=. python bench/nubot_compare.py [--no-verdicts] [--serial]`` (about four minutes;
``--serial``: no worker process beside this one, which the command line uses).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from catamap.calibrate.errors import StepError
from catamap.calibrate.evaluate import map_error_by_distance
from catamap.calibrate.pose_search import chamfer_scores, field_table
from catamap.calibrate.unknown_mirror import UnknownMirrorResult, calibrate_unknown_mirror
from catamap.detect.features import find_features
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import trace
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.field import Field, field_from_robot, load_field
from catamap.synth.scene import load_scene
from catamap.util import workers
from catamap.util.fileio import read_image

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
REAL = DATA / "real"
INDEPENDENT = DATA / "independent"
# the team's calibration of robot 1 (../shared/data/real/nubot-robot1-mirror_calib.xml)
TEAM = {"cu": 242.956393312, "cv": 241.067025704, "a_mm": 2152.00565803, "b_per_px": 0.00576246907249}
RADII_MM = (1000, 2000, 3000)


def team_ground_from_pixel(u, v) -> tuple[np.ndarray, np.ndarray]:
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


def fit_pose(x, y, field: Field, pose0, c_mm: float = 100.0) -> np.ndarray:
    """The pose that puts robot-frame points on the field's lines (bounded cost)."""
    def fun(p):
        d = field.distance_to_lines(*field_from_robot(p, x, y))
        d = np.where(np.isfinite(d), d, 1e4)
        return c_mm * d / np.sqrt(c_mm * c_mm + d * d)

    return least_squares(fun, np.asarray(pose0, float), x_scale=[100.0, 100.0, 0.05]).x


def search_pose(x, y, field: Field, n_points: int = 300) -> np.ndarray:
    """Best pose of robot-frame points (the team model's frame): the compiled
    chamfer score (catamap.calibrate.pose_search) over a 200 mm, 3 degree
    grid on ``n_points`` of them, then polished on all (bounded cost)."""
    sel = np.random.default_rng(0).choice(x.size, min(n_points, x.size), replace=False)
    xs, ys = np.ascontiguousarray(x[sel], float), np.ascontiguousarray(y[sel], float)
    table = field_table(field, 40.0)
    Xs = np.arange(-0.5 * field.length_mm, 0.5 * field.length_mm + 1e-9, 200.0)
    Ys = np.arange(-0.5 * field.width_mm, 0.5 * field.width_mm + 1e-9, 200.0)
    hs = np.radians(np.arange(0.0, 360.0, 3.0))
    out = np.empty(Xs.size * Ys.size * hs.size)
    chamfer_scores(xs, ys, np.ones_like(xs), np.full(xs.size, 150.0 ** 2), Xs, Ys, hs, table.x0, table.y0,
                   table.cell_mm, table.table, out)
    k = int(np.argmin(out))
    ij = k // hs.size
    return fit_pose(x, y, field, (Xs[ij // Ys.size], Ys[ij % Ys.size], hs[k % hs.size]))


def load_whites(path: str | Path) -> np.ndarray:
    """The team's line pixels: rows ``column row``."""
    return np.loadtxt(path, ndmin=2)[:, :2]


def frame_angle_deg(calib: calib_mod.Calibration) -> float:
    """The turn (deg) from the team's robot frame to ``calib``'s, on a ring
    of pixels at 60 % of the team's rim radius."""
    a = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    u, v = TEAM["cu"] + 140 * np.cos(a), TEAM["cv"] + 140 * np.sin(a)
    tx, ty = team_ground_from_pixel(u, v)
    x, y, st = trace.ground_from_pixel(calib, u, v)
    ok = st == 0
    return math.degrees(float(np.angle(np.mean(np.exp(1j * (np.arctan2(y[ok], x[ok]) - np.arctan2(ty[ok], tx[ok])))))))


def compare(res: UnknownMirrorResult, whites_uv: np.ndarray, pose_team, near_mm: float = 150.0) -> dict:
    """The team's pixels near the certain lines (under the team's model),
    mapped by the team's model and by catamap's fit, each with its own best
    pose: points, median line distance (mm) of each, and the frames' angle."""
    field = certain_lab_lines()
    tx, ty = team_ground_from_pixel(whites_uv[:, 0], whites_uv[:, 1])
    near = field.distance_to_lines(*field_from_robot(pose_team, tx, ty)) < near_mm
    ox, oy, st = trace.ground_from_pixel(res.calib, whites_uv[:, 0], whites_uv[:, 1])
    ok = near & (st == 0)
    tp = fit_pose(tx[ok], ty[ok], field, pose_team)
    dt = field.distance_to_lines(*field_from_robot(tp, tx[ok], ty[ok]))
    op = fit_pose(ox[ok], oy[ok], field, res.pose)
    do = field.distance_to_lines(*field_from_robot(op, ox[ok], oy[ok]))
    # a map shrunk onto a few lines scores well on the distance alone: the scale shows it
    scale = float(np.median(np.hypot(ox[ok], oy[ok])) / np.median(np.hypot(tx[ok], ty[ok])))
    return {"points": int(ok.sum()), "team_median_mm": float(np.median(dt)),
            "catamap_median_mm": float(np.median(do)), "scale_vs_team": scale,
            "frame_angle_deg": frame_angle_deg(res.calib), "median_px": res.fit.cost_px["median_px"]}


def nubot_rows(tags: tuple = ("a", "b")) -> list[dict]:
    """Part 1 of the module docstring, one row per NuBot frame (``tags``)."""
    whites = load_whites(REAL / "nubot-robot1-whites.txt")
    pose_team = search_pose(*team_ground_from_pixel(whites[:, 0], whites[:, 1]), certain_lab_lines())
    rows = []
    for tag in tags:
        img = read_image(REAL / f"nubot-robot1-field-{tag}.png")
        t0 = time.perf_counter()
        try:
            res = calibrate_unknown_mirror(img, certain_lab_lines(), features=find_features(img, None, body=False))
        except StepError as exc:
            rows.append({"frame": f"nubot-{tag}", "error": str(exc), "s": time.perf_counter() - t0})
            continue
        row = {"frame": f"nubot-{tag}", "s": time.perf_counter() - t0, "profile": res.profile,
               "search_cost": res.search["best_cost"], "runner_up": res.search["runner_up_cost"]}
        row.update(compare(res, whites, pose_team))
        rows.append(row)
    return rows


def _mirror(kind: str) -> dict:
    if kind == "conic":
        return {"profile": "conic", "radius_mm": 40.0, "conic_constant": -1.6}
    return {"profile": "asphere", "radius_mm": 35.0, "conic_constant": -1.8, "coefficients": [5e-7, 0.0]}


def rendered_cases(n: int, seed: int = 7) -> list[tuple[str, calib_mod.Calibration, object]]:
    """Renders' (name, true calibration, scene): non-reference mirrors,
    random knocks, random poses anywhere on the MSL 2008 field."""
    rng = np.random.default_rng(seed)
    scene = load_scene("knocked").replace(field="msl2008")
    out = []
    for k in range(n):
        kind = ("conic", "asphere")[k % 2]
        d = random_knock(calib_mod.reference(), rng).to_dict()
        d["mirror"] = {**_mirror(kind), "rim_radius_mm": 35.0, "apex_height_mm": d["mirror"]["apex_height_mm"],
                       "axis_offset_mm": d["mirror"]["axis_offset_mm"]}
        pose = {"pose.x_mm": float(rng.uniform(-8000, 8000)), "pose.y_mm": float(rng.uniform(-5000, 5000)),
                "pose.heading_deg": float(rng.uniform(-180, 180))}
        out.append((f"render-{kind}{k}", calib_mod.from_dict(d, f"<{kind} {k}>"), scene.replace(seed=k, **pose)))
    return out


def truth_row(name: str, img: np.ndarray, true: calib_mod.Calibration, field: Field) -> dict:
    """Map error at RADII_MM of ``--mirror unknown`` on a frame with its true calibration."""
    tm = compute_map(true)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = calibrate_unknown_mirror(img, field, spin_deg=true.camera.ccd_rotation_deg[0])
    except StepError as exc:
        return {"frame": name, "error": str(exc), "s": time.perf_counter() - t0}
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    est = res.calib.with_values({"robot.center_offset_mm": list(true.robot.center_offset_mm)})
    err = map_error_by_distance(est, tm.x_mm, tm.y_mm, tm.status, radii_mm=RADII_MM)
    return {"frame": name, "s": dt, "cpu_s": cpu, "profile": res.profile, "search_cost": res.search["best_cost"],
            "runner_up": res.search["runner_up_cost"], "median_px": res.fit.cost_px["median_px"],
            **{f"e{r['r_mm'] // 1000}m": r["median_mm"] for r in err},
            **{f"res{r['r_mm'] // 1000}m": r["resolution_mm_per_px"] for r in err}}


def frames_with_truth(n_renders: int):
    """(name, image, true calibration, field) of part 2's frames: the renders, then the independent ones."""
    for name, true, scene in rendered_cases(n_renders):
        img, _ = render.render(true, scene, supersample=1)
        yield name, img, true, load_field(scene.field)
    if INDEPENDENT.exists():
        for k in range(6):
            yield (f"independent{k}", read_image(INDEPENDENT / f"synth{k}.png"),
                   calib_mod.load(INDEPENDENT / f"synth{k}.yaml"), load_field("msl2008"))


def truth_rows(n_renders: int) -> list[dict]:
    """Part 2 of the module docstring."""
    return [truth_row(*f) for f in frames_with_truth(n_renders)]


def verdict_row(name: str, img: np.ndarray, true: calib_mod.Calibration, field: Field) -> dict:
    """Part 3 of the module docstring for one frame."""
    from catamap.calibrate.pipeline import Options, calibrate

    t0 = time.perf_counter()
    try:
        res = calibrate(img, None, compute_map=False, options=Options(fields=(field,), mirror_unknown=True))
    except StepError as exc:
        return {"frame": name, "verdict": "error", "why": str(exc), "s": time.perf_counter() - t0}
    dt = time.perf_counter() - t0
    tm = compute_map(true)
    err = map_error_by_distance(res.calib, tm.x_mm, tm.y_mm, tm.status, radii_mm=RADII_MM)
    ratio = max(r["median_mm"] / r["resolution_mm_per_px"] for r in err)
    outcome = "half" if ratio <= 0.5 else ("res" if ratio <= 1.0 else "bad")
    why = "" if res.verdict.ok else res.verdict.reasons[0][:70]
    return {"frame": name, "s": dt, **{f"e{r['r_mm'] // 1000}m": r["median_mm"] for r in err},
            "res1m": err[0]["resolution_mm_per_px"], "outcome": outcome,
            "verdict": "good" if res.verdict.ok else "doubtful", "why": why}


def verdict_rows(n_renders: int) -> list[dict]:
    """Part 3 of the module docstring."""
    return [verdict_row(*f) for f in frames_with_truth(n_renders)]


def _print(rows: list[dict], cols: list[str]) -> None:
    print(" | ".join(f"{c:>14}" for c in cols))
    for r in rows:
        if "error" in r:
            print(f"{r['frame']:>14} | failed in {r['s']:.1f} s: {r['error']}")
            continue
        cells = [r.get(c, "") for c in cols]
        print(" | ".join(f"{c:>14.3g}" if isinstance(c, float) else f"{c!s:>14}" for c in cells))


def main() -> None:
    """Print both tables (the frames present)."""
    if "--serial" not in sys.argv:
        workers.enable()        # as the command does: the fits shared with a worker process
    print(f"fits {'in this process alone' if '--serial' in sys.argv else 'shared with a worker process'}")
    if (REAL / "nubot-robot1-field-a.png").exists():
        print("NuBot robot 1, team's pixels near the certain lines: median distance (mm) to the lines")
        _print(nubot_rows(), ["frame", "points", "team_median_mm", "catamap_median_mm", "scale_vs_team",
                              "frame_angle_deg", "median_px", "profile", "search_cost", "runner_up", "s"])
    print("\nMap error against the truth (median mm; resolution mm/px), spin and centre offset from the truth")
    rows = truth_rows(int(os.environ.get("CATAMAP_BENCH_RENDERS", "4")))
    _print(rows, ["frame", "e1m", "res1m", "e2m", "res2m", "e3m", "res3m", "profile", "median_px", "search_cost",
                  "runner_up", "s", "cpu_s"])
    print(json.dumps(rows, default=float))
    if "--no-verdicts" in sys.argv:
        return
    print("\nThe whole command (spin and centre from the body): map error (median mm), verdict")
    vrows = verdict_rows(int(os.environ.get("CATAMAP_BENCH_RENDERS", "4")))
    _print(vrows, ["frame", "e1m", "res1m", "e2m", "e3m", "outcome", "verdict", "s", "why"])
    print("\nverdict \\ outcome     half       res       bad")
    for v in ("good", "doubtful", "error"):
        print(f"{v:>17} " + " ".join(f"{sum(r['verdict'] == v and r.get('outcome') == o for r in vrows):>9}"
                                     for o in ("half", "res", "bad")))


if __name__ == "__main__":
    main()
