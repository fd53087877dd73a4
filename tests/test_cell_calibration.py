"""The run's calibration, read and checked once by the runner: what the
policy is given is what the files' own loaders read, across the cell
protocol bit for bit, and only what the policy declares."""

import json
import shutil

import numpy as np
import pytest

from calibration.stereo import StereoCalibration
from calibration.wrist import load_wrist_calibration
from vfi.cell_calibration import CellCalibration, StereoCameras
from vfi.config import CellConfig
from vfi.hardware import WRIST_K_NOMINAL, X_HC_CAD
from vfi.paths import SHIPPED_CALIBRATION, STEREO_FILE, WRIST_FILE
from vfi.perception.approach_model import nominal_mono_cameras
from vfi.protocol import decode, encode
from vfi.provenance import ProvenanceError, check_calibration

BOTH = (WRIST_FILE, STEREO_FILE)


def test_what_crosses_is_what_the_loaders_read():
    hw = CellConfig().hardware()
    cal = decode(encode(CellCalibration.read(SHIPPED_CALIBRATION, BOTH, hw)))
    assert cal.files == check_calibration(SHIPPED_CALIBRATION, BOTH, hw)
    w = load_wrist_calibration(f"{SHIPPED_CALIBRATION}/{WRIST_FILE}")
    assert np.array_equal(cal.wrist.K, w.K) and np.array_equal(cal.wrist.X_HC, w.X_HC)
    assert np.array_equal(cal.wrist.dist, w.dist) and cal.wrist.method == w.method != "nominal"
    s = StereoCalibration.load(f"{SHIPPED_CALIBRATION}/{STEREO_FILE}")
    assert np.array_equal(cal.stereo.G, s.G) and cal.stereo.zeros.keys() == s.zeros.keys()
    for t in s.zeros:
        a, b = cal.stereo.zero(t), s.zero(t)
        for f in ("offset_px", "slope_px_per_deg", "angle_deg", "scatter_px"):
            assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), (t, f)
    assert cal.stereo.zero("no-such-type") is None
    drawn = nominal_mono_cameras(CellConfig().nominal().panel_xyz)
    for c, d in zip(cal.stereo.cameras(drawn), s.cameras(drawn)):
        assert np.array_equal(c.K, d.K) and np.array_equal(c.X_WC, d.X_WC)
    moved = StereoCameras(s.G, np.array([[1.0, 2.0], [3.0, 4.0]])).cameras(drawn)
    assert [list(c.K[:2, 2] - d.K[:2, 2]) for c, d in zip(moved, drawn)] == [[1.0, 2.0], [3.0, 4.0]]


def test_nominal_is_the_data_sheet_and_reads_nothing(tmp_path):
    for cal in (CellCalibration.nominal(), CellCalibration.read(None, BOTH, CellConfig().hardware())):
        assert cal.files == {} and cal.stereo is None and cal.wrist.method == "nominal"
        assert np.array_equal(cal.wrist.K, WRIST_K_NOMINAL) and np.array_equal(cal.wrist.X_HC, X_HC_CAD)


def test_only_declared_files_are_read_and_stereo_only_with_fixed_cameras(tmp_path):
    shutil.copy(f"{SHIPPED_CALIBRATION}/{WRIST_FILE}", tmp_path)
    wrist_only = CellCalibration.read(str(tmp_path), (WRIST_FILE,), CellConfig().hardware())
    assert wrist_only.stereo is None and set(wrist_only.files) == {WRIST_FILE}
    assert CellCalibration.read(str(tmp_path), (), CellConfig().hardware()).wrist is None
    # No fixed cameras: nothing for stereo.json to calibrate, so it is neither needed nor read.
    no_cams = CellCalibration.read(str(tmp_path), BOTH, CellConfig(approach_cameras=False).hardware())
    assert no_cams.stereo is None and set(no_cams.files) == {WRIST_FILE}
    with pytest.raises(ProvenanceError, match="lacks stereo.json"):
        CellCalibration.read(str(tmp_path), BOTH, CellConfig().hardware())


def test_a_corrupt_file_is_refused_when_read(tmp_path):
    from vfi.errors import InputError

    d = json.loads(open(f"{SHIPPED_CALIBRATION}/{WRIST_FILE}").read())
    d["X_HC"][0] = 7.0  # no longer a rigid transform
    (tmp_path / WRIST_FILE).write_text(json.dumps(d))
    with pytest.raises(InputError, match="not a rigid transform"):
        CellCalibration.read(str(tmp_path), (WRIST_FILE,), CellConfig().hardware())


def test_a_policy_that_did_not_declare_the_wrist_file_is_told_so():
    from policies.vision import wrist_camera

    with pytest.raises(RuntimeError, match="declare wrist.json"):
        wrist_camera(CellCalibration())
