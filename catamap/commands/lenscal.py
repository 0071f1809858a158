"""Lens commands: ``render-chessboard`` (boards through the bare lens, with
their truth) and ``lens`` (calibrate htf, the principal point and C(theta)
from chessboard images)."""

from __future__ import annotations

import argparse
import time

from catamap.calibrate import lens as lenscal
from catamap.commands.errors import CommandError
from catamap.model import calibration as calib_mod
from catamap.report import lens as lens_report
from catamap.synth import chessboard
from catamap.util import jsonout
from catamap.util.fileio import png_bytes
from catamap.util.options import option
from catamap.util.outputs import Outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render-chessboard",
                       help="render chessboards seen through the bare lens (mirror removed), with their truth")
    p.add_argument("calib", metavar="CALIB.yaml",
                   help="calibration file, or 'reference' (the reference robot) or '6mm' (its 6 mm lens variant)")
    p.add_argument("--board", default="8x5", help="inner corners COLSxROWS, as OpenCV counts them (default 8x5)")
    p.add_argument("--square-mm", type=option("--square-mm"), default=2.5, help="side of one square, mm (default 2.5)")
    p.add_argument("--count", type=option("--count"), default=15, help="number of board images (default 15)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for board_NN.png and truth.json")
    p.add_argument("--seed", type=option("--seed"), default=0, help="random seed of poses and noise (default 0)")
    p.add_argument("--noise", type=option("--noise"), default=2.0, metavar="SIGMA",
                   help="sensor noise sigma in 8-bit grey levels (default 2)")
    p.add_argument("--supersample", type=option("--board-supersample"), default=8, metavar="N",
                   help="N x N jittered sub-pixel rays per pixel where an edge may pass (default 8)")
    p.add_argument("--blur", type=option("--blur"), default=0.7, metavar="SIGMA_PX",
                   help="Gaussian lens blur sigma in pixels (default 0.7; 0 for none)")
    p.set_defaults(func=cmd_render_chessboard)

    p = sub.add_parser("lens", help="calibrate the lens (htf, principal point, C(theta)) from chessboard images")
    p.add_argument("images", nargs="*", metavar="IMAGES_OR_DIR", help="image files and/or folders of images")
    p.add_argument("--board", required=True, help="inner corners COLSxROWS, as OpenCV counts them")
    p.add_argument("--square-mm", type=option("--square-mm"), required=True, help="side of one square, mm")
    p.add_argument("--calib", metavar="CALIB.yaml",
                   help="calibration giving pixel pitch, image size and the rest of the robot "
                        "(default: the reference robot; 'reference' and '6mm' name the built-in ones)")
    p.add_argument("-o", "--output", metavar="LENS.yaml", help="full calibration file to write")
    p.add_argument("--update", action="store_true",
                   help="rewrite CALIB.yaml in place (atomically, the old file kept as CALIB.yaml~)")
    p.add_argument("--report", metavar="REPORT.html", help="self-contained HTML report to write")
    p.add_argument("--radial-terms", default="2,3", metavar="I,J",
                   help="indices of the C(theta) coefficients to fit, the others fixed at 0 (default 2,3)")
    p.add_argument("--max-edge-px", type=option("--max-edge-px"), default=lenscal.MAX_EDGE_WIDTH_PX,
                   help=f"reject boards whose edge width (OpenCV's sharpness) exceeds this "
                        f"(default {lenscal.MAX_EDGE_WIDTH_PX:g} px)")
    p.add_argument("--truth", metavar="TRUTH.json",
                   help="truth.json of render-chessboard: also print the errors against it")
    p.set_defaults(func=cmd_lens)


def _error(msg):
    return CommandError(msg)


def _spec(args) -> chessboard.BoardSpec:
    try:
        cols, rows = chessboard.parse_board(args.board)
    except chessboard.BoardError as exc:
        raise _error(str(exc)) from None
    if not args.square_mm > 0:
        raise _error(f"--square-mm: expected a positive size in mm, got {args.square_mm}")
    return chessboard.BoardSpec(cols, rows, float(args.square_mm))


