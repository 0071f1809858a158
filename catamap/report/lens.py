"""The lens calibration's report: the text ``catamap lens`` prints, its
pictures (corner coverage, residual vectors, C(theta) with its band) and a
self-contained HTML page with them embedded."""

from __future__ import annotations

import base64
import colorsys
import html
import math

import cv2
import numpy as np

from catamap.calibrate.lens.compare import REFERENCE_LENSES, coverage
from catamap.calibrate.lens.fit import PARAM_UNITS, LensFit, opencv_column
from catamap.calibrate.lens.mirror_angles import mirror_field
from catamap.maps.analysis import rim_in_image
from catamap.model import lens as lens_mod
from catamap.report.plot import plot_png
from catamap.util.fileio import png_bytes


def _comparison_lines(fit: LensFit) -> list[str]:
    """The boards used and rejected, and catamap's model beside OpenCV's."""
    v = fit.values
    su, sv = fit.calib.camera.pixel_pitch_mm
    W, H = fit.calib.image_size
    cu = (W - 1) / 2 + v["dx"] / su * (1 if not fit.calib.camera.flip_horizontal else -1)
    cv_ = (H - 1) / 2 - v["dz"] / sv
    lines = [f"boards: {len(fit.used)} used of {len(fit.detections)} images, {fit.residuals.shape[0]} corners"]
    for name, reason in fit.rejected:
        lines.append(f"  rejected {name}: {reason}")
    lines += ["", "                      catamap lens model        OpenCV calibrateCamera",
              f"  RMS reprojection    {fit.rms_px:8.4f} px               {fit.opencv['rms_px']:8.4f} px",
              f"  focal length        {v['htf']:8.4f} mm (htf)         {fit.opencv['fx_mm']:8.4f} mm (fx * su),"
              f" fy * sv {fit.opencv['fy_mm']:.4f} mm",
              f"  principal point     ({cu:.2f}, {cv_:.2f}) px        "
              f"({opencv_column(fit.opencv['cx_px'], fit.calib):.2f}, "
              f"{fit.opencv['cy_px']:.2f}) px",
              f"  distortion          k = {', '.join(f'{k:.3g}' for k in fit.calib.lens.radial_correction)}"
              f"       k1 k2 p1 p2 k3 = {', '.join(f'{k:.3g}' for k in fit.opencv['dist'][:5])}"]
    return lines


def _parameter_lines(fit: LensFit) -> list[str]:
    """The fitted parameters with their sigmas, the fixed ones' notes and the correlations."""
    v, s = fit.values, fit.sigma
    lines = ["", "fitted parameters (1 sigma from the Jacobian at the solution):"]
    for n in fit.names:
        lines.append(f"  {n:<4} = {v[n]: .6g} +- {s[n]:.2g} {PARAM_UNITS[n]}")
    for note in fit.fixed_notes:
        lines.append(f"  note: {note}")
    for k, d in fit.degeneracy.items():
        lines.append(f"  if {k} were freed: correlation with htf {d['corr_with_htf']:+.6f}, sigma(htf) "
                     f"{d['sigma_htf_mm']:.2g} -> {d['sigma_htf_if_free_mm']:.2g} mm")
    if len(fit.k_free) > 1:
        sd = np.sqrt(np.diag(fit.cov_k))
        corr = fit.cov_k / np.outer(sd, sd)
        pairs = [f"k{a}-k{b} {corr[i, j]:+.3f}" for i, a in enumerate(fit.k_free)
                 for j, b in enumerate(fit.k_free) if j > i]
        lines.append("  correlation of the fitted coefficients: " + ", ".join(pairs)
                     + " (C(theta) itself is known better than each coefficient)")
    return lines


def _range_lines(fit: LensFit, cov: dict) -> list[str]:
    """C(theta) at the mirror's largest angle, the corners' coverage and the fit's cost."""
    th = fit.theta_max_rad
    return ["", f"C(theta) over the mirror's angles (0 to {math.degrees(th):.2f} deg): "
                f"C(theta_max) = {lens_mod.correction_rad(th, fit.calib.lens.radial_correction):.3g} "
                f"+- {float(fit.correction_sigma(th)):.2g} rad",
            f"coverage: corners reach theta = {math.degrees(cov['corner_theta_max_rad']):.2f} deg; "
            f"{100 * cov['fraction_within']:.1f} % of the mirror's pixels lie within {cov['radius_px']:.0f} px "
            f"of a corner",
            f"fit: {fit.timing['nfev']} evaluations, {fit.timing['fit_s']:.2f} s, of which building "
            f"calibrations {fit.timing['calibration_builds_s']:.2f} s"]


