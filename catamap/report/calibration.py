"""The HTML report of the automatic mode (``catamap calibrate --report``):
overlay, features, parameters (base -> found, and from which feature),
constraints, the field-line fit's section, the map's figures and the
timings."""

from __future__ import annotations

import numpy as np

from catamap.calibrate.from_features import features_dict
from catamap.calibrate.pipeline import CalibrationResult
from catamap.maps.distance_map import preview_rgb
from catamap.report.html import Report
from catamap.report.overlay import overlay


def _feature_rows(d: dict) -> list:
    """Rows [feature, value] of the FEATURES.json document ``d``."""
    rim = d["rim"]
    rows = [["rim centre (u, v) px", f"{rim['center_px'][0]:.2f}, {rim['center_px'][1]:.2f}"],
            ["rim radius px", f"{rim['radius_px']:.2f}"],
            ["rim inside the frame", f"{100 * rim['visible_fraction']:.0f} %"],
            ["rim edges found on", f"{100 * rim['support_fraction']:.0f} % of its visible length "
                                   f"(rms {rim['rms_px']:.2f} px)"]]
    if d.get("lens"):
        lc = d["lens"]["center_px"]
        rows.append(["lens centre (apex image) px", f"{lc[0]:.2f}, {lc[1]:.2f}"])
    if d.get("body"):
        rows.append(["robot centre (image) px", f"{d['body']['center_px'][0]:.2f}, {d['body']['center_px'][1]:.2f}"])
        rows.append(["heading (image angle)", f"{d['body']['heading_deg']:.2f} deg"])
    for i, p in enumerate(d.get("posts") or []):
        rows.append([f"post {i + 1}", f"{p['angle_deg']:.2f} deg, {p['width_deg']:.2f} deg wide"])
    return rows


def _parameters_section(rep: Report, result: CalibrationResult) -> None:
    ps = result.parameters
    rep.section("Parameters from the features")
    prow = []
    for k, p in ps.values.items():
        prow.append([k, p.initial if p.initial is not None else "", p.value, p.source, p.formula])
    rep.table(["key", "base", "found", "from", "how"], prow)
    tl = ps.derived.get("thin_lens")
    if tl:
        rep.paragraph(f"Thin lens (the chapter's first guess): B = 2 r su = {tl['B_mm']:.3f} mm, "
                      f"G = {tl['G_mm']:.1f} mm, "
                      f"G/B = {tl['magnification']:.2f}, g = f (1 + G/B) = {tl['g_mm']:.1f} mm, "
                      f"mtf = g - depth = {tl['mtf_mm']:.1f} mm (exact solve: "
                      f"{result.calib.mirror.apex_height_mm:.2f} mm).")
    top = ps.derived.get("robot_top")
    if top:
        say = f"Robot top: {top['top_below_pinhole_mm']:.1f} mm below the pinhole ({top.get('source', '')})"
        if "implied_radius_mm" in top:
            say += (f"; the body's circle there has a radius of {top['implied_radius_mm']:.0f} mm, and 100 mm of "
                    f"depth moves the centre read on it by {top['centre_mm_per_100mm']:.1f} mm and its radius by "
                    f"{top['radius_mm_per_100mm']:.0f} mm")
        rep.paragraph(say + ".")
    crow = []
    for name, c in ps.constraints.items():
        if "measured_px" in c:
            crow.append([name, c["measured_px"], c["predicted_px"], c["measured_px"] - c["predicted_px"]])
    if crow:
        rep.paragraph("Observations that the calibration reproduces (a later fit should keep them):")
        rep.table(["observation", "measured px", "predicted px", "residual px"], crow)
    rep.paragraph("Kept from the base calibration (the image cannot give them): focal length, lens distortion, "
                  "mirror shape, mirror height hmf, ground tilt.")


def _map_section(rep: Report, dm) -> None:
    rep.section("Distance map")
    rrows = []
    for R in (1000.0, 2000.0, 3000.0, 5000.0):
        s = dm.resolution_at(R)
        rrows.append([f"{R / 1000:.0f} m", s["median"] if s["count"] else "not in view", s["count"]])
    rep.paragraph(f"{100 * dm.valid.mean():.1f} % of the pixels valid.")
    rep.table(["radius", "resolution mm/px (median)", "pixels"], rrows)
    rep.image(preview_rgb(dm), "map preview: hue by ground azimuth, rings every 0.5 m")


