"""`catamap calibrate` and `catamap features` on frames unlike the reference
robot's: another size with no base, and an unknown mirror."""

import numpy as np

from catamap.cli import main
from catamap.model import calibration as calib_mod
from catamap.synth import render
from catamap.synth.scene import load_scene
from catamap.util.fileio import write_png


def _other_size(tmp_path):
    ref = calib_mod.reference()
    true = ref.with_values({"camera.image_size_px": [800, 600],
                            "camera.pixel_pitch_mm": [0.8 * p for p in ref.camera.pixel_pitch_mm]})
    img, _ = render.render(true, load_scene("reference"), supersample=1)
    path = tmp_path / "frame800.png"
    write_png(path, img)
    return path, true


def test_a_frame_of_another_size_needs_no_base(tmp_path, capsys):
    path, true = _other_size(tmp_path)
    assert main(["features", str(path), "-o", str(tmp_path / "f.json")]) == 0
    out = tmp_path / "c.yaml"
    rc = main(["calibrate", str(path), "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    c = calib_mod.load(out)
    assert c.image_size == (800, 600)
    # the start made from the frame is the set-up: same optics at the rim
    assert np.allclose(c.camera.pixel_pitch_mm, true.camera.pixel_pitch_mm, rtol=0.02)


def test_unknown_mirror_options_are_checked(tmp_path, capsys):
    path, _ = _other_size(tmp_path)
    rc = main(["calibrate", str(path), "--mirror", "unknown", "-o", str(tmp_path / "c.yaml")])
    assert rc == 2 and "--field" in capsys.readouterr().err
    rc = main(["calibrate", str(path), "--mirror", "unknown", "--field", "msl2023", "--base", "x.yaml",
               "-o", str(tmp_path / "c.yaml")])
    assert rc == 2 and "no base" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