def _truth_lines(t: dict) -> list[str]:
    """The fit against the renderer's truth (lens.compare.compare_with_truth)."""
    return ["", "against the renderer's truth:",
            f"  focal length       {t['focal_fit_mm']:.4f} mm vs {t['focal_true_mm']:.4f} mm: "
            f"{t['focal_error_pct']:+.3f} %  (OpenCV {t['focal_opencv_error_pct']:+.3f} %)",
            f"  C(theta)           max |error| {t['C_max_abs_error_rad']:.2e} rad over 0 to "
            f"{math.degrees(t['theta_max_rad']):.2f} deg (C itself reaches {t['C_true_at_theta_max_rad']:.2e})",
            f"  principal point    error ({t['principal_point_error_px'][0]:+.3f}, "
            f"{t['principal_point_error_px'][1]:+.3f}) px",
            f"  ray direction      max {t['ray_angle_error_max_rad']:.2e} rad, rms "
            f"{t['ray_angle_error_rms_rad']:.2e} rad over the mirror's pixels",
            f"  detector           corner error rms {t['detector_rms_px']:.4f} px, max {t['detector_max_px']:.3f} px",
            f"  k true             {', '.join(f'{k:.4g}' for k in t['k_true'])}",
            f"  k fitted           {', '.join(f'{k:.4g}' for k in t['k_fit'])}"]


def summary_text(fit: LensFit, truth_cmp: dict | None = None) -> str:
    """What ``catamap lens`` prints: the boards, the fit beside OpenCV's,
    the parameters, C(theta)'s range and coverage, and with ``truth_cmp``
    (lens.compare.compare_with_truth) the errors against the truth."""
    cov = coverage(fit)
    lines = _comparison_lines(fit) + _parameter_lines(fit) + _range_lines(fit, cov)
    if truth_cmp:
        lines += _truth_lines(truth_cmp)
    return "\n".join(lines)


def _board_colour(j, n):
    r, g, b = colorsys.hsv_to_rgb((j / max(n, 1)) % 1.0, 0.85, 1.0)
    return int(255 * r), int(255 * g), int(255 * b)