def cmd_render_chessboard(args: argparse.Namespace) -> int | None:
    spec = _spec(args)
    if args.count < 1:
        raise _error(f"--count: expected at least 1 board, got {args.count}")
    if args.noise < 0:
        raise _error(f"--noise: expected a sigma >= 0 grey levels, got {args.noise}")
    if not 1 <= args.supersample <= 16:
        raise _error(f"--supersample: expected 1 to 16 sub-pixels per axis, got {args.supersample}")
    if args.blur < 0:
        raise _error(f"--blur: expected a sigma >= 0 px, got {args.blur}")
    outs = Outputs([args.calib])
    folder = outs.add_folder("-o", args.output)
    calib = chessboard.builtin_or_load(args.calib)
    t0 = time.perf_counter()
    try:
        images, truth = chessboard.render_set(calib, spec, args.count, args.seed, args.noise,
                                              args.supersample, args.blur)
    except chessboard.BoardError as exc:
        raise _error(str(exc)) from None
    for img, b in zip(images, truth["boards"]):
        outs.put(folder / b["file"], png_bytes(img))
    outs.put(folder / "truth.json", jsonout.dumps(truth, indent=1) + "\n")
    written = outs.commit()
    dt = time.perf_counter() - t0
    print(f"rendered {args.count} {spec.cols}x{spec.rows} boards ({spec.square_mm:g} mm squares) through the lens "
          f"of {calib.source} in {dt:.1f} s; wrote {len(written) - 1} images and truth.json to {args.output}")


def _free_k(text):
    try:
        ks = sorted({int(x) for x in str(text).replace(" ", "").split(",") if x != ""})
    except ValueError:
        raise _error(f"--radial-terms: expected indices such as 2,3, got {text!r}") from None
    if not ks or any(k not in range(4) for k in ks):
        raise _error(f"--radial-terms: expected indices 0 to 3 such as 2,3, got {text!r}")
    return ks


def cmd_lens(args: argparse.Namespace) -> int | None:
    spec = _spec(args)
    free_k = _free_k(args.radial_terms)
    if not args.output and not args.update:
        raise _error("expected -o LENS.yaml, or --update with --calib CALIB.yaml")
    if args.update and (not args.calib or args.calib in ("reference", "6mm")):
        raise _error("--update: expected --calib CALIB.yaml, the file to rewrite in place")
    paths = lenscal.image_paths(args.images)
    outs = Outputs([*paths, args.calib, args.truth])
    outs.add("-o", args.output)
    outs.add("--update", args.calib if args.update else None, in_place=True)
    outs.add("--report", args.report)
    base = chessboard.builtin_or_load(args.calib) if args.calib else calib_mod.reference()
    truth = chessboard.load_truth(args.truth) if args.truth else None
    dets = lenscal.detect_images(paths, spec, base.image_size, args.max_edge_px)
    if not any(d.ok for d in dets):
        reasons = sorted({d.reason for d in dets})
        raise _error(f"no usable {spec.cols}x{spec.rows} board in any of the {len(dets)} images "
                     f"({'; '.join(reasons)}){lenscal.size_hint(paths, spec)}")
    try:
        fit = lenscal.calibrate_lens(base, spec, dets, free_k=free_k)
    except lenscal.LensCalError as exc:
        raise _error(str(exc)) from None
    cmp = lenscal.compare_with_truth(fit, truth) if truth else None
    truth_k = truth["calibration"]["lens"]["radial_correction"] if truth else None
    # everything is computed before anything is written
    yaml_text = _header(fit, args) + fit.calib.to_yaml()
    html = lens_report.report_html(fit, cmp, truth_k) if args.report else None

    if args.output:
        outs.put(args.output, yaml_text)
    if args.update:
        outs.put(args.calib, yaml_text)
    if html is not None:
        outs.put(args.report, html)
    written = [w + (f" (backup {w}~)" if args.update and w == str(args.calib) else "")
               for w in outs.commit(backup=[args.calib] if args.update else [])]
    print(lens_report.summary_text(fit, cmp))
    print(f"\nwrote {', '.join(written)}")
    if cmp is not None:
        print("truth: " + jsonout.dumps({k: cmp[k] for k in ("focal_error_pct", "C_max_abs_error_rad", "rms_px")}))


def _header(fit, args) -> str:
    v, s = fit.values, fit.sigma
    lines = [f"# Lens calibrated by `catamap lens` from {len(fit.used)} chessboard images "
             f"({args.board}, {args.square_mm:g} mm squares)",
             f"# RMS reprojection {fit.rms_px:.4f} px (OpenCV calibrateCamera on the same corners: "
             f"{fit.opencv['rms_px']:.4f} px, fx * su = {fit.opencv['fx_mm']:.4f} mm)",
             "# fitted: " + ", ".join(f"{n} {v[n]:.6g} +- {s[n]:.2g}" for n in fit.names),
             f"# fixed at 0: {', '.join(fit.fixed) or 'none'}; base: {fit.calib.source}"]
    return "\n".join(lines) + "\n"
