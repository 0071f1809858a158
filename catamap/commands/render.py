"""``catamap render``: a synthetic camera image with its ground truth."""

from __future__ import annotations

import argparse
import math
import time

from catamap.commands.errors import CommandError
from catamap.synth import render as render_mod
from catamap.synth.field import load_field
from catamap.synth.scene import PRESETS, load_scene
from catamap.util.fileio import png_bytes
from catamap.util.options import option
from catamap.util.outputs import Outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render a synthetic camera image of a scene, with ground truth",
                       description="Render the image the robot's camera would deliver for a calibration "
                                   "and a scene (field, pose, lighting, noise, robot body, posts), and "
                                   "optionally the complete ground truth (.npz).")
    p.add_argument("calib", nargs="?", metavar="CALIB.yaml",
                   help="calibration YAML, or 'reference' / 'knocked' for the built-ins "
                        "(default: the scene's own calibration, else the reference robot)")
    p.add_argument("-o", "--output", required=True, metavar="IMAGE.png", help="image to write (PNG)")
    p.add_argument("--scene", default="reference", metavar="SCENE.yaml|PRESET",
                   help="scene file or preset: " + ", ".join(PRESETS) + " (default: reference)")
    p.add_argument("--field", metavar="FIELD", help="field name (msl2023, msl2008, lab6x4, cambada-lab) "
                                                    "or field YAML; overrides the scene's")
    p.add_argument("--pose", metavar="X_MM,Y_MM,HEADING_DEG",
                   help="robot pose in the field frame; overrides the scene's")
    p.add_argument("--truth", metavar="TRUTH.npz", help="also write the ground truth")
    p.add_argument("--seed", type=option("--seed"),
                   help="random seed (textures, surroundings, noise); overrides the scene's")
    p.add_argument("--supersample", type=option("--render-supersample"), metavar="N",
                   help="samples per pixel, a square number (1, 4, 9, 16; default: the scene's, 4)")
    p.add_argument("--noise-scale", type=option("--noise-scale"), default=1.0, metavar="K",
                   help="multiply the scene's sensor noise by K (default 1; 0 for none)")
    p.set_defaults(func=cmd_render)


def _parse_pose(text: str):
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise CommandError(f"--pose: expected X_MM,Y_MM,HEADING_DEG (three numbers), got {text!r}")
    return {"x_mm": vals[0], "y_mm": vals[1], "heading_deg": vals[2]}


def cmd_render(args: argparse.Namespace) -> int | None:
    outs = Outputs([args.calib, args.scene, args.field])
    outs.add("-o", args.output, (".png",))
    outs.add("--truth", args.truth, (".npz",))
    scene = load_scene(args.scene)
    changes = {}
    if args.field is not None:
        load_field(args.field)  # fail early with the field file's own message
        changes["field"] = args.field
    if args.pose is not None:
        changes["pose"] = _parse_pose(args.pose)
    if args.seed is not None:
        if args.seed < 0:
            raise CommandError(f"--seed: expected a whole number >= 0, got {args.seed}")
        changes["seed"] = args.seed
    if args.supersample is not None:
        changes["supersample"] = args.supersample
    if changes:
        scene = scene.replace(**changes)
    if not (math.isfinite(args.noise_scale) and args.noise_scale >= 0):
        raise CommandError(f"--noise-scale: expected a number >= 0, got {args.noise_scale}")
    # the command line's calibration wins over the scene's
    calib = (render_mod.resolve_calibration(args.calib) if args.calib
             else render_mod.scene_calibration(scene))
    t0 = time.perf_counter()
    image, truth = render_mod.render(calib, scene, noise_scale=args.noise_scale)
    dt = time.perf_counter() - t0
    outs.put(args.output, png_bytes(image))
    if args.truth:
        outs.put(args.truth, lambda tmp: render_mod.save_truth(tmp, truth))
    written = outs.commit()
    H, W = image.shape[:2]
    print(f"rendered {W} x {H} px ({scene.supersample if args.supersample is None else args.supersample} "
          f"samples/px) of scene {scene.name} on {truth['field_name']} in {dt:.2f} s; "
          f"{len(truth['line_points_px'])} line truth points; wrote {', '.join(written)}")
