"""View commands: ``birdseye`` (image, video or folder) and ``grid``."""

from __future__ import annotations

import argparse
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from catamap import views
from catamap.commands.errors import CommandError
from catamap.model import calibration as calib_mod
from catamap.synth.field import load_field
from catamap.util.fileio import InputError, png_bytes, read_image, write_png, write_with
from catamap.util.limits import MAX_GRID_LINES
from catamap.util.options import option, option_list
from catamap.util.outputs import Outputs

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("birdseye", help="the camera image re-projected onto the ground, seen from above",
                       description="Bird's-eye view in the robot frame: front at the top, left on the left, "
                                   "robot at the centre. IMAGE gives OUT.png (RGBA, transparent where no "
                                   "pixel sees the ground); a VIDEO gives a video; a folder of images gives "
                                   "a folder of PNGs, all through one precomputed remap table.")
    p.add_argument("input", metavar="IMAGE|VIDEO|DIR", help="camera image, video file or folder of images")
    p.add_argument("calib", metavar="CALIB.yaml", help="calibration file, or 'reference' for the reference robot")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.png for an image, a video file (.mp4, .avi, ...) for a video, a folder for a folder")
    p.add_argument("--mm-per-px", type=option("--mm-per-px"), default=10.0,
                   help="ground size of an output pixel (default 10)")
    p.add_argument("--extent-mm", type=option("--extent-mm"), default=6000.0,
                   help="side of the square ground area shown, robot at the centre (default 6000)")
    p.add_argument("--method", choices=("inverse", "splat"), default="inverse",
                   help="inverse: sample the image at each output pixel's projection (default); "
                        "splat: the chapter's method, camera pixels land on the ground and gaps are filled")
    p.add_argument("--mask", metavar="MASK.png", help="camera-image mask, 0 = ignore (robot body, posts)")
    p.add_argument("--robot-radius-mm", type=option("--robot-radius-mm"), default=250.0,
                   help="radius of the robot outline drawn at the centre (default 250)")
    p.add_argument("--no-annotations", action="store_true", help="do not draw the scale bar and robot outline")
    p.set_defaults(func=cmd_birdseye)

    p = sub.add_parser("grid", help="a ground grid (and field lines) drawn over the camera image",
                       description="Lines of constant x (red) and y (blue) every SPACING and circles (yellow) "
                                   "about the robot, projected into the camera image with the calibration; "
                                   "optionally a field model's lines (magenta) for a robot pose.")
    p.add_argument("image", metavar="IMAGE", help="camera image")
    p.add_argument("calib", metavar="CALIB.yaml", help="calibration file, or 'reference' for the reference robot")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png", help="PNG to write")
    p.add_argument("--spacing-mm", type=option("--spacing-mm"), default=500.0,
                   help="grid line spacing (default 500; 0: no lines)")
    p.add_argument("--circles-mm", type=option_list("--circles-mm"), default="1000,2000",
                   help="comma-separated circle radii (default 1000,2000; '' none)")
    p.add_argument("--extent-mm", type=option("--extent-mm"), default=6000.0,
                   help="side of the square the lines span (default 6000)")
    p.add_argument("--field",
                   help="field model: a built-in name (msl2023, msl2008, lab6x4, cambada-lab) or a YAML file")
    p.add_argument("--pose", metavar="X,Y,HEADING",
                   help="the robot on the field: x_mm, y_mm and heading in degrees "
                        "(counter-clockwise from the field's +x)")
    p.add_argument("--thickness", type=option("--thickness"), default=1, help="line thickness in pixels (default 1)")
    p.add_argument("--no-labels", action="store_true", help="do not write the distances")
    p.set_defaults(func=cmd_grid)


def _error(msg):
    return CommandError(msg)


def load_calibration(arg: str) -> calib_mod.Calibration:
    """A calibration file, or the reference robot for the word 'reference'."""
    return calib_mod.reference() if arg == "reference" else calib_mod.load(arg)


def _positive(value, option):
    if not (math.isfinite(value) and value > 0):
        raise _error(f"{option}: expected a positive number, got {value}")
    return value


def _view_geometry(args):
    mm = _positive(args.mm_per_px, "--mm-per-px")
    ext = _positive(args.extent_mm, "--extent-mm")
    try:
        views.output_size(mm, ext)
    except ValueError as exc:
        raise _error(f"--extent-mm / --mm-per-px: {exc}") from None
    return mm, ext


