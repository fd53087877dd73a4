"""The fixed cameras as data: camera files, sets, identity, refusals."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vfi.cameras import SPEC_DIR, active_set, load_camera_file, load_camera_set
from vfi.cli import main
from vfi.config import CellConfig, parse_perturb
from vfi.errors import InputError
from vfi.paths import SHIPPED_CALIBRATION, STEREO_FILE
from vfi.provenance import ProvenanceError, check_calibration


@pytest.mark.parametrize("name", ["default", "paper", "ccir"])
def test_shipped_sets_frame_what_their_files_say(name):
    s = load_camera_set(name)
    for c in s.cameras:
        # Pixel at the working distance from the data sheets: pitch x distance / focal length.
        assert c.mm_per_px == pytest.approx(c.pixel_um * 1e-3 * c.working_distance_m * 1e3 / c.focal_mm)
        K = c.K()
        assert K[0, 0] == pytest.approx(c.focal_px) and K[:2, 2] == pytest.approx([(c.width_px - 1) / 2,
                                                                                   (c.height_px - 1) / 2])
        X = c.X_WC((0.55, 0.0, 0.08))
        aim = np.array([0.55, 0.0, 0.092])
        assert np.linalg.norm(X[:3, 3] - aim) == pytest.approx(c.working_distance_m)
        # The optical axis points at the aim point, depressed by the elevation.
        assert X[:3, 2] @ (aim - X[:3, 3]) / c.working_distance_m == pytest.approx(1.0)
        assert np.degrees(np.arcsin(-X[2, 2])) == pytest.approx(c.elevation_deg)
        assert c.window_px * c.mm_per_px == pytest.approx(c.window_mm, abs=2 * c.mm_per_px)


def test_the_first_cameras_are_the_ccir_set():
    """vfi's first fixed cameras (3150 px focal length at 1 m, 756 x 567,
    a 112 px window): records made before the cameras were data used these."""
    c = load_camera_set("ccir").cameras[0]
    assert c.focal_px == pytest.approx(3150.0) and (c.width_px, c.height_px, c.window_px) == (756, 567, 112)


def test_the_default_set_frames_the_papers_scale_over_the_panels_range():
    """The paper's ~70 um per pixel, over a field of view that holds the
    panel's whole range (+-3 cm and +-10 deg about its nominal centre, the
    ports across it): the paper's own framing covers 53 x 40 mm only."""
    d, p = load_camera_set("default").cameras[0], load_camera_set("paper").cameras[0]
    assert d.mm_per_px == pytest.approx(0.069, abs=0.002) and p.mm_per_px == pytest.approx(0.0705, abs=0.002)
    assert min(d.field_of_view_mm) > 200 and max(p.field_of_view_mm) < 60


def _copy_set(tmp_path, name="default"):
    d = tmp_path / "cams"
    shutil.copytree(SPEC_DIR / name, d)
    return d


@pytest.mark.parametrize("edit, message", [
    (("focal_mm = 50.0", "focal_mm = -5.0"), "lens.focal_mm = -5.0: must be in [2.0, 500.0]"),
    (("width_px = 4112", "width_px = 4112.5"), "sensor.width_px: expected an integer in [64, 20000]"),
    (("supersample = 2", "supersample = 0"), "readout.supersample = 0: must be in [1, 16]"),
    (("pixel_um = 3.45\n", ""), "[sensor] missing field 'pixel_um'"),
    (("[lens]", "colour = 3\n[lens]"), "unknown field 'colour'"),
    (("window_mm = 35.0", "window_mm = 80.0"), None),
])
def test_a_bad_camera_file_is_refused_naming_its_field_and_range(tmp_path, edit, message):
    d = _copy_set(tmp_path)
    f = d / "mono1.toml"
    f.write_text(f.read_text().replace(*edit, 1))
    if message is None:  # within the schema's range, but beyond the paper framing's sensor
        load_camera_file(f)
        shutil.copy(SPEC_DIR / "paper" / "mono1.toml", f)
        f.write_text(f.read_text().replace("window_mm = 35.0", "window_mm = 80.0"))
        message = "larger than the sensor's field of view"
    with pytest.raises(InputError, match="mono1.toml") as e:
        load_camera_set(d)
    assert message in str(e.value)


def test_a_set_is_known_by_its_files_content(tmp_path):
    d = _copy_set(tmp_path)
    assert load_camera_set(d).digest == load_camera_set("default").digest
    f = d / "mono2.toml"
    f.write_text(f.read_text().replace("blur_px = 0.6", "blur_px = 0.7"))
    assert load_camera_set(d).digest != load_camera_set("default").digest
    (d / "mono2.toml").unlink()
    with pytest.raises(InputError, match="holds no mono2.toml"):
        load_camera_set(d)
    with pytest.raises(InputError, match="no such directory"):
        load_camera_set(tmp_path / "nowhere")


def test_a_stereo_calibration_taught_with_other_cameras_is_refused(tmp_path, monkeypatch):
    """The shipped stereo.json names the set it was taught with; a cell with
    another set (--cameras) must re-teach it, and a file taught before the
    cameras were data counts as taught with the first set (ccir)."""
    cell = CellConfig()
    assert check_calibration(SHIPPED_CALIBRATION, (STEREO_FILE,), cell.hardware())
    monkeypatch.setenv("VFI_CAMERAS", "paper")
    other = CellConfig()
    assert other.cameras.startswith("paper@")
    with pytest.raises(ProvenanceError, match="another cell .cameras default@"):
        check_calibration(SHIPPED_CALIBRATION, (STEREO_FILE,), other.hardware())
    old = json.loads((Path(SHIPPED_CALIBRATION) / STEREO_FILE).read_text())
    old["provenance"]["cell_hardware"].pop("cameras")
    (tmp_path / STEREO_FILE).write_text(json.dumps(old))
    with pytest.raises(ProvenanceError, match="cameras ccir@"):
        check_calibration(str(tmp_path), (STEREO_FILE,), other.hardware())
    monkeypatch.setenv("VFI_CAMERAS", "ccir")
    assert check_calibration(str(tmp_path), (STEREO_FILE,), CellConfig().hardware())


def test_a_cell_of_other_cameras_than_the_process_uses_is_refused(monkeypatch):
    cell = CellConfig()
    monkeypatch.setenv("VFI_CAMERAS", "paper")
    with pytest.raises(InputError, match="choose the set with --cameras"):
        cell.validate()
    with pytest.raises(InputError, match="--perturb cameras: the fixed cameras are chosen with --cameras"):
        parse_perturb(["cameras=paper"])
    assert active_set().name == "paper"


def test_cameras_option_errors_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--cameras", str(tmp_path / "nowhere"), "eval", "approach", "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and "--cameras" in capsys.readouterr().err and not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        main(["--cameras", "paper", "--cameras", "ccir", "eval", "approach"])
    assert "given 2 times" in capsys.readouterr().err
