import json

import numpy as np
import pytest

from calibration.ft import G_W, FTCalibration, fit_ft_payload
from vfi.calib_io import CalibrationError
from vfi.geometry import euler_xyz_to_R


def _synthetic(n=10, seed=0):
    rng = np.random.default_rng(seed)
    m, c, b = 0.8, np.array([0.001, -0.002, 0.06]), rng.normal(0, 1, 6)
    Rs, W = [], []
    for _ in range(n):
        R = euler_xyz_to_R(*rng.uniform(-0.8, 0.8, 3))
        g = m * (R.T @ G_W)
        Rs.append(R)
        W.append(b + np.concatenate([g, np.cross(c, g)]) + rng.normal(0, [0.01] * 3 + [0.001] * 3))
    return Rs, np.array(W), m, c, b


def test_fit_recovers_bias_mass_com():
    Rs, W, m, c, b = _synthetic()
    cal = fit_ft_payload(Rs, W)
    assert cal.mass == pytest.approx(m, abs=0.005)
    assert np.allclose(cal.com_F, c, atol=1e-3)
    assert np.allclose(cal.bias, b, atol=0.02)
    assert np.allclose(cal.compensate(W[0], Rs[0]), 0, atol=0.05)


def test_fit_needs_enough_poses():
    Rs, W, *_ = _synthetic(3)
    with pytest.raises(ValueError, match="at least 4"):
        fit_ft_payload(Rs, W)


def test_round_trip_and_corrupt_files(tmp_path):
    Rs, W, *_ = _synthetic()
    cal = fit_ft_payload(Rs, W)
    p = str(tmp_path / "ft.json")
    cal.save(p)
    back = FTCalibration.load(p)
    assert np.allclose(back.bias, cal.bias) and back.mass == pytest.approx(cal.mass)
    with pytest.raises(CalibrationError, match="does not exist"):
        FTCalibration.load(str(tmp_path / "missing.json"))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="corrupt"):
        FTCalibration.load(str(tmp_path / "bad.json"))
    d = json.loads(open(p).read())
    d["bias"] = [0, 1]
    (tmp_path / "short.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="bias"):
        FTCalibration.load(str(tmp_path / "short.json"))
    d["schema"] = "something.else"
    (tmp_path / "other.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="not a vfi.ft_calibration"):
        FTCalibration.load(str(tmp_path / "other.json"))
