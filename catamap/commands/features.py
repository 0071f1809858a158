"""Commands ``features`` (rim, lens, body, heading, posts, mask from one
frame) and ``calibrate`` (the full automatic mode: features, parameters,
map and report)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from catamap.calibrate import body_plane, from_features, pipeline
from catamap.calibrate.errors import StepError
from catamap.calibrate.field_choice import builtin_fields
from catamap.calibrate.start import base_for_frame
from catamap.calibrate.unknown_mirror import warm_for_field_fits
from catamap.commands.errors import CommandError
from catamap.detect.errors import NoMirrorError
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.model import calibration as calib_mod
from catamap.report import calibration as calibration_report
from catamap.report.overlay import overlay
from catamap.synth.field import load_field
from catamap.util import jsonout, workers
from catamap.util.fileio import png_bytes, read_image
from catamap.util.options import option
from catamap.util.outputs import Outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("features", help="mirror rim, lens centre, robot body and heading, posts and mask of a frame")
    p.add_argument("image", help="camera frame (PNG, JPEG, BMP)")
    p.add_argument("--calib", help="calibration YAML: first rim guess, the frame's expected size, and image "
                                   "positions through the calibration (lens = apex image, robot centre, heading)")
    p.add_argument("-o", "--output", required=True, help="FEATURES.json to write")
    p.add_argument("--overlay", help="also write the features drawn on the frame (PNG)")
    p.add_argument("--mask", help="also write the mask PNG (255 usable, 0 ignore)")
    p.add_argument("--top-below-pinhole-mm", type=option("--top-below-pinhole-mm"),
                   help="the robot's top below the pinhole along the mirror axis (the top is square to it), mm "
                        "(default: assumed "
                        f"{body_plane.TOP_BELOW_PINHOLE_MM:g}); used with --calib")
    p.add_argument("--body-radius-mm", type=option("--body-radius-mm"),
                   help="the robot top's measured radius (its round part), mm: the top's depth is found as the "
                        "plane on which the body's outline has this radius; used with --calib")
    p.set_defaults(func=cmd_features)

    p = sub.add_parser("calibrate", help="full automatic mode: features, parameters, map and report from one frame")
    p.add_argument("image", help="camera frame (PNG, JPEG, BMP)")
    p.add_argument("more_images", nargs="*", metavar="IMAGE",
                   help="more frames of the same robot from other poses, fitted jointly with the first (needs --field)")
    p.add_argument("--base", help="base calibration YAML (default: the reference robot); keys the image "
                                  "cannot give are kept from it")
    p.add_argument("-o", "--output", required=True, help="CALIB_OUT.yaml to write")
    p.add_argument("--map", help="also write the distance map (MAP.npz), masked")
    p.add_argument("--report", help="also write an HTML report (overlay, parameters, map figures)")
    p.add_argument("--features", help="also write FEATURES.json")
    p.add_argument("--mask", help="also write the mask PNG (255 usable, 0 ignore)")
    p.add_argument("--field", help="field model (a built-in name, a field file, or `auto` to try the built-in "
                                   "fields and keep the best) for the field-line fit")
    p.add_argument("--lens-calibrated", action="store_true",
                   help="the base's focal length and radial correction come from `catamap lens`: the field-line "
                        "fit holds them")
    p.add_argument("--hold-optics", action="store_true",
                   help="the base's optics (focal length, CCD offset, sensor tilts, radial correction, mtf, "
                        "mirror-axis offset and profile) come from `catamap boards`: find only what a knock or a "
                        "new mounting moves (ground height and tilt, robot centre, spin, pose)")
    p.add_argument("--top-below-pinhole-mm", type=option("--top-below-pinhole-mm"),
                   help="the robot's top below the pinhole along the mirror axis (the top is square to it), mm "
                        "(default: assumed "
                        f"{body_plane.TOP_BELOW_PINHOLE_MM:g}; the report says how much it moves the centre)")
    p.add_argument("--body-radius-mm", type=option("--body-radius-mm"),
                   help="the robot top's measured radius (its round part), mm: the top's depth below the pinhole "
                        "is then found as the plane on which the body's outline has this radius (instead of "
                        "--top-below-pinhole-mm)")
    p.add_argument("--mirror", choices=("known", "unknown"), default="known",
                   help="known (default): the base's mirror; unknown: no base, the mirror's profile (conic or even "
                        "asphere) and everything else from the frame and the field's lines (needs --field)")
    p.add_argument("--front-deg", type=option("--front-deg"),
                   help="the robot's front in the image (image degrees, as the features' heading): the sensor "
                        "spin puts it ahead")
    p.add_argument("--heading-deg", type=option("--heading-deg"),
                   help="the robot's heading on the field in this frame (degrees; 0 faces the +x goal): the "
                        "field's lines give the spin (needs --field)")
    p.add_argument("--front-from-motion", metavar="FRAME2",
                   help="a second frame after the robot drove straight forward (at least 0.3 m): the direction "
                        "between the two fitted poses gives the front (needs --field)")
    p.add_argument("--center-offset-mm", nargs=2, metavar=("DX", "DY"), type=option("--center-offset-mm"),
                   help="the robot centre's offset from the mirror axis's foot along the robot's x (forward) and "
                        "y (left), mm, measured on the robot: taken instead of the centre of the body's outline "
                        "(which cannot show it when the top is carried by the mirror's mount)")
    p.set_defaults(func=cmd_calibrate)


def _check_top(value):
    if value is not None and not (value > 0 and np.isfinite(value)):
        raise CommandError(f"--top-below-pinhole-mm: expected a positive number of mm, got {value}")


def _find(path, img, calib):
    try:
        return find_features(img, calib)
    except NoMirrorError as exc:
        raise CommandError(f"{path}: {exc}") from None


def _check_top_once(args) -> None:
    _check_top(args.top_below_pinhole_mm)
    if args.top_below_pinhole_mm is not None and args.body_radius_mm is not None:
        raise CommandError("give the robot top's depth one way: --top-below-pinhole-mm or --body-radius-mm")


def cmd_features(args: argparse.Namespace) -> int | None:
    _check_top_once(args)
    outs = Outputs([args.image, args.calib])
    for opt, path in (("-o", args.output), ("--overlay", args.overlay), ("--mask", args.mask)):
        outs.add(opt, path)
    calib = calib_mod.load(args.calib) if args.calib else None
    img = read_image(args.image, expected_size=calib.image_size if calib else None)
    t0 = time.perf_counter()
    feats = _find(args.image, img, calib)
    ps = None
    if calib is not None:
        ps, _ = from_features.parameters_from_features(calib, feats, top_below_pinhole_mm=args.top_below_pinhole_mm,
                                                       body_radius_mm=args.body_radius_mm)
    doc = from_features.features_dict(feats, ps)
    dt = (time.perf_counter() - t0) * 1000
    mask = mask_from_features(doc["image_size_px"], doc)
    # everything computed before anything is written
    text = jsonout.dumps(doc, indent=1) + "\n"
    ov = overlay(img, feats, mask) if args.overlay else None
    outs.put(args.output, text)
    if ov is not None:
        outs.put(args.overlay, png_bytes(ov))
    if args.mask:
        outs.put(args.mask, png_bytes((mask * 255).astype(np.uint8)))
    written = outs.commit()
    rim = doc["rim"]
    print(f"rim centre ({rim['center_px'][0]:.2f}, {rim['center_px'][1]:.2f}) px radius {rim['radius_px']:.2f} px, "
          f"{len(doc['posts'])} posts, in {dt:.0f} ms; wrote {', '.join(written)}")


def calibrate_outputs(args: argparse.Namespace) -> Outputs:
    """The outputs of ``calibrate``, checked before anything is computed."""
    outs = Outputs([args.image, *args.more_images, args.base, args.field, args.front_from_motion])
    for opt in ("output", "map", "report", "features", "mask"):
        outs.add("-o" if opt == "output" else f"--{opt}", getattr(args, opt))
    return outs


class _Progress:
    """A one-line progress display on stderr, only when it is a terminal."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.on = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, step: str, fraction: float) -> None:
        if not self.on:
            return
        n = int(round(20 * max(0.0, min(1.0, fraction))))
        self.stream.write(f"\r[{'#' * n}{'.' * (20 - n)}] {100 * fraction:3.0f} % {step:<16} "
                          f"{(time.perf_counter() - self.t0):5.2f} s")
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


