"""The conditions vision cannot fix, as cell settings: drawn per cell (or per
episode), of the stated magnitude, off by default without moving any other
draw, and acting in the simulation."""

import numpy as np
import pytest

from tasks.panel_insert import _hardware
from vfi.config import CellConfig, parse_perturb
from vfi.geometry import inv, pose_error
from vfi.hardware import mono_camera_poses


def test_off_by_default_and_the_other_draws_unchanged():
    base = _hardware(CellConfig())
    on = _hardware(parse_perturb(["mono_mount_err=0.004", "mono_mount_rot_err_deg=1", "hand_eye_drift=0.001",
                                  "hand_eye_drift_deg=0.5", "arm_joint_offset_deg=0.05"]))
    assert all(np.array_equal(a, b) for a, b in zip(base["X_mono"], mono_camera_poses(CellConfig().panel_xyz)))
    assert np.array_equal(base["X_HC"], base["X_HC_at_calibration"]) and not base["q_offset"].any()
    # The errors added later draw from streams of their own.
    assert np.array_equal(on["X_HC_at_calibration"], base["X_HC"]) and on["ft_seed"] == base["ft_seed"]
    assert all(np.array_equal(a, b) for a, b in zip(on["K_mono"], base["K_mono"]))


def test_magnitudes_and_determinism_per_cell():
    cell = parse_perturb(["mono_mount_err=0.004", "mono_mount_rot_err_deg=1", "hand_eye_drift=0.001",
                          "hand_eye_drift_deg=0.5", "arm_joint_offset_deg=0.05"])
    hw, again = _hardware(cell), _hardware(cell)
    for X, X0 in zip(hw["X_mono"], mono_camera_poses(cell.panel_xyz)):
        e_p, e_r = pose_error(inv(X0) @ X, np.eye(4))
        assert e_p == pytest.approx(0.004) and np.degrees(e_r) == pytest.approx(1.0)
    e_p, e_r = pose_error(inv(hw["X_HC_at_calibration"]) @ hw["X_HC"], np.eye(4))
    assert e_p == pytest.approx(0.001) and np.degrees(e_r) == pytest.approx(0.5)
    assert np.all(np.abs(hw["q_offset"]) <= np.radians(0.05)) and np.abs(hw["q_offset"]).max() > np.radians(0.01)
    assert all(np.array_equal(hw[k], again[k]) for k in ("X_HC", "q_offset"))
    other = _hardware(parse_perturb(["arm_joint_offset_deg=0.05", "hardware_seed=8"]))
    assert not np.array_equal(other["q_offset"], hw["q_offset"])


@pytest.mark.parametrize("item,msg", [("grasp_slip=0.01", "grasp_slip=0.01: must be within [0.0, 0.002] m"),
                                      ("arm_joint_offset_deg=2", "must be within [0.0, 0.5] degrees"),
                                      ("approach_cameras=maybe", "cannot parse as bool")])
def test_out_of_range_conditions_are_refused(item, msg):
    with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        parse_perturb([item])


@pytest.mark.sim
def test_conditions_act_in_the_cell():
    """Joint offsets move the model's tool pose off the true one; a knocked
    wrist camera sits off its calibrated mount; a cell without fixed cameras
    refuses to render them; the plug slips in the grasp at its first contact
    with the panel, by the episode's draw, and only then."""
    from tasks import make_env
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert

    env = make_env("rj45", parse_perturb(["arm_joint_offset_deg=0.05", "grasp_slip=0.0005", "approach_cameras=false",
                                           "hand_eye_drift=0.001"]))
    env.reset(seed=1000)
    arm = CellArm(env)
    X_true = env.agent.robot.links_map["panda_hand"].pose.raw_pose[0].numpy()
    X_model = arm.tool_pose() @ inv(arm.X_HT)
    off = np.linalg.norm(X_model[:3, 3] - X_true[:3])
    assert 1e-4 < off < 3e-3, off
    assert pose_error(inv(env.hw["X_HC_at_calibration"]) @ env.true_X_HC(), np.eye(4))[0] == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="no fixed cameras"):
        env.render_cameras(("mono1",))
    X_HP0 = env.X_HP_true.copy()
    assert env.slip is not None and not env.slip["done"]
    scripted_insert(env)
    assert env.slip["done"] and env.slip["t"] > 0
    d = (inv(X_HP0) @ env.X_HP_true)[:2, 3]
    assert np.allclose(d, env.slip["dxy"]) and 0 < np.linalg.norm(d) <= 0.0005
    env.close()
