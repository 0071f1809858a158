"""The ``demo`` command: the main job on the built-in default (the reference
robot's map, then a knocked robot's rendered frame calibrated from that
frame alone, with the errors against the truth and the verdict)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from catamap import calibrate
from catamap.commands.core import info_text
from catamap.maps import analysis
from catamap.maps.distance_map import compute_map, preview_rgb
from catamap.maps.export import write_lut
from catamap.model import calibration as calib_mod
from catamap.report import calibration as calibration_report
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import write_png, write_text_atomic
from catamap.util.outputs import Outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole chain on the built-in reference robot")
    p.add_argument("-o", "--output", default="catamap-demo", help="folder to write (default: catamap-demo)")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int | None:
    """The main job on the built-in default: the reference robot's map, then
    a knocked robot's rendered frame calibrated from that frame alone, with
    the errors against the truth."""
    out = Outputs().add_folder("-o", args.output)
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
    lines += ["", f"  {result.verdict.summary()}"]
    lines += ["", "  wrote knocked-camera.png, knocked-truth.npz, knocked-calibrated.yaml, knocked-map.npz, "
              "knocked-map.bin, knocked-report.html", ""]
    return lines