def _fields_of(spec: str | None) -> tuple:
    """The field models ``--field`` names: none, one, or every built-in one for ``auto``."""
    if not spec:
        return ()
    return tuple(builtin_fields()) if spec == "auto" else (load_field(spec),)


def _check_calibrate_args(args: argparse.Namespace) -> None:
    _check_top_once(args)
    if args.more_images and not args.field:
        raise CommandError("several frames are fitted jointly by the field-line fit: give --field")
    if args.lens_calibrated and not (args.field and args.base):
        raise CommandError("--lens-calibrated: the field-line fit holds the lens of the base calibration: "
                           "give --field and --base (the output of `catamap lens`)")
    given = [n for n in ("front_deg", "heading_deg", "front_from_motion") if getattr(args, n) is not None]
    if len(given) > 1:
        raise CommandError("give the robot's front one way: --" + " or --".join(g.replace("_", "-") for g in given))
    if (args.heading_deg is not None or args.front_from_motion) and not args.field:
        raise CommandError("--heading-deg and --front-from-motion need the field-line fit: give --field")
    if args.mirror == "unknown":
        if not args.field:
            raise CommandError("--mirror unknown: the mirror's shape comes from the field's lines: give --field")
        if args.base or args.lens_calibrated or args.hold_optics:
            raise CommandError("--mirror unknown takes no base: everything comes from the frame "
                               "(--base is for a robot whose mirror is known)")
    if args.hold_optics and not (args.field and args.base):
        raise CommandError("--hold-optics: the field-line fit holds the optics of the base calibration: "
                           "give --field and --base (the output of `catamap boards`)")