def _verdict_rows(ev: dict) -> list:
    """Rows [evidence, value] of a verdict's evidence."""
    rows = []
    if "median_residual_px" in ev:
        rows += [["line pixels fitted", ev["line_pixels"]],
                 ["median distance to the lines", f"{ev['median_residual_px']:.2f} px"],
                 ["90th percentile", f"{ev['p90_residual_px']:.2f} px"],
                 ["explained (within 1 px of a line)", f"{100 * ev['explained_share']:.0f} %"],
                 ["directions covered (of 12)", ev["sectors_covered"]],
                 ["explained lines reach", f"{ev['explained_range_mm'] / 1000:.1f} m"],
                 ["largest parameter move", f"{ev['largest_move']['key']}: "
                                            f"{ev['largest_move']['prior_sigmas']:+.2f} prior spreads"]]
    rec = ev.get("line_recall")
    if rec and rec.get("recall") is not None:
        rows.append(["field lines in view that were seen", f"{100 * rec['recall']:.0f} % of {rec['predicted']}"])
    spin = ev.get("spin")
    if spin:
        sig = "unknown" if spin.get("sigma_deg") is None else f"{spin['sigma_deg']:.2f} deg"
        at1 = f", {spin['error_at_1m_mm']:.1f} mm at 1 m" if spin.get("error_at_1m_mm") is not None else ""
        res = f" (resolution {spin['resolution_1m_mm']:.1f} mm)" if spin.get("resolution_1m_mm") else ""
        rows.append(["sensor spin from", f"{spin['source']}; uncertainty {sig}{at1}{res}"])
    centre = ev.get("centre")
    if centre:
        top = f"; {centre['top_sigma_mm']:.1f} mm from the top's assumed depth" if "top_sigma_mm" in centre else ""
        rows.append(["robot centre from", f"{centre['source']}; {centre['offset_mm'][0]:.1f}, "
                                          f"{centre['offset_mm'][1]:.1f} mm off the mirror axis{top}"])
    seen = [m for m in ev.get("map_sigma") or [] if m.get("sigma_mm") is not None]
    if seen:
        rows.append(["the map's spread the fit leaves (one sigma)",
                     ", ".join(f"{m['sigma_mm']:.1f} mm at {m['r_mm'] / 1000:.0f} m "
                               f"(resolution {m['resolution_mm_per_px']:.1f})" for m in seen)])
    choice = ev.get("field_choice")
    if choice:
        rows.append(["field (auto)", f"{choice['best']}; runner-up {choice['runner_up']}, margin {choice['margin']}"])
    return rows


def _verdict_section(rep: Report, verdict) -> None:
    rep.section(f"Verdict: {verdict.status}")
    for r in verdict.reasons:
        rep.paragraph(r, "bad")
    for n in verdict.notes:
        rep.paragraph("Note: " + n)
    rep.table(["evidence", "value"], _verdict_rows(verdict.evidence))


def build_report(result: CalibrationResult, image: np.ndarray, image_name: str, base_name: str) -> Report:
    """The HTML report of the full automatic mode.

    Parameters
    ----------
    result : CalibrationResult
        catamap.calibrate.pipeline.calibrate's result.
    image : (H, W, 3) uint8
        The frame.
    image_name, base_name : str
        Named in the report.

    Returns
    -------
    Report
        Overlay, features, parameters (base -> found, and from which
        feature), constraints, the extra sections, the map's figures and
        the timings; ``.to_html()`` gives the text.
    """
    feats = result.features
    rep = Report(f"catamap calibrate: {image_name}")
    rep.paragraph(f"Base calibration: {base_name}. Total time {result.timings_ms['total']:.0f} ms "
                  f"(features {result.timings_ms['features']:.0f}, parameters {result.timings_ms['parameters']:.0f}"
                  + (f", map {result.timings_ms['map']:.0f}" if "map" in result.timings_ms else "") + " ms).")
    if result.verdict is not None:
        _verdict_section(rep, result.verdict)
    rep.section("Features")
    rep.image(overlay(image, feats, result.mask),
              "green: rim circle (yellow dots: its edge points); cyan: lens; yellow: body outline; "
              "red: heading; magenta: posts; darkened: masked pixels")
    rep.table(["feature", "value"], _feature_rows(features_dict(feats, result.parameters)))
    _parameters_section(rep, result)
    for title, html_text in result.sections:
        rep.section(title)
        rep.html(html_text() if callable(html_text) else html_text)
    if result.dmap is not None:
        _map_section(rep, result.dmap)
    return rep