def _is_video(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() not in IMAGE_SUFFIXES


class _Renderer:
    """One frame to its bird's-eye view, through a table built once."""

    def __init__(self, calib, args, mask):
        self.calib, self.args, self.mask = calib, args, mask
        self.mm, self.ext = _view_geometry(args)
        self.table = views.birdseye_table(calib, self.mm, self.ext) if args.method == "inverse" else None

    def __call__(self, frame):
        out = views.birdseye(frame, self.calib, self.mm, self.ext, method=self.args.method,
                             table=self.table, mask=self.mask)
        if not self.args.no_annotations:
            views.draw_scale_bar_and_robot(out, self.mm, self.args.robot_radius_mm)
        return out


def _birdseye_outputs(args) -> Outputs:
    """The output of ``birdseye``, checked before any frame is computed."""
    src = Path(args.input)
    outs = Outputs([args.input, args.calib, args.mask])
    if src.is_dir():
        outs.add_folder("-o", args.output)
    else:
        outs.add("-o", args.output)
    return outs


def cmd_birdseye(args: argparse.Namespace) -> int | None:
    outs = _birdseye_outputs(args)
    calib = load_calibration(args.calib)
    src = Path(args.input)
    out = Path(args.output)
    mask = None
    if args.mask:
        mask = (read_image(args.mask, expected_size=calib.image_size, grey=True) > 0).astype(np.uint8)
    if not src.exists():
        raise InputError(f"{src}: no such file or folder")
    render = _Renderer(calib, args, mask)
    t0 = time.perf_counter()
    if src.is_dir():
        n = _birdseye_folder(src, out, calib, render)
        what = f"{n} images"
    elif _is_video(src):
        n = _birdseye_video(src, out, calib, render)
        what = f"{n} frames"
    else:
        frame = read_image(src, expected_size=calib.image_size)
        if out.suffix.lower() != ".png":
            raise _error(f"{out}: expected a .png output for an image input")
        outs.put(out, png_bytes(render(frame)))
        outs.commit()
        what = "1 image"
    dt = time.perf_counter() - t0
    n_out = views.output_size(render.mm, render.ext)
    print(f"birdseye ({args.method}) {n_out} x {n_out} px at {render.mm:g} mm/px: {what} in {dt:.2f} s; wrote {out}")


def _birdseye_folder(src: Path, out: Path, calib, render) -> int:
    files = sorted(p for p in src.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"{src}: no images in the folder (expected {', '.join(IMAGE_SUFFIXES)})")
    if out.exists() and not out.is_dir():
        raise _error(f"{out}: exists and is not a folder")
    names = [p.stem + ".png" for p in files]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(f"{src}: several images would write {sorted(dup)[0]} (same name, other suffix)")
    # write into a temporary folder beside the output, move in at the end:
    # a failure on any frame leaves nothing behind
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        for p, name in zip(files, names):
            write_png(tmp / name, render(read_image(p, expected_size=calib.image_size)))
        out.mkdir(exist_ok=True)
        for name in names:
            os.replace(tmp / name, out / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return len(files)


def _birdseye_video(src: Path, out: Path, calib, render) -> int:
    codec = VIDEO_CODECS.get(out.suffix.lower())
    if codec is None:
        raise _error(f"{out}: expected a video output ({', '.join(VIDEO_CODECS)}) for a video input")
    cap = cv2.VideoCapture(str(src))
    if not cap.isOpened():
        raise InputError(f"{src}: not a readable video or image (expected a video file, an image "
                         f"{', '.join(IMAGE_SUFFIXES)} or a folder)")
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if fps and math.isfinite(fps) and fps > 0 else 25.0
    W, H = calib.image_size
    n_out = views.output_size(render.mm, render.ext)
    count = [0]

    def write(tmp):
        vw = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*codec), fps, (n_out, n_out))
        if not vw.isOpened():
            raise _error(f"{out}: cannot write a {codec} video here")
        try:
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                if bgr.shape[1] != W or bgr.shape[0] != H:
                    raise InputError(f"{src}: frame {count[0]} is {bgr.shape[1]} x {bgr.shape[0]} px, but the "
                                     f"calibration expects {W} x {H} (camera.image_size_px)")
                rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                view = views.flatten(render(rgb))
                vw.write(cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
                count[0] += 1
        finally:
            vw.release()
        if count[0] == 0:
            raise InputError(f"{src}: no frames could be read")

    try:
        write_with(out, write)
    finally:
        cap.release()
    return count[0]


def _floats(text, option, n=None):
    try:
        vals = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise _error(f"{option}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise _error(f"{option}: expected {n} comma-separated numbers, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise _error(f"{option}: expected finite numbers, got {text!r}")
    return vals


def cmd_grid(args: argparse.Namespace) -> int | None:
    outs = Outputs([args.image, args.calib, args.field])
    outs.add("-o", args.output, (".png",))
    calib = load_calibration(args.calib)
    image = read_image(args.image, expected_size=calib.image_size)
    if not (math.isfinite(args.spacing_mm) and args.spacing_mm >= 0):
        raise _error(f"--spacing-mm: expected a number >= 0, got {args.spacing_mm}")
    ext = _positive(args.extent_mm, "--extent-mm")
    if args.spacing_mm and ext / args.spacing_mm > MAX_GRID_LINES:
        raise _error(f"--spacing-mm: {args.spacing_mm:g} mm gives over {MAX_GRID_LINES} lines across {ext:g} mm")
    circles = args.circles_mm
    if args.thickness < 1 or args.thickness > 20:
        raise _error(f"--thickness: expected 1 to 20 px, got {args.thickness}")
    field = pose = None
    if args.field or args.pose:
        if not (args.field and args.pose):
            raise _error("--field and --pose go together (the field's lines need the robot's pose on it)")

        field = load_field(args.field)
        x, y, heading_deg = _floats(args.pose, "--pose", 3)
        pose = (x, y, math.radians(heading_deg))
    if out_suffix(args.output) != ".png":
        raise _error(f"{args.output}: expected a .png output")
    out = views.grid_overlay(image, calib, spacing_mm=args.spacing_mm, circles_mm=circles, extent_mm=ext,
                             field=field, pose=pose, thickness=args.thickness, labels=not args.no_labels)
    outs.put(args.output, png_bytes(out))
    outs.commit()
    print(f"grid: {args.spacing_mm:g} mm lines, circles {', '.join(f'{r:g}' for r in circles) or 'none'} mm"
          f"{', field ' + args.field if field is not None else ''}; wrote {args.output}")


def out_suffix(path) -> str:
    return Path(path).suffix.lower()
