"""The calibration file: exact keys, validation with clear errors."""

import math

import pytest
import yaml

from catamap.model import calibration as calib_mod
from catamap.model.calibration import CalibrationError

REF_KEYS = {
    "camera": ["image_size_px", "pixel_pitch_mm", "focal_mm", "flip_horizontal", "ccd_offset_mm", "ccd_rotation_deg"],
    "lens": ["radial_correction"],
    "mirror": ["profile", "A_mm2", "B_mm2", "rim_radius_mm", "apex_height_mm", "axis_offset_mm"],
    "ground": ["mirror_height_mm", "tilt_deg"],
    "robot": ["center_offset_mm"],
}


def _doc(ref):
    return yaml.safe_load(ref.to_yaml())


def test_reference_has_exactly_the_documented_keys_and_values(ref):
    doc = _doc(ref)
    assert doc["catamap"] == 1
    for section, keys in REF_KEYS.items():
        assert list(doc[section]) == keys
    assert doc["camera"]["focal_mm"] == 4.56
    assert doc["lens"]["radial_correction"] == [0.0, 0.0, 0.001, 0.0045]
    assert doc["mirror"]["apex_height_mm"] == 110.0 and doc["ground"]["mirror_height_mm"] == 680.0


def test_round_trip_through_a_file(ref, tmp_path):
    c = ref.with_values({"camera.ccd_offset_mm[0]": 0.1, "ground.tilt_deg": [1.0, -0.5]})
    p = tmp_path / "c.yaml"
    c.save(p)
    c2 = calib_mod.load(p)
    assert c2 == c
    assert c2.get("camera.ccd_offset_mm[0]") == 0.1
    assert c2.get("mirror.A_mm2") == 1000.0


def _bad(ref, tmp_path, mutate):
    doc = _doc(ref)
    mutate(doc)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError) as e:
        calib_mod.load(p)
    assert str(p) in str(e.value)
    return e.value


@pytest.mark.parametrize("mutate, key, words", [
    (lambda d: d["camera"].update(focal=4.5), "camera.focal", "unknown key"),
    (lambda d: d["camera"].pop("focal_mm"), "camera.focal_mm", "missing"),
    (lambda d: d.pop("ground"), "ground", "missing section"),
    (lambda d: d["camera"].update(focal_mm="4.5mm"), "camera.focal_mm", "number"),
    (lambda d: d["camera"].update(focal_mm=math.nan), "camera.focal_mm", "finite"),
    (lambda d: d["camera"].update(focal_mm=0.0), "camera.focal_mm", "> 0"),
    (lambda d: d["camera"].update(focal_mm=-4.56), "camera.focal_mm", "> 0"),
    (lambda d: d["mirror"].update(rim_radius_mm=0), "mirror.rim_radius_mm", "> 0"),
    (lambda d: d["ground"].update(tilt_deg=[40.0, 0.0]), "ground.tilt_deg[0]", "<= 20"),
    (lambda d: d["camera"].update(ccd_rotation_deg=[0, 0]), "camera.ccd_rotation_deg", "list of 3"),
    (lambda d: d["camera"].update(image_size_px=[640.5, 480]), "camera.image_size_px[0]", "whole number"),
    (lambda d: d["camera"].update(flip_horizontal="no"), "camera.flip_horizontal", "true or false"),
    (lambda d: d["mirror"].update(profile="parabolic"), "mirror.profile", "one of"),
    (lambda d: d["mirror"].pop("B_mm2"), "mirror.B_mm2", "missing"),
    (lambda d: d["mirror"].update(radius_mm=3.0), "mirror.radius_mm", "unknown key"),
    (lambda d: d.update(catamap=2), "catamap", "version"),
    (lambda d: d["lens"].update(radial_correction=[0, 0, math.inf, 0]), "lens.radial_correction[2]", "finite"),
])
def test_bad_values_name_the_file_key_and_expectation(ref, tmp_path, mutate, key, words):
    err = _bad(ref, tmp_path, mutate)
    assert err.key == key
    assert words in str(err)


def test_unreadable_files(tmp_path):
    with pytest.raises(CalibrationError, match="no such file"):
        calib_mod.load(tmp_path / "missing.yaml")
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CalibrationError, match="not a text file"):
        calib_mod.load(p)
    p.write_text("camera: [unclosed")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        calib_mod.load(p)
    p.write_text("- a list")
    with pytest.raises(CalibrationError, match="mapping"):
        calib_mod.load(p)


def test_other_profiles_load_and_validate(ref):
    doc = _doc(ref)
    m = doc["mirror"]
    for k in ("A_mm2", "B_mm2"):
        m.pop(k)
    conic = {**doc, "mirror": {**m, "profile": "conic", "radius_mm": 31.6227766, "conic_constant": -2.0}}
    assert calib_mod.from_dict(conic).profile().depth_mm == pytest.approx(15.547, abs=1e-3)
    asph = {**doc, "mirror": {**m, "profile": "asphere", "radius_mm": 31.6227766, "conic_constant": -2.0,
                              "coefficients": [1e-6, -1e-10]}}
    assert calib_mod.from_dict(asph).profile().depth_mm > 15.547
    # an ellipsoid whose surface closes before the rim is refused
    bad = {**doc, "mirror": {**m, "profile": "conic", "radius_mm": 20.0, "conic_constant": 0.0}}
    with pytest.raises(CalibrationError, match="mirror.radius_mm.*does not reach the rim"):
        calib_mod.from_dict(bad, "x.yaml")
    table = {**doc, "mirror": {**m, "profile": "tabulated", "table_mm": [[0, 0], [10, 1], [5, 2], [40, 3]]}}
    with pytest.raises(CalibrationError, match="increasing"):
        calib_mod.from_dict(table, "x.yaml")
    short = {**doc, "mirror": {**m, "profile": "tabulated", "table_mm": [[0, 0], [10, 1], [20, 2], [30, 3]]}}
    with pytest.raises(CalibrationError, match="before the rim"):
        calib_mod.from_dict(short, "x.yaml")


def test_with_values_validates(ref):
    with pytest.raises(CalibrationError, match="camera.focal_mm"):
        ref.with_values({"camera.focal_mm": -1.0})
    with pytest.raises(CalibrationError, match="no such parameter"):
        ref.with_values({"camera.zoom": 2.0})


def test_fast_path_sets_one_asphere_coefficient(ref):
    """with_values(validate=False), the fitting loops' path, sets one entry
    of a list-valued mirror key as the validated path does."""
    doc = ref.to_dict()
    doc["mirror"] = {"profile": "asphere", "radius_mm": 31.6, "conic_constant": -2.0, "coefficients": [0.0, 0.0],
                     "rim_radius_mm": 35.0, "apex_height_mm": 110.0, "axis_offset_mm": [0.0, 0.0]}
    c = calib_mod.from_dict(doc, "asphere.yaml")
    for validate in (True, False):
        d = c.with_values({"mirror.coefficients[1]": 1e-9, "mirror.conic_constant": -1.9}, validate=validate)
        assert d.mirror.shape["coefficients"] == (0.0, 1e-9)
        assert d.get("mirror.coefficients[1]") == 1e-9
        assert d.mirror.shape["conic_constant"] == -1.9
