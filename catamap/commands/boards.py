"""Command ``boards``: calibrate the optics from checkerboards seen through
the mirror (corners found in the images, or given in a corners.json), with
the leave-one-out check and OpenCV omnidir's central model side by side."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from catamap.calibrate.boards import omnidir, pipeline, record
from catamap.calibrate.boards.corners import (
    MAX_GIVEN_OFF_PX,
    board_points_mm,
    check_given_corners,
    detect_board_images,
    load_corners_json,
    refined_given,
)
from catamap.calibrate.lens.detect import image_paths
from catamap.commands.errors import CommandError
from catamap.model import calibration as calib_mod
from catamap.report import boards as boards_report
from catamap.synth import mirror_boards
from catamap.synth.chessboard import BoardError, parse_board
from catamap.util import jsonout, workers
from catamap.util.fileio import read_image
from catamap.util.options import option
from catamap.util.outputs import Outputs

EXIT_DOUBTFUL = 3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("boards", help="calibrate the optics from checkerboards seen through the mirror",
                       description="Find the board's corners in each image (or read them from --corners), "
                                   "fit the physical model's optics jointly with every board's pose, check "
                                   "it by leaving each image out, and run OpenCV's omnidir on the same "
                                   "corners for comparison.")
    p.add_argument("images", nargs="*", metavar="IMAGES_OR_DIR", help="board images and/or folders of them")
    p.add_argument("--board", metavar="COLSxROWS", help="inner corners, e.g. 6x7 (required without --corners)")
    p.add_argument("--square-mm", type=option("--square-mm"), help="side of one square, mm "
                                                                  "(required without --corners)")
    p.add_argument("--corners", metavar="CORNERS.json",
                   help="corners found by another tool, in the format of the OCamCalib sets' corners.json "
                        "(the images, when present beside it, are used for the rim and the report)")
    p.add_argument("--refine-corners", action="store_true",
                   help="with --corners: move each given corner onto the image's junction (as catamap's own "
                        "are refined) and drop those with no junction within "
                        f"{MAX_GIVEN_OFF_PX:g} px (default: fit them as given; the record says how far off they are)")
    p.add_argument("--base", metavar="CALIB.yaml",
                   help="a known robot: its optics start the fit and its mirror is held (default: camera "
                        "and mirror unknown)")
    p.add_argument("--mirror", choices=("known", "unknown"),
                   help="hold the base's mirror (known, the default with --base) or fit its profile")
    p.add_argument("--rim-radius-mm", type=option("--rim-radius-mm"),
                   help="the mirror rim's radius, mm: the rim seen then fixes an unknown mirror's scale "
                        "(default: the base's; with neither, the vertex radius is held and the rim radius "
                        "set where the fit images the rim)")
    p.add_argument("-o", "--output", required=True, metavar="CALIB_OUT.yaml", help="calibration to write")
    p.add_argument("--json", metavar="REPORT.json", help="the record of the fit (errors, corners, poses)")
    p.add_argument("--report", metavar="REPORT.html", help="self-contained HTML report")
    p.add_argument("--truth", metavar="TRUTH.json",
                   help="truth.json of render-boards: also compare with the true calibration")
    p.set_defaults(func=cmd_boards)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _board(args) -> tuple[int, int, float] | None:
    if args.board is None and args.square_mm is None:
        return None
    if args.board is None or args.square_mm is None:
        raise CommandError("--board and --square-mm: give both (or neither, with --corners)")
    try:
        cols, rows = parse_board(args.board)
    except BoardError as exc:
        raise CommandError(str(exc)) from None
    return cols, rows, float(args.square_mm)


def _detections(args, board):
    """(cols, rows, square_mm), the detections, and the image files read."""
    if args.corners:
        if args.images:
            raise CommandError("--corners: give either image files or --corners, not both")
        (cols, rows), square, dets = load_corners_json(Path(args.corners))
        if board is not None and (board[0], board[1]) not in ((cols, rows), (rows, cols)):
            raise CommandError(f"--board {args.board}: {args.corners} holds a {cols}x{rows} board")
        return (cols, rows, square), dets
    if board is None:
        raise CommandError("expected --board COLSxROWS and --square-mm S (or --corners CORNERS.json)")
    paths = image_paths(args.images)
    cols, rows, square = board

    def progress(i, n, res):
        _say(f"  image {i + 1}/{n} {Path(res.file).name}: "
             + (f"{len(res.corners_px)} corners" if res.corners_px is not None else res.reason)
             + (f" ({res.note})" if getattr(res, "note", "") else ""))

    _say(f"finding {cols}x{rows} boards in {len(paths)} images")
    return board, detect_board_images(paths, cols, rows, square, progress=progress)


class _Frames(Sequence):
    """The boards' image files that exist, each read on first use: the rim
    needs a pair of them, the HTML report all."""

    def __init__(self, dets):
        self.files = [d.file for d in dets if Path(d.file).is_file()]
        self._read: dict = {}

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        f = self.files[k]
        if f not in self._read:
            self._read[f] = read_image(f, grey=True)
        return self._read[f]

    def by_file(self) -> dict:
        return {f: self[i] for i, f in enumerate(self.files)}


def _truth(path: str | None) -> calib_mod.Calibration | None:
    if path is None:
        return None
    doc = mirror_boards.load_truth(path)
    try:
        return calib_mod.from_dict(doc["calibration"], f"{path}: calibration")
    except (KeyError, TypeError):
        raise CommandError(f"{path}: calibration: expected render-boards' truth.json with its calibration") from None


def _check_given(dets, images, refine: bool) -> tuple[list, list[dict], list[str]]:
    """The given corners held against their images: the detections to fit
    (refined when ``refine``), one record row per image, and the notes."""
    index = {f: i for i, f in enumerate(images.files)}
    out, rows = [], []
    for d in dets:
        if d.corners_px is None or d.file not in index:
            out.append(d)
            continue
        chk = check_given_corners(images[index[d.file]], d.corners_px, d.board_mm)
        rows.append({"file": d.file, **chk.summary()})
        out.append(refined_given(d, chk) if refine else d)
    off = [f"{Path(r['file']).name} {r['off_junction']} of {r['corners']}" for r in rows if r["off_junction"]]
    far = [f"{Path(r['file']).name} {r['median_offset_px']:.2f} px" for r in rows
           if r["median_offset_px"] is not None and r["median_offset_px"] > 0.5]
    notes = []
    if off:
        notes.append(f"given corners with no junction of the image within {MAX_GIVEN_OFF_PX:g} px: {', '.join(off)}"
                     + ("; dropped" if refine else ""))
    if far:
        notes.append(f"given corners a median of more than 0.5 px from the image's junctions: {', '.join(far)}"
                     + ("; moved onto them" if refine else ""))
    if (off or far) and not refine:
        notes[-1] += " (--refine-corners moves the given corners onto the junctions and drops those with none)"
    return out, rows, notes


def _no_board_error(dets, board) -> CommandError:
    reasons = sorted({d.reason for d in dets if d.corners_px is None})
    found = sum(d.corners_px is not None for d in dets)
    return CommandError(f"a {board[0]}x{board[1]} board was found in {found} of {len(dets)} images; at least 3 "
                        f"are needed ({'; '.join(reasons)})")


def cmd_boards(args: argparse.Namespace) -> int | None:
    t0 = time.perf_counter()
    board = _board(args)
    inputs = [args.base, args.corners, args.truth, *args.images]
    outs = Outputs(inputs)
    outs.add("-o", args.output)
    outs.add("--json", args.json)
    outs.add("--report", args.report)
    if args.mirror == "known" and not args.base:
        raise CommandError("--mirror known: expected --base CALIB.yaml, the robot whose mirror is known")
    base = calib_mod.load(args.base) if args.base else None
    truth = _truth(args.truth)
    if args.refine_corners and not args.corners:
        raise CommandError("--refine-corners: only with --corners (the corners catamap finds are refined already)")
    board, dets = _detections(args, board)
    images = _Frames(dets)
    given_rows, given_notes = None, []
    if args.corners and images.files:
        _say(f"checking the given corners against their {len(images.files)} images")
        dets, given_rows, given_notes = _check_given(dets, images, args.refine_corners)
    if sum(d.corners_px is not None for d in dets) < 3:
        raise _no_board_error(dets, board)
    unknown = base is None or args.mirror == "unknown"
    _say(f"fitting {'camera and mirror' if base is None else 'the optics'} to "
         f"{sum(d.corners_px is not None for d in dets)} boards" + (" (mirror profile free)" if unknown else ""))
    result = pipeline.calibrate_from_boards(dets, images,
                                            base=base, mirror_unknown=unknown,
                                            rim_radius_mm=args.rim_radius_mm, progress=lambda s: _say("  " + s))
    workers.release()       # the fits are done: the worker exits beside the report
    used = result.fit.boards
    omni = omnidir.omnidir_report_entry([b.corners_px for b in used], [b.board_mm for b in used],
                                        tuple(result.fit.calib.image_size))
    doc = record.report_dict(result, dets, {"cols": board[0], "rows": board[1], "square_mm": board[2],
                                            "board_mm": board_points_mm(*board).tolist()},
                             omni, truth=truth)
    if given_rows is not None:
        doc["given_corners"] = {"refined": bool(args.refine_corners), "max_off_px": MAX_GIVEN_OFF_PX,
                                "images": given_rows}
        doc["notes"] = [*doc["notes"], *given_notes]
    doc["time_s"] = time.perf_counter() - t0
    outs.put(args.output, _header(doc) + result.fit.calib.to_yaml())
    if args.json:
        outs.put(args.json, jsonout.dumps(doc, indent=1) + "\n")
    if args.report:
        outs.put(args.report, boards_report.boards_report_html(doc, images.by_file()))
    written = outs.commit()
    print(_summary(doc))
    print(f"wrote {', '.join(written)}")
    if not result.ok:
        _say("doubtful: " + "; ".join(result.doubts))
        return EXIT_DOUBTFUL
    return None


def _header(doc: dict) -> str:
    o = doc["opencv_omnidir"]
    lines = [f"# Optics calibrated by `catamap boards` from {doc['boards_used']} boards: mean reprojection "
             f"error {doc['mean_error_px']:.4f} px, RMS {doc['rms_px']:.4f} px, left out "
             f"{doc['validation']['mean_error_px']:.4f} px",
             "# OpenCV omnidir on the same corners: " + (o["error"] if "error" in o else
                                                        f"RMS {o['rms_px']:.4f} px, mean {o['mean_error_px']:.4f} px"),
             f"# scale held by {doc['scale_held_by']}",
             "# the ground and the robot frame are not seen by boards: they are the base's (fit them from a "
             "field frame: catamap calibrate FRAME --field F --base THIS.yaml --hold-optics)"]
    return "\n".join(lines) + "\n"


def _summary(doc: dict) -> str:
    o = doc["opencv_omnidir"]
    rows = [f"boards: {doc['boards_used']} of {doc['images_given']} images; time {doc['time_s']:.1f} s",
            f"  mean reprojection error {doc['mean_error_px']:.4f} px, RMS {doc['rms_px']:.4f} px, "
            f"median {doc['median_error_px']:.4f} px",
            f"  leave-one-out: mean {doc['validation']['mean_error_px']:.4f} px",
            "  OpenCV omnidir (Mei's central model) on the same corners: "
            + (o["error"] if "error" in o else f"mean {o['mean_error_px']:.4f} px, RMS {o['rms_px']:.4f} px"),
            f"  scale held by {doc['scale_held_by']}"]
    for m in doc["mirror_models"]:
        rows.append(f"  mirror model {m['mirror']}: mean {m['mean_error_px']:.4f} px, left out "
                    f"{m['loo_mean_px']:.4f} px")
    rows += [f"  note: {n}" for n in doc["notes"]]
    if "truth" in doc:
        for p in doc["parameters"]:
            if p.get("truth") is not None:
                rows.append(f"  truth: {p['name']} {p['value']:.6g} +- {p['sigma']:.2g} (true {p['truth']:.6g})")
        for r in doc["truth"]["map"]:
            rows.append(f"  truth: map error at {r['r_mm'] / 1000:g} m median {r['median_mm']:.1f} mm "
                        f"({r['error_over_resolution']:.2f} of the resolution)")
    return "\n".join(rows)