def coverage_png(fit: LensFit) -> np.ndarray:
    """The image frame with every fitted corner (one colour per board), the
    mirror rim's image and the field it encloses, RGB uint8 (H, W, 3)."""
    W, H = fit.calib.image_size
    img = np.full((H, W, 3), 40, np.uint8)
    u, v = mirror_field(fit.calib, step=1)
    img[v, u] = (70, 70, 90)
    rim = rim_in_image(fit.calib)
    poly = np.round(np.c_[rim["u"], rim["v"]] * 16).astype(np.int32)
    cv2.polylines(img, [poly], True, (255, 220, 0), 1, cv2.LINE_AA, shift=4)
    n = len(fit.used)
    for j in range(n):
        col = _board_colour(j, n)
        for p in fit.observations[fit.obs_board == j]:
            cv2.circle(img, (int(round(p[0] * 16)), int(round(p[1] * 16))), 3 * 16, col, -1, cv2.LINE_AA, shift=4)
    cv2.putText(img, "corners (one colour per board); rim of the mirror in yellow, its field shaded",
                (8, H - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (230, 230, 230), 1, cv2.LINE_AA)
    return img


def residuals_png(fit: LensFit, scale: float = 200.0) -> np.ndarray:
    """Reprojection residual vectors, magnified ``scale`` times, RGB uint8 (H, W, 3)."""
    W, H = fit.calib.image_size
    img = np.full((H, W, 3), 255, np.uint8)
    n = len(fit.used)
    for j in range(n):
        col = _board_colour(j, n)
        sel = fit.obs_board == j
        for p, r in zip(fit.observations[sel], fit.residuals[sel]):
            a = (int(round(p[0])), int(round(p[1])))
            b = (int(round(p[0] + scale * r[0])), int(round(p[1] + scale * r[1])))
            cv2.line(img, a, b, col, 1, cv2.LINE_AA)
            cv2.circle(img, a, 1, (0, 0, 0), -1)
    cv2.putText(img, f"reprojection residuals x {scale:g} (model - detected)", (8, H - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def correction_png(fit: LensFit, truth_k: tuple | None = None) -> np.ndarray:
    """C(theta) fitted with its 2-sigma band over the mirror's angles, beside
    the reference lenses (and the truth's k0..k3 ``truth_k`` when known),
    RGB uint8 (420, 720, 3)."""
    th_max = fit.theta_max_rad
    th = np.linspace(0.0, th_max * 1.08, 300)
    deg = np.degrees(th)
    k = fit.calib.lens.radial_correction
    c = lens_mod.correction_rad(th, k) * 1e3
    sg = fit.correction_sigma(th) * 1e3
    series = [(deg, c, (200, 30, 30), "fitted C(theta)")]
    cols = [(120, 120, 120), (60, 140, 60)]
    for (name, kk), col in zip(REFERENCE_LENSES.items(), cols):
        series.append((deg, lens_mod.correction_rad(th, kk) * 1e3, col, name))
    if truth_k is not None:
        series.append((deg, lens_mod.correction_rad(th, truth_k) * 1e3, (30, 30, 200), "truth"))
    bands = [(deg, c - 2 * sg, c + 2 * sg, (230, 120, 120), "fit +- 2 sigma")]
    vlines = [(math.degrees(th_max), (255, 160, 0), "largest angle the mirror uses")]
    return plot_png(series, "theta (degrees from the lens axis)", "C (mrad)",
                    "radial correction C(theta) = k0 + k1 theta + k2 theta^2 + k3 theta^3",
                    bands=bands, vlines=vlines)



_STYLE = """body{font-family:sans-serif;max-width:980px;margin:1em auto;color:#222}
table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}
td:first-child{text-align:left}pre{background:#f4f4f4;padding:8px;overflow-x:auto}img{max-width:100%}"""


def _png_b64(img: np.ndarray) -> str:
    return base64.b64encode(png_bytes(img)).decode("ascii")


def _tables_html(fit: LensFit) -> tuple[str, str, str, str]:
    """(per-image rows, rejected rows, parameter rows, notes) as HTML."""
    esc = html.escape
    rows = "".join(
        f"<tr><td>{esc(p['file'])}</td><td>{p['corners']}</td><td>{p['rms_px']:.4f}</td><td>{p['max_px']:.4f}</td>"
        f"<td>{p['edge_width_px']:.2f}</td></tr>" for p in fit.per_image)
    rej = "".join(f"<tr><td>{esc(n)}</td><td>{esc(r)}</td></tr>" for n, r in fit.rejected) or \
        "<tr><td colspan=2>none</td></tr>"
    prm = "".join(f"<tr><td>{n}</td><td>{fit.values[n]:.7g}</td><td>{fit.sigma[n]:.2g}</td>"
                  f"<td>{PARAM_UNITS[n]}</td></tr>" for n in fit.names)
    prm += "".join(f"<tr><td>{n}</td><td>0 (fixed)</td><td>-</td><td>{PARAM_UNITS[n]}</td></tr>" for n in fit.fixed)
    notes = "".join(f"<li>{esc(n)}</li>" for n in fit.fixed_notes)
    notes += "".join(f"<li>if {k} were freed: correlation with htf {d['corr_with_htf']:+.6f}; sigma(htf) would "
                     f"go from {d['sigma_htf_mm']:.2g} to {d['sigma_htf_if_free_mm']:.2g} mm; "
                     f"sigma({k}) {d['sigma_if_free']:.2g}</li>" for k, d in fit.degeneracy.items())
    return rows, rej, prm, notes


def report_html(fit: LensFit, truth_cmp: dict | None = None, truth_k: tuple | None = None,
                title: str = "catamap lens calibration") -> str:
    """A self-contained HTML report (PNG pictures embedded): the summary
    text, the parameters, per-image figures, the rejected images and the
    coverage, C(theta) and residual pictures."""
    esc = html.escape
    text = summary_text(fit, truth_cmp)
    rows, rej, prm, notes = _tables_html(fit)
    imgs = [("Coverage of the field of view", coverage_png(fit)),
            ("Radial correction over the angles the mirror uses", correction_png(fit, truth_k)),
            ("Residuals", residuals_png(fit))]
    figs = "".join(f"<h2>{esc(t)}</h2><img alt='{esc(t)}' src='data:image/png;base64,{_png_b64(im)}'>"
                   for t, im in imgs)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>{_STYLE}</style>
</head><body><h1>{esc(title)}</h1>
<p>Calibration base: {esc(str(fit.calib.source))}. Lens model of catamap (MODEL.md steps 1-3), fitted by robust
least squares; OpenCV's calibrateCamera (k1, k2, p1, p2, k3) on the same corners beside it.</p>
<pre>{esc(text)}</pre>
<h2>Parameters</h2><table><tr><th>parameter</th><th>value</th><th>1 sigma</th><th>unit</th></tr>{prm}</table>
<ul>{notes}</ul>
<h2>Per image</h2><table><tr><th>file</th><th>corners</th><th>RMS (px)</th><th>max (px)</th>
<th>edge width (px)</th></tr>{rows}</table>
<h2>Rejected images</h2><table><tr><th>file</th><th>reason</th></tr>{rej}</table>
{figs}
</body></html>
"""