def _write_outputs(outs: Outputs, args, result, img, base, yaml_text) -> list:
    """Every output of ``calibrate``, computed first, then written all or none."""
    report_text = None
    if args.report:
        report_text = calibration_report.build_report(result, img, Path(args.image).name, base.source).to_html()
    feats_text = jsonout.dumps(from_features.features_dict(result.features, result.parameters), indent=1) + "\n" \
        if args.features else None
    outs.put(args.output, yaml_text)
    if args.map:
        result.dmap.calibration_yaml = yaml_text
        outs.put(args.map, result.dmap.save)
    if report_text is not None:
        outs.put(args.report, report_text)
    if feats_text is not None:
        outs.put(args.features, feats_text)
    if args.mask:
        outs.put(args.mask, png_bytes((result.mask * 255).astype(np.uint8)))
    return outs.commit()


def base_and_frame(image_path: str, base_path: str | None, mirror_unknown: bool = False):
    """The base calibration, the frame, and its features found with no
    calibration when they were needed here (else None): the base file's
    (the frame must have its size), or, with no base, the reference robot
    for a frame of its size and a start made from the frame itself for any
    other size (catamap.calibrate.start.base_for_frame; always for an
    unknown mirror)."""
    if base_path is not None:
        base = calib_mod.load(base_path)
        return base, read_image(image_path, expected_size=base.image_size), None
    img = read_image(image_path)
    size = (img.shape[1], img.shape[0])
    ref = calib_mod.reference()
    if size == tuple(ref.image_size) and not mirror_unknown:
        return ref, img, None
    feats = _find(image_path, img, None)
    return base_for_frame(size, feats), img, feats


def cmd_calibrate(args: argparse.Namespace) -> int | None:
    _check_calibrate_args(args)
    outs = calibrate_outputs(args)
    unknown = args.mirror == "unknown"
    t0 = time.perf_counter()
    if unknown:
        workers.warm(warm_for_field_fits)   # the fits are shared with it: its start-up beside the features
    base, img, feats = base_and_frame(args.image, args.base, unknown)
    size = tuple(base.image_size)
    more = [read_image(p, expected_size=size) for p in args.more_images]
    motion = read_image(args.front_from_motion, expected_size=size) if args.front_from_motion else None
    opts = pipeline.Options(fields=_fields_of(args.field), top_below_pinhole_mm=args.top_below_pinhole_mm,
                            front_deg=args.front_deg, heading_deg=args.heading_deg, motion_image=motion,
                            extra_images=tuple(more), hold_lens=args.lens_calibrated,
                            hold_optics=args.hold_optics, mirror_unknown=unknown,
                            center_offset_mm=None if args.center_offset_mm is None else tuple(args.center_offset_mm),
                            body_radius_mm=args.body_radius_mm)
    progress = _Progress()
    try:
        result = pipeline.calibrate(img, base, progress=progress, compute_map=bool(args.map or args.report),
                                    options=opts, features_uncalibrated=feats)
    except NoMirrorError as exc:
        raise CommandError(f"{args.image}: {exc}") from None
    except StepError as exc:
        raise CommandError(f"{args.image}: {exc}") from None
    out_calib = pipeline.with_provenance(result, str(args.image), base.source)
    # everything computed before anything is written
    written = _write_outputs(outs, args, result, img, base, out_calib.to_yaml())
    c = result.calib
    print(f"mtf {c.mirror.apex_height_mm:.2f} mm, CCD offset ({c.camera.ccd_offset_mm[0]:.4f}, "
          f"{c.camera.ccd_offset_mm[1]:.4f}) mm, mirror axis offset ({c.mirror.axis_offset_mm[0]:.3f}, "
          f"{c.mirror.axis_offset_mm[1]:.3f}) mm, alpha {c.camera.ccd_rotation_deg[0]:.2f} deg, robot centre "
          f"({c.robot.center_offset_mm[0]:.1f}, {c.robot.center_offset_mm[1]:.1f}) mm; "
          f"{(time.perf_counter() - t0) * 1000:.0f} ms; wrote {', '.join(written)}")
    choice = result.verdict.evidence.get("field_choice")
    if choice:
        runner = f", runner-up {choice['runner_up']} by {choice['margin']:.3f}" if choice["runner_up"] else ""
        print(f"field: {choice['best']} (lowest robust residual of {len(choice['tried'])} fields{runner})")
    return _report_verdict(result.verdict)


def _report_verdict(verdict) -> int:
    """Print the verdict (and its notes) and return the exit status: 0
    good, 3 doubtful (the calibration was written, for inspection)."""
    for note in verdict.notes:
        print(f"note: {note}")
    if verdict.ok:
        print(verdict.summary())
        return 0
    print(verdict.summary(), file=sys.stderr)
    return 3
