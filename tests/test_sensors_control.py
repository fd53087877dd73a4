import numpy as np
import pytest

from vfi.config import CellConfig, parse_perturb
from vfi.control.impedance import (
    cartesian_impedance_torque,
    held_impedance_torque,
    impedance_terms,
    pose_error_twist,
    stiffness_sqrt,
)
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


def test_a_batch_of_ft_readings_is_the_model_in_time_order():
    """measure_batch: one reading is measure's; a long batch of a constant
    wrench has the model's white noise around it and a drift that walks on
    from where the batch started and is carried to the next reading."""
    w = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    a, b = FTSensorModel(rng=np.random.default_rng(3)), FTSensorModel(rng=np.random.default_rng(3))
    assert np.array_equal(a.measure(w, 0.002), b.measure_batch(w[None], 0.002)[0])
    s = FTSensorModel(rng=np.random.default_rng(4), drift_sigma=np.zeros(6))
    r = s.measure_batch(np.tile(w, (4000, 1)), 0.002)
    assert np.allclose(r.std(axis=0)[:3], s.noise_sigma[:3], rtol=0.1)
    assert np.allclose(r.mean(axis=0), w, atol=0.01)
    d = FTSensorModel(rng=np.random.default_rng(5), noise_sigma=np.zeros(6), resolution=np.full(6, 1e-12))
    r = d.measure_batch(np.zeros((2500, 6)), 0.002)
    # A random walk: steps of drift_sigma * sqrt(dt); after 5 s a spread of
    # drift_sigma * sqrt(5); the model keeps its end for the next reading.
    steps = np.diff(r, axis=0) / (d.drift_sigma * np.sqrt(0.002))
    assert np.allclose(steps.std(axis=0), 1.0, rtol=0.1) and np.allclose(d.drift, r[-1])
    assert np.all(np.abs(r[-1]) < 5 * d.drift_sigma * np.sqrt(5))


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


def test_the_held_law_is_the_full_law_at_its_configuration_and_first_order_off_it():
    """The two-rate law: with the terms of q_0, at q_0 it gives the full law's
    torque; a small joint motion dq_j moves the tool by J dq_j and the held law
    sees the pose error that motion leaves (the full law evaluated with the
    error carried by J), while the motion's damping acts through J dq."""
    from vfi.control.robot_model import HOME_Q, PandaModel

    model = PandaModel()
    q0 = np.r_[HOME_Q, 0.02, 0.02]
    dq = np.r_[0.05 * np.ones(7), 0.0, 0.0]
    st = model.state(q0, dq)
    K = np.diag([2000.0] * 3 + [60.0] * 3)
    X_WD = make_pose(rot_z(0.01) @ st.X_WT[:3, :3], st.X_WT[:3, 3] + np.array([0.002, -0.001, 0.0005]))
    t = impedance_terms(st.J, st.M, st.h, q0[:7], stiffness_sqrt(K))
    full = cartesian_impedance_torque(st.J, st.M, st.h, pose_error_twist(st.X_WT, X_WD), dq[:7], K, q0[:7], q0[:7])
    e0 = pose_error_twist(st.X_WT, X_WD)
    assert np.allclose(held_impedance_torque(t, e0, q0[:7], dq[:7], K, q0[:7]), full, atol=1e-9)
    dq_j = np.r_[1e-4 * np.arange(1, 8)]
    q1 = q0[:7] + dq_j
    e1 = e0 - st.J @ dq_j
    expect = cartesian_impedance_torque(st.J, st.M, st.h, e1, dq[:7], K, q1, q0[:7])
    assert np.allclose(held_impedance_torque(t, e0, q1, dq[:7], K, q0[:7]), expect, atol=1e-9)
    # And first order: the full law at q1 differs by far less than the error's own torque.
    st1 = model.state(np.r_[q1, 0.02, 0.02], dq)
    e_true = pose_error_twist(st1.X_WT, X_WD)
    assert np.linalg.norm(e_true - e1) < 1e-2 * np.linalg.norm(e1)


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
