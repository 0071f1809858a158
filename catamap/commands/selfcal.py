"""Field fit and floor-point commands: check, fit-points, rings, drift."""

from __future__ import annotations

import argparse
import math

import cv2
import numpy as np

from catamap.calibrate import drift, floor_points, rings
from catamap.calibrate.from_features import features_dict, parameters_from_features
from catamap.commands.errors import CommandError
from catamap.detect.errors import NoMirrorError
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.model import calibration as calib_mod
from catamap.model import project
from catamap.synth.field import load_field, robot_from_field
from catamap.util import jsonout
from catamap.util.fileio import read_image
from catamap.util.limits import MAX_POINTS
from catamap.util.options import option, option_list
from catamap.util.outputs import Outputs

# floor points farther than this (mm) are typos: no field is that large
MAX_GROUND_MM = 100000.0
# a ring counts as seen when it is brighter than the floor beside it along
# this fraction of its visible length (measured in docs/decisions.md)
MIN_RING_COVERAGE = 0.5


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="errors of a calibration at measured floor points (POINTS.csv: u, v, x_mm, y_mm)")
    p.add_argument("calib")
    p.add_argument("points", help="CSV rows u, v, x_mm, y_mm (robot frame, measured on the floor)")
    p.add_argument("--json", action="store_true", help="the table as JSON lines")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("fit-points", help="fit the calibration to measured floor points")
    p.add_argument("calib")
    p.add_argument("points")
    p.add_argument("-o", "--output", required=True, help="OUT.yaml")
    p.set_defaults(func=cmd_fit_points)

    p = sub.add_parser("rings", help="calibrate from an image of a mat of concentric rings around the robot")
    p.add_argument("image")
    p.add_argument("calib", nargs="?", help="the starting calibration (not with --unknown-mirror)")
    p.add_argument("--radii-mm", type=option_list("--radii-mm", allow_empty=False),
                   default="1000,1500,2000,2500,3000,4000,5000",
                   help="ring centre-line radii, comma-separated (default %(default)s)")
    p.add_argument("--unknown-mirror", action="store_true",
                   help="the mirror is not known: fit a conic set-up, started from the rings' image radii")
    p.add_argument("--line-width-mm", type=option("--line-width-mm"), default=125.0,
                   help="the rings' painted width (default %(default)s)")
    p.add_argument("--validate", action="store_true",
                   help="leave each ring out in turn and report its error (with --unknown-mirror)")
    p.add_argument("-o", "--output", required=True, help="OUT.yaml")
    p.set_defaults(func=cmd_rings)

    p = sub.add_parser("drift", help="has the calibration moved? (from ordinary match frames)")
    p.add_argument("calib")
    p.add_argument("images", nargs="+")
    p.add_argument("--field", default="msl2023", help="field model (default %(default)s)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_drift)


def read_points_checked(path: str, calib: calib_mod.Calibration) -> np.ndarray:
    """The floor points of ``path`` ((N, 4): u, v, x_mm, y_mm), each within
    reach of the image and the field (CommandError naming the file otherwise)."""
    pts = floor_points.read_points(path)
    if len(pts) > MAX_POINTS:
        raise CommandError(f"{path}: {len(pts)} points; expected at most {MAX_POINTS}")
    W, H = calib.image_size
    span = 10.0 * max(W, H)
    for i, (u, v, x, y) in enumerate(pts):
        if max(abs(u), abs(v)) > span or max(abs(x), abs(y)) > MAX_GROUND_MM:
            raise CommandError(f"{path}: point {i + 1}: expected |u|, |v| <= {span:g} px and |x_mm|, |y_mm| <= "
                               f"{MAX_GROUND_MM:g} mm, got {u:g}, {v:g}, {x:g}, {y:g}")
    return pts


def cmd_check(args: argparse.Namespace) -> int | None:
    calib = calib_mod.load(args.calib)
    pts = read_points_checked(args.points, calib)
    out = floor_points.check_points(calib, pts)
    if args.json:
        for row in out["table"]:
            print(jsonout.dumps(row))
        return
    print(f"{len(pts)} points, calibration {args.calib}")
    print(f"{'range':>10} {'points':>6} {'median mm':>10} {'max mm':>8} {'res mm/px':>10} {'< 2 res':>8}  chapter")
    for r in out["table"]:
        print(f"{r['range']:>10} {r['count']:>6} {r['median_mm']:>10.1f} {r['max_mm']:>8.1f} "
              f"{r['resolution_mm_per_px']:>10.1f} {100 * r['within_2_resolution']:>7.0f}%  {r['chapter_mm']}")
    bad = int((out["status"] != 0).sum())
    if bad:
        print(f"{bad} points fall on pixels with no ground point (status != 0)")


def _param_table(rows):
    for p in rows:
        flag = "determined" if p["determined"] else "near prior"
        print(f"  {p['key']:<30} {p['start']:>10.4f} -> {p['value']:>10.4f} +- {p['sigma']:.4f} {p['unit']:<4} {flag}")


def cmd_fit_points(args: argparse.Namespace) -> int | None:
    outs = Outputs([args.calib, args.points])
    outs.add("-o", args.output)
    calib = calib_mod.load(args.calib)
    pts = read_points_checked(args.points, calib)
    if len(pts) < 6:
        raise CommandError(f"{args.points}: {len(pts)} points; at least 6 are needed to fit")
    before = floor_points.check_points(calib, pts)
    out = floor_points.fit_points(calib, pts)
    after = floor_points.check_points(out["calib"], pts)
    print(f"median error {np.median(before['error_mm']):.1f} mm -> {np.median(after['error_mm']):.1f} mm "
          f"over {len(pts)} points")
    _param_table(out["params"])
    outs.put(args.output, out["calib"].to_yaml())
    print(f"wrote {', '.join(outs.commit())}")


def cmd_rings(args: argparse.Namespace) -> int | None:
    radii = args.radii_mm
    if len(set(radii)) != len(radii):
        raise CommandError(f"--radii-mm: expected distinct radii, got {', '.join(f'{r:g}' for r in radii)}")
    outs = Outputs([args.image, args.calib])
    outs.add("-o", args.output)
    if args.unknown_mirror:
        return _rings_unknown_mirror(args, radii, outs)
    if args.calib is None:
        raise CommandError("rings: give the starting calibration, or --unknown-mirror")
    calib = calib_mod.load(args.calib)
    img = read_image(args.image, expected_size=calib.image_size)
    # the automatic mode first: rings are round, so the sensor spin and the
    # robot centre (the rings' centre is not the robot's) come from the body

    feats, _ = _features(args.image, img, calib)
    _, start = parameters_from_features(calib, feats)
    feats, mask = _features(args.image, img, start)
    rim = (feats.rim["center_px"][0], feats.rim["center_px"][1], feats.rim["radius_px"])
    lens = (feats.lens["center_px"][0], feats.lens["center_px"][1]) if feats.lens else None
    try:
        res = rings.fit_rings(img, start, radii, mask=mask, rim=rim, lens=lens)
    except ValueError as exc:
        raise CommandError(f"{args.image}: {exc}") from None
    p = res.poses[0]
    seen = rings_in_view(img, res.calib, p, radii, mask)
    if sum(c >= MIN_RING_COVERAGE for c in seen) < min(2, len(radii)):
        raise CommandError(f"{args.image}: no ring mat in view: the fitted rings are brighter than the floor "
                           f"beside them on only {', '.join(f'{100 * c:.0f}' for c in seen)} % of their length "
                           f"(expected {100 * MIN_RING_COVERAGE:.0f} % on two rings); nothing written")
    print(f"the robot stands {math.hypot(p[0], p[1]):.0f} mm from the rings' centre; median residual "
          f"{res.cost_px['median_px']:.2f} px over {res.n_points[0]} ring pixels")
    _param_table(res.params)
    outs.put(args.output, res.calib.to_yaml())
    print(f"wrote {', '.join(outs.commit())}")


def rings_in_view(img: np.ndarray, calib: calib_mod.Calibration, pose: tuple, radii: list[float],
                  mask: np.ndarray | None, half_width_mm: float = 62.5) -> list[float]:
    """For each ring of a fitted mat: the fraction of its visible length (by
    azimuth about the mat's centre) where the image is brighter on the ring
    than on the floor beside it, inside and outside.

    Parameters
    ----------
    img : (H, W, 3) or (H, W) uint8
    calib : Calibration
        The fitted calibration.
    pose : (x_mm, y_mm, heading_rad)
        The robot on the mat (the fit's pose), mat centre at the origin.
    radii : list of float
        Ring centre-line radii, mm.
    mask : (H, W) or None
        0 where pixels are ignored (robot body, posts).
    half_width_mm : float
        Half the painted width: the floor is sampled 3 half widths off the line.

    Returns
    -------
    list of float in [0, 1], one per ring (0 for a ring not in view)
    """
    grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    H, W = grey.shape
    a = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    out = []
    for r in radii:
        vals, ok = [], None
        for rr in (r, r - 3 * half_width_mm, r + 3 * half_width_mm):
            x, y = robot_from_field(pose, rr * np.cos(a), rr * np.sin(a))
            u, v, st = project.pixel_from_ground(calib, x, y)
            inside = (st == 0) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
            iu, iv = np.clip(np.nan_to_num(u), 0, W - 1).astype(int), np.clip(np.nan_to_num(v), 0, H - 1).astype(int)
            if mask is not None:
                inside &= np.asarray(mask)[iv, iu] > 0
            vals.append(grey[iv, iu].astype(float))
            ok = inside if ok is None else ok & inside
        # Why 15 grey levels: ring_radii_px's peak prominence for the same rings
        bright = (vals[0] > vals[1] + 15) & (vals[0] > vals[2] + 15)
        out.append(float(bright[ok].mean()) if ok.sum() >= 36 else 0.0)
    return out


def _rings_unknown_mirror(args, radii, outs):
    if args.calib is not None:
        raise CommandError("rings: --unknown-mirror starts from the image; leave out the calibration")
    img = read_image(args.image)
    try:
        feats = find_features(img, None)
        res = rings.calibrate_ring_mat(img, radii, feats, line_width_mm=args.line_width_mm)
    except (NoMirrorError, ValueError) as exc:
        raise CommandError(f"{args.image}: {exc}") from None
    p = res.fit.poses[0]
    print(f"rings at {', '.join(f'{r:.0f}' for r in res.ring_px)} px from the rim centre")
    print(f"the robot stands {math.hypot(p[0], p[1]):.0f} mm from the rings' centre; median residual "
          f"{res.fit.cost_px['median_px']:.2f} px over {res.fit.n_points[0]} ring pixels")
    _param_table(res.fit.params)
    if args.validate:
        print("each ring left out in turn, fitted to the others: |distance - ring radius| of its pixels (mm)")
        print(f"{'ring mm':>8} {'pixels':>6} {'catamap median':>14} {'p90':>7} {'radial-only median':>18} {'p90':>7} "
              f"{'res mm/px':>9}")
        for r in rings.leave_one_ring_out(res):
            print(f"{r['ring_mm']:>8.0f} {r['pixels']:>6} {r['full_median_mm']:>14.1f} {r['full_p90_mm']:>7.1f} "
                  f"{r['radial_median_mm']:>18.1f} {r['radial_p90_mm']:>7.1f} {r['resolution_mm_per_px']:>9.1f}")
    outs.put(args.output, res.calib.to_yaml())
    print(f"wrote {', '.join(outs.commit())}")


def _features(path, img, calib):
    try:
        feats = find_features(img, calib)
    except NoMirrorError as exc:
        raise CommandError(f"{path}: {exc}") from None
    return feats, mask_from_features(calib.image_size, features_dict(feats))


def cmd_drift(args: argparse.Namespace) -> int | None:
    calib = calib_mod.load(args.calib)
    field = load_field(args.field)
    imgs, masks = [], []
    for path in args.images:
        img = read_image(path, expected_size=calib.image_size)
        _, mask = _features(path, img, calib)
        imgs.append(img)
        masks.append(mask)
    try:
        out = drift.drift(calib, imgs, masks, field)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        print(jsonout.dumps({"moved": out["moved"], "residual_before_px": out["residual_before_px"],
                          "residual_after_px": out["residual_after_px"],
                          "map_shift_mm": {str(k): v for k, v in out["map_shift_mm"].items()},
                          "changed": [p["key"] for p in out["changed_params"]]}))
        return
    print("calibration has MOVED" if out["moved"] else "calibration holds")
    for path, b, a in zip(args.images, out["residual_before_px"], out["residual_after_px"]):
        print(f"  {path}: median line residual {b:.2f} px with the stored calibration, {a:.2f} px refitted")
    print("  a refit would move ground points by (median) " +
          ", ".join(f"{v:.0f} mm at {k / 1000:.0f} m" for k, v in out["map_shift_mm"].items() if math.isfinite(v)))
    for p in out["changed_params"]:
        print(f"  changed: {p['key']} {p['start']:.4f} -> {p['value']:.4f} +- {p['sigma']:.4f} {p['unit']}")
