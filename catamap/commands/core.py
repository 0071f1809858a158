"""Core commands: map, info, trace, project, analyse."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from catamap.commands.errors import CommandError
from catamap.maps.distance_map import compute_map, load_map, preview_rgb, read_mask
from catamap.maps.export import is_lut, load_lut_map, lut_bytes
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.util import jsonout
from catamap.util.fileio import png_bytes
from catamap.util.options import option
from catamap.util.outputs import Outputs

# pixel and ground coordinates beyond this are typos (mm or px)
COORD_LIMIT = 1e7


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map", help="compute the per-pixel distance map of a calibration")
    p.add_argument("calib", help="calibration YAML")
    p.add_argument("-o", "--output", required=True, help="MAP.npz to write")
    p.add_argument("--mask", help="mask PNG (0 = ignore: status 3)")
    p.add_argument("--max-range-mm", type=option("--max-range-mm"), help="status 4 beyond this ground distance")
    p.add_argument("--lut", help="also write the binary map for robot code (c/catamap_map.h)")
    p.add_argument("--preview", help="also write a colour preview PNG")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("info", help="summarise a distance map file")
    p.add_argument("map", help="MAP.npz, or the binary MAP.bin of --lut")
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



def _pairs(values, what):
    if len(values) % 2:
        raise CommandError(f"expected {what} in pairs, got {len(values)} numbers")
    bad = [v for v in values if not (math.isfinite(v) and abs(v) <= COORD_LIMIT)]
    if bad:
        raise CommandError(f"{what}: expected finite numbers within +-{COORD_LIMIT:g}, got {bad[0]!r}")
    a = np.asarray(values, dtype=float).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def _num(x):
    return None if not math.isfinite(x) else float(x)


def cmd_map(args: argparse.Namespace) -> int | None:
    outs = Outputs([args.calib, args.mask])
    outs.add("-o", args.output)
    outs.add("--lut", args.lut)
    outs.add("--preview", args.preview)
    calib = calib_mod.load(args.calib)
    mask = read_mask(args.mask, calib.image_size) if args.mask else None
    t0 = time.perf_counter()
    dmap = compute_map(calib, mask=mask, max_range_mm=args.max_range_mm)
    dt = (time.perf_counter() - t0) * 1000
    outs.put(args.output, dmap.save)
    if args.lut:
        outs.put(args.lut, lut_bytes(dmap))
    if args.preview:
        outs.put(args.preview, png_bytes(preview_rgb(dmap)))
    written = outs.commit()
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
    print(info_text(load_lut_map(args.map) if is_lut(args.map) else load_map(args.map)))


def cmd_trace(args: argparse.Namespace) -> int | None:
    calib = calib_mod.load(args.calib)
    u, v = _pairs(args.coords, "U V")
    x, y, st = trace.ground_from_pixel(calib, u, v)
    for i in range(u.size):
        r = math.hypot(x[i], y[i])
        phi = math.atan2(y[i], x[i])
        if args.json:
            print(jsonout.dumps({"u": _num(u[i]), "v": _num(v[i]), "x_mm": _num(x[i]), "y_mm": _num(y[i]),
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
            print(jsonout.dumps({"x_mm": _num(x[i]), "y_mm": _num(y[i]), "u": _num(u[i]), "v": _num(v[i]),
                              "status": int(st[i])}))
        else:
            print(f"x_mm {x[i]:.2f} y_mm {y[i]:.2f}: u {u[i]:.4f} v {v[i]:.4f} "
                  f"status {st[i]} ({trace.STATUS_NAMES[int(st[i])]})")


def cmd_analyse(args: argparse.Namespace) -> int | None:
    from catamap.maps import analysis  # deferred: scipy's optimiser, which the other core commands do not need
    calib = calib_mod.load_or_reference(args.calib)
    print(analysis.report(calib))
