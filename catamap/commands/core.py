"""Core commands: map, info, trace, project, analyse, demo."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from catamap.commands.errors import CommandError
from catamap.maps.distance_map import compute_map, load_map, preview_rgb, read_mask
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.util.fileio import write_png, write_text_atomic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map", help="compute the per-pixel distance map of a calibration")
    p.add_argument("calib", help="calibration YAML")
    p.add_argument("-o", "--output", required=True, help="MAP.npz to write")
    p.add_argument("--mask", help="mask PNG (0 = ignore: status 3)")
    p.add_argument("--max-range-mm", type=float, help="status 4 beyond this ground distance")
    p.add_argument("--lut", help="also write the binary map for robot code (c/catamap_map.h)")
    p.add_argument("--preview", help="also write a colour preview PNG")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("info", help="summarise a distance map file")
    p.add_argument("map", help="MAP.npz")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("trace", help="ground points (robot frame) of pixels")
    p.add_argument("calib")
    p.add_argument("coords", nargs="+", type=float, metavar="U V", help="pixel coordinates, in pairs")
    p.add_argument("--json", action="store_true", help="one JSON object per point")
    p.set_defaults(func=cmd_trace)

    p = sub.add_parser("project", help="pixels of robot-frame ground points")
    p.add_argument("calib")
    p.add_argument("coords", nargs="+", type=float, metavar="X_MM Y_MM", help="ground points, in pairs")
    p.add_argument("--json", action="store_true", help="one JSON object per point")
    p.set_defaults(func=cmd_project)

    p = sub.add_parser("analyse", help="resolution, rim, horizon and sensitivity of a calibration")
    p.add_argument("calib", nargs="?", help="calibration YAML (default: the reference robot)")
    p.set_defaults(func=cmd_analyse)

    p = sub.add_parser("demo", help="the whole chain on the built-in reference robot")
    p.add_argument("-o", "--output", default="catamap-demo", help="folder to write (default: catamap-demo)")
    p.set_defaults(func=cmd_demo)


def _pairs(values, what):
    if len(values) % 2:

        raise CommandError(f"expected {what} in pairs, got {len(values)} numbers")
    a = np.asarray(values, dtype=float).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def _num(x):
    return None if not math.isfinite(x) else float(x)


def cmd_map(args: argparse.Namespace) -> int | None:
    from catamap.maps.export import write_lut  # deferred: start-up time

    calib = calib_mod.load(args.calib)
    mask = read_mask(args.mask, calib.image_size) if args.mask else None
    t0 = time.perf_counter()
    dmap = compute_map(calib, mask=mask, max_range_mm=args.max_range_mm)
    dt = (time.perf_counter() - t0) * 1000
    dmap.save(args.output)
    written = [args.output]
    if args.lut:
        write_lut(args.lut, dmap)
        written.append(args.lut)
    if args.preview:
        write_png(args.preview, preview_rgb(dmap))
        written.append(args.preview)
    print(f"map {dmap.shape[1]} x {dmap.shape[0]} in {dt:.1f} ms, {100 * dmap.valid.mean():.1f} % valid; "
          f"wrote {', '.join(written)}")


def info_text(dmap) -> str:
    H, W = dmap.shape
    lines = [f"size: {W} x {H} px"]
    counts = np.bincount(dmap.status.ravel(), minlength=6)
    for code in range(5):
        lines.append(f"status {code} ({trace.STATUS_NAMES[code]}): {counts[code]} px "
                     f"({100 * counts[code] / dmap.status.size:.1f} %)")
    if dmap.valid.any():
        r = dmap.r_mm[dmap.valid]
        lines.append(f"range: {r.min():.0f} to {r.max():.0f} mm")
    lines.append("resolution (mm/px), median [min .. max over azimuth]:")
    for R in (1000, 2000, 3000, 5000):
        s = dmap.resolution_at(R)
        if s["count"]:
            lines.append(f"  {R / 1000:.0f} m: {s['median']:.1f} [{s['min']:.1f} .. {s['max']:.1f}]")
        else:
            lines.append(f"  {R / 1000:.0f} m: not in view")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int | None:
    print(info_text(load_map(args.map)))


def cmd_trace(args: argparse.Namespace) -> int | None:
    calib = calib_mod.load(args.calib)
    u, v = _pairs(args.coords, "U V")
    x, y, st = trace.ground_from_pixel(calib, u, v)
    for i in range(u.size):
        r = math.hypot(x[i], y[i])
        phi = math.atan2(y[i], x[i])
        if args.json:
            print(json.dumps({"u": u[i], "v": v[i], "x_mm": _num(x[i]), "y_mm": _num(y[i]),
                              "r_mm": _num(r), "phi_rad": _num(phi), "status": int(st[i])}))
        else:
            print(f"u {u[i]:.3f} v {v[i]:.3f}: x_mm {x[i]:.2f} y_mm {y[i]:.2f} r_mm {r:.2f} "
                  f"phi_rad {phi:.5f} status {st[i]} ({trace.STATUS_NAMES[int(st[i])]})")


def cmd_project(args: argparse.Namespace) -> int | None:
    calib = calib_mod.load(args.calib)
    x, y = _pairs(args.coords, "X_MM Y_MM")
    u, v, st = project.pixel_from_ground(calib, x, y)
    for i in range(x.size):
        if args.json:
            print(json.dumps({"x_mm": x[i], "y_mm": y[i], "u": _num(u[i]), "v": _num(v[i]), "status": int(st[i])}))
        else:
            print(f"x_mm {x[i]:.2f} y_mm {y[i]:.2f}: u {u[i]:.4f} v {v[i]:.4f} "
                  f"status {st[i]} ({trace.STATUS_NAMES[int(st[i])]})")


def cmd_analyse(args: argparse.Namespace) -> int | None:
    from catamap.maps import analysis  # deferred: start-up time

    calib = calib_mod.load_or_reference(args.calib)
    print(analysis.report(calib))


def cmd_demo(args: argparse.Namespace) -> int | None:
    """The main job on the built-in default: the reference robot's map, then
    a knocked robot's rendered frame calibrated from that frame alone, with
    the errors against the truth."""
    from catamap.maps import analysis  # deferred: start-up time

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    # 1. the reference robot of MODEL.md
    calib = calib_mod.reference()
    calib.save(out / "reference.yaml")
    dmap = compute_map(calib)
    dmap.save(out / "reference-map.npz")
    write_png(out / "reference-map.png", preview_rgb(dmap))
    lines = ["catamap demo", "", "1. The reference robot of MODEL.md", "", info_text(dmap), "",
             analysis.report(calib), ""]
    # 2. a knocked robot: render its frame, calibrate from the frame alone
    lines += _demo_knocked(out)
    lines.append(f"demo took {time.perf_counter() - t_start:.1f} s (the first run includes compilation)")
    summary = "\n".join(lines)
    write_text_atomic(out / "summary.txt", summary + "\n")
    print(summary)
    print(f"\nwrote {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))


DEMO_KEYS = ("camera.focal_mm", "camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]",
             "camera.ccd_rotation_deg[0]", "camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]",
             "mirror.apex_height_mm", "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]",
             "ground.mirror_height_mm", "ground.tilt_deg[0]", "ground.tilt_deg[1]",
             "robot.center_offset_mm[0]", "robot.center_offset_mm[1]")


def _demo_knocked(out: Path) -> list[str]:
    from catamap import calibrate  # deferred: start-up time
    from catamap.maps.export import write_lut  # deferred: start-up time
    from catamap.report import calibration as calibration_report  # deferred: start-up time
    from catamap.synth import render  # deferred: start-up time
    from catamap.synth.field import load_field  # deferred: start-up time
    from catamap.synth.scene import load_scene  # deferred: start-up time

    scene = load_scene("knocked")
    true = render.resolve_calibration(scene.calibration or "knocked")
    image, truth = render.render(true, scene)
    write_png(out / "knocked-camera.png", image)
    render.save_truth(out / "knocked-truth.npz", truth)
    field = load_field(scene.field)
    base = calib_mod.reference()
    t0 = time.perf_counter()
    result = calibrate.calibrate(image, base, compute_map=True, field_model=field)
    dt = (time.perf_counter() - t0) * 1000
    found = calibrate.with_provenance(result, "knocked-camera.png", base.source)
    found.save(out / "knocked-calibrated.yaml")
    result.dmap.calibration_yaml = found.to_yaml()
    result.dmap.save(out / "knocked-map.npz")
    write_lut(out / "knocked-map.bin", result.dmap)
    _, auto_only = calibrate.parameters_from_features(base, result.features)
    errs = {name: calibrate.map_error_by_distance(c, truth["x_mm"], truth["y_mm"], truth["status"])
            for name, c in (("uncorrected (reference calibration)", base), ("automatic mode alone", auto_only),
                            ("automatic mode + field-line fit", found))}
    rep = calibration_report.build_report(result, image, "knocked-camera.png", base.source)
    rep.section("Errors against the truth (the renderer's)")
    rows = [[k, float(true.get(k)), float(auto_only.get(k)), float(found.get(k)),
             float(found.get(k)) - float(true.get(k))] for k in DEMO_KEYS]
    rep.table(["parameter", "true", "automatic mode", "with the field fit", "error"], rows)
    head = ["calibration"] + [f"{r['r_mm'] / 1000:.0f} m median / p95 mm" for r in errs[next(iter(errs))]]
    trows = [[name] + [f"{r['median_mm']:.1f} / {r['p95_mm']:.1f}" for r in rs] for name, rs in errs.items()]
    fin = errs["automatic mode + field-line fit"]
    trows.append(["resolution (mm/px) / half of it"] +
                 [f"{r['resolution_mm_per_px']:.1f} / {0.5 * r['resolution_mm_per_px']:.1f}" for r in fin])
    trows.append(["the chapter's measured errors"] + ["+-15", "+-40", "-", "+-200"])
    rep.paragraph("Distance-map error against the true map (ground-position error of every valid pixel "
                  "within 10 % of each distance):")
    rep.table(head, trows)
    rep.write(out / "knocked-report.html")
    lines = ["2. A knocked robot, calibrated from its own camera frame alone", "",
             f"scene 'knocked' on {field.name}: rendered {image.shape[1]} x {image.shape[0]} px; "
             f"automatic mode + field-line fit in {dt:.0f} ms", "",
             f"  {'parameter':<28}{'true':>10}{'auto':>10}{'fitted':>10}{'error':>10}"]
    for k, t, a, f, e in rows:
        lines.append(f"  {k:<28}{t:>10.4f}{a:>10.4f}{f:>10.4f}{e:>+10.4f}")
    radii = [f"{r['r_mm'] / 1000:.0f} m" for r in fin]
    lines += ["", "  distance-map error against the truth, median / 95th percentile (mm):",
              f"  {'calibration':<38}" + "".join(f"{name:>14}" for name in radii)]
    for name, rs in errs.items():
        lines.append(f"  {name:<38}" + "".join(f"{r['median_mm']:>7.1f} /{r['p95_mm']:>5.0f}" for r in rs))
    lines.append(f"  {'resolution mm/px':<38}" + "".join(f"{r['resolution_mm_per_px']:>14.1f}" for r in fin))
    lines.append(f"  {'the chapter: +-15 / +-40 / - / +-200 mm':<38}")
    lines += ["", "  wrote knocked-camera.png, knocked-truth.npz, knocked-calibrated.yaml, knocked-map.npz, "
              "knocked-map.bin, knocked-report.html", ""]
    return lines
