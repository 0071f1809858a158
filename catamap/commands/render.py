"""``catamap render``: a synthetic camera image with its ground truth; ``catamap render-boards``:
checkerboards seen through the mirror, with their true poses."""

from __future__ import annotations

import argparse
import math
import time

from catamap.commands.errors import CommandError
from catamap.synth import chessboard, mirror_boards
from catamap.synth import render as render_mod
from catamap.synth.field import load_field
from catamap.synth.scene import PRESETS, load_scene
from catamap.util import jsonout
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

    p = sub.add_parser("render-boards", help="render checkerboards seen through the mirror, with their true poses",
                       description="Render frames of a checkerboard held around the robot and seen in the mirror "
                                   "(every square seen, inside the image), with truth.json (the calibration, the "
                                   "board, each image's pose and true corners) and corners.json (the format of "
                                   "the OCamCalib sets, for catamap boards --corners).")
    p.add_argument("calib", metavar="CALIB.yaml", help="calibration YAML, or 'reference' / 'knocked' for the built-ins")
    p.add_argument("--board", default="7x11", help="inner corners COLSxROWS (default 7x11)")
    p.add_argument("--square-mm", type=option("--square-mm"), default=30.0, help="side of one square, mm (default 30)")
    p.add_argument("--count", type=option("--count"), default=15, help="number of images (default 15)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder for board_NN.png, truth.json and corners.json")
    p.add_argument("--seed", type=option("--seed"), default=0, help="random seed of poses and noise (default 0)")
    p.add_argument("--noise", type=option("--noise"), default=2.0, metavar="LEVEL",
                   help="sensor noise sigma in 8-bit grey levels (default 2)")
    p.add_argument("--supersample", type=option("--board-supersample"), default=6, metavar="N",
                   help="N x N jittered sub-pixel rays per pixel where a board edge may pass (default 6)")
    p.add_argument("--blur", type=option("--blur"), default=0.7, metavar="SIGMA_PX",
                   help="Gaussian lens blur sigma in pixels (default 0.7; 0 for none)")
    p.add_argument("--scene", default="reference", metavar="SCENE.yaml|PRESET",
                   help="the scene seen around the boards: " + ", ".join(PRESETS) + " (default: reference)")
    p.set_defaults(func=cmd_render_boards)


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


def cmd_render_boards(args: argparse.Namespace) -> int | None:
    try:
        cols, rows = chessboard.parse_board(args.board)
    except chessboard.BoardError as exc:
        raise CommandError(str(exc)) from None
    spec = chessboard.BoardSpec(cols, rows, float(args.square_mm))
    outs = Outputs([args.calib, args.scene])
    folder = outs.add_folder("-o", args.output)
    load_scene(args.scene)  # fail early with the scene file's own message
    calib = render_mod.resolve_calibration(args.calib)
    t0 = time.perf_counter()
    try:
        images, truth = mirror_boards.render_set(calib, spec, args.count, args.seed, args.noise, args.supersample,
                                                 args.blur, args.scene)
    except chessboard.BoardError as exc:
        raise CommandError(str(exc)) from None
    for img, e in zip(images, truth["images"]):
        outs.put(folder / e["file"], png_bytes(img))
    outs.put(folder / "truth.json", jsonout.dumps(truth, indent=1) + "\n")
    outs.put(folder / "corners.json", jsonout.dumps(mirror_boards.corners_document(truth), indent=1) + "\n")
    written = outs.commit()
    print(f"rendered {args.count} {cols}x{rows} boards ({spec.square_mm:g} mm squares) in the mirror of "
          f"{calib.source} in {time.perf_counter() - t0:.1f} s; wrote {len(written) - 2} images, truth.json "
          f"and corners.json to {args.output}")
