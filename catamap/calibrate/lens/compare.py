"""A lens fit against the truth and against the mirror's field: the
renderer's truth (focal length, principal point, C(theta), ray angles,
detector error), the corners' coverage of the mirror's field, and the
reference lenses of MODEL.md to compare C(theta) with."""

from __future__ import annotations

import numpy as np

from catamap.calibrate.lens.fit import LensFit
from catamap.calibrate.lens.mirror_angles import mirror_field, theta_range_of_mirror
from catamap.model import lens as lens_mod
from catamap.model import trace
from catamap.model.calibration import from_dict

# radial correction (k0, k1, k2, k3) of the lenses MODEL.md describes
REFERENCE_LENSES = {"4 mm lens (MODEL.md)": (0.0, 0.0, 0.001, 0.0045),
                    "6 mm lens (MODEL.md)": (0.0, 0.0, 0.0002, 0.00075)}


def corner_thetas(fit: LensFit) -> np.ndarray:
    """Sensor-side angle theta (radians) of every fitted corner's pixel."""
    d = trace.camera_rays_from_pixel(fit.calib, fit.observations[:, 0], fit.observations[:, 1])
    th_out = np.arccos(np.clip(d[:, 1], -1, 1))
    k0, k1, k2, k3 = fit.calib.lens.radial_correction
    return np.array([lens_mod.theta_in_from_out(t, k0, k1, k2, k3) for t in th_out])


def coverage(fit: LensFit, radius_px: float = 40.0) -> dict:
    """How much of the mirror's field the corners cover: the fraction of the
    mirror's pixels within ``radius_px`` of a corner, and the corners' largest
    angle against the mirror's (radians)."""
    from scipy.spatial import cKDTree  # deferred: scipy.spatial costs 0.18 s at start-up

    u, v = mirror_field(fit.calib, step=4)
    tree = cKDTree(fit.observations)
    dist, _ = tree.query(np.c_[u, v], distance_upper_bound=radius_px)
    th = corner_thetas(fit)
    return {"fraction_within": float(np.isfinite(dist).mean()), "radius_px": radius_px,
            "corner_theta_max_rad": float(th.max()), "mirror_theta_max_rad": fit.theta_max_rad}


def compare_with_truth(fit: LensFit, truth: dict) -> dict:
    """Errors of a fit against a truth.json (catamap.synth.chessboard): focal
    length, principal point, C(theta) over the mirror's angles, the ray
    angle over the mirror's pixels, and the detector's corner error.
    ``truth``: the parsed truth.json (``calibration``, ``boards``)."""
    true = from_dict(truth["calibration"], "truth.json")
    fitted = fit.calib
    f_true, f_fit = true.camera.focal_mm, fitted.camera.focal_mm
    theta_max = theta_range_of_mirror(true)
    th = np.linspace(0.0, theta_max, 400)
    dC = lens_mod.correction_rad(th, fitted.lens.radial_correction) - lens_mod.correction_rad(
        th, true.lens.radial_correction)
    u, v = mirror_field(true, step=4)
    d_true = trace.camera_rays_from_pixel(true, u, v)
    d_fit = trace.camera_rays_from_pixel(fitted, u, v)
    ang = np.arccos(np.clip(np.sum(d_true * d_fit, axis=1), -1, 1))
    su, sv = true.camera.pixel_pitch_mm
    ddx = (fitted.camera.ccd_offset_mm[0] - true.camera.ccd_offset_mm[0]) / su
    ddz = (fitted.camera.ccd_offset_mm[1] - true.camera.ccd_offset_mm[1]) / sv
    # detector error: detected corners against the true corner pixels
    by_name = {b["file"]: np.asarray(b["corners_px"]) for b in truth["boards"]}
    det_err = []
    for i in fit.used:
        d = fit.detections[i]
        tc = by_name.get(d.path.name)
        if tc is None:
            continue
        ok = np.all(np.isfinite(d.corners), axis=1)
        dist = np.linalg.norm(d.corners[ok][:, None, :] - tc[None], axis=2)
        det_err.append(dist.min(axis=1))
    det_err = np.concatenate(det_err) if det_err else np.array([np.nan])
    sig_C = fit.correction_sigma(th)
    return {"focal_true_mm": f_true, "focal_fit_mm": f_fit, "focal_error_pct": 100 * (f_fit - f_true) / f_true,
            "focal_opencv_mm": fit.opencv["fx_mm"],
            "focal_opencv_error_pct": 100 * (fit.opencv["fx_mm"] - f_true) / f_true,
            "principal_point_error_px": (float(ddx), float(ddz)),
            "theta_max_rad": theta_max, "C_max_abs_error_rad": float(np.abs(dC).max()),
            "C_true_at_theta_max_rad": float(lens_mod.correction_rad(theta_max, true.lens.radial_correction)),
            "C_sigma_max_rad": float(sig_C.max()),
            "C_error_over_sigma_max": float(np.max(np.abs(dC[1:]) / np.maximum(sig_C[1:], 1e-300))),
            "ray_angle_error_max_rad": float(ang.max()), "ray_angle_error_rms_rad": float(np.sqrt(np.mean(ang ** 2))),
            "k_true": list(true.lens.radial_correction), "k_fit": list(fitted.lens.radial_correction),
            "rms_px": fit.rms_px, "rms_opencv_px": fit.opencv["rms_px"],
            "detector_rms_px": float(np.sqrt(np.mean(det_err ** 2))), "detector_max_px": float(det_err.max())}

