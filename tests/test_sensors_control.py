import numpy as np
import pytest

from vfi.config import CellConfig, parse_perturb
from vfi.control.impedance import cartesian_impedance_torque, pose_error_twist
from vfi.control.motion import interpolate_poses, rectangular_search_path
from vfi.geometry import make_pose, rot_z
from vfi.sensors import DepthNoiseModel, FTSensorModel, filter_step, make_ft_filter


def test_depth_noise_matches_model():
    m = DepthNoiseModel(dropout=0.0)
    rng = np.random.default_rng(1)
    z = np.full((200, 200), 0.40, np.float32)
    d = m.apply(z, rng)
    valid = d[d > 0]
    assert valid.size == z.size
    assert np.std(valid) == pytest.approx(float(m.sigma(np.float32(0.40))) + 0.001 / np.sqrt(12) * 0.3, rel=0.25)
    assert np.all(np.abs(np.round(valid / m.depth_unit) * m.depth_unit - valid) < 1e-6)
    # sigma grows with z^2.
    assert m.sigma(0.6) / m.sigma(0.3) == pytest.approx(4.0)


def test_depth_invalid_at_discontinuities_and_holes():
    m = DepthNoiseModel(dropout=0.0)
    z = np.full((100, 100), 0.30, np.float32)
    z[40:50, 30:70] = 0.309  # a 9 mm deep opening, 10 px tall
    d = m.apply(z, np.random.default_rng(0))
    assert (d[40:50, 30:70] == 0).mean() > 0.9
    assert (d[:20] > 0).all()
    assert (m.apply(np.full((10, 10), 0.05, np.float32), np.random.default_rng(0)) == 0).all()


def test_ft_model_quantises_and_filter_converges():
    s = FTSensorModel(rng=np.random.default_rng(0))
    r = s.measure(np.array([1.0, 2.0, 3.0, 0.01, 0.02, 0.03]), 0.002)
    assert np.allclose(np.round(r[:3] * 16), r[:3] * 16)
    kf = make_ft_filter(0.002)
    for _ in range(100):
        out = filter_step(kf, s.measure(np.array([0, 0, 10.0, 0, 0, 0]), 0.002))
    assert out[2] == pytest.approx(10.0, abs=0.1)


def test_impedance_law_zero_error_gives_gravity_and_pulls_towards_target():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(6, 7))
    A = rng.normal(size=(7, 7))
    M = A @ A.T + 7 * np.eye(7)
    h = rng.normal(size=7)
    q = np.zeros(7)
    K = np.array([1000.0] * 3 + [50.0] * 3)
    tau0 = cartesian_impedance_torque(J, M, h, np.zeros(6), np.zeros(7), K, q, q)
    assert np.allclose(tau0, h)
    e = np.array([0.01, 0, 0, 0, 0, 0])
    tau = cartesian_impedance_torque(J, M, h, e, np.zeros(7), K, q, q)
    # Task-space force J^+T (tau - h) equals K e.
    F = np.linalg.pinv(J.T) @ (tau - h)
    assert np.allclose(F, K * e, atol=1e-6)


def test_pose_error_twist_and_interpolation():
    X1 = make_pose(rot_z(0.2), [0.1, 0, 0])
    e = pose_error_twist(np.eye(4), X1)
    assert np.allclose(e, [0.1, 0, 0, 0, 0, 0.2])
    path = interpolate_poses(np.eye(4), X1, 4)
    assert np.allclose(path[-1], X1) and np.allclose(path[1][:3, 3], [0.05, 0, 0])
    pts = rectangular_search_path(np.eye(4), 0.2, 0.1, 3)
    assert len(pts) == 6 and np.allclose(pts[0][:3, 3], [-0.1, -0.05, 0])


def test_perturb_parsing_errors():
    assert parse_perturb(["panel_pos_range=0.01"]).panel_pos_range == 0.01
    with pytest.raises(ValueError, match="unknown key"):
        parse_perturb(["nope=1"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        parse_perturb(["panel_pos_range"])
    with pytest.raises(ValueError, match="cannot parse"):
        parse_perturb(["n_ports=five"])
    with pytest.raises(ValueError, match="panel_rot_range_deg"):
        parse_perturb(["panel_rot_range_deg=45"])
    with pytest.raises(ValueError, match="n_ports"):
        CellConfig(n_ports=2).validate()
