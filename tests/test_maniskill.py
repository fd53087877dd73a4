"""Simulation tests: vfi in the ManiSkill ecosystem (issue 37).

VfiPanelInsert-v1 as a ManiSkill task; vfi's wrist F/T sensor (WristFT) and
impedance mode on stock Panda tasks against the simulator's truths; a stock
task's physics untouched by vfi."""

import os
import subprocess
import sys

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import numpy as np
import pytest
import sapien.physx as physx
import torch

import tasks  # noqa: F401
import tasks.maniskill as vms
from tasks import make_env
from tasks.panel_insert import PanelInsertEnv
from tasks.wrist_ft import contact_wrench_truth, gravity_wrench_truth
from vfi.control.motion import interpolate_poses
from vfi.geometry import make_pose, rot_x
from vfi.sensors import filter_step, make_ft_filter

pytestmark = pytest.mark.sim

CELL = "VfiPanelInsert-v1"


def _hold_action(env) -> np.ndarray:
    """The vfi cell's impedance action holding the tool where it is."""
    ctrl = env.unwrapped.agent.controller.controllers["arm"]
    return np.r_[ctrl.action_from_pose(ctrl.tool_pose()), 0.004].astype(np.float32)


def _action(env) -> np.ndarray:
    if env.unwrapped.control_mode == vms.IMPEDANCE_MODE:
        return _hold_action(env)
    return env.action_space.sample() * 0.1


@pytest.mark.parametrize("kwargs", [
    {},
    *[dict(obs_mode=m) for m in PanelInsertEnv.SUPPORTED_OBS_MODES if m != "state"],
    *[dict(reward_mode=m) for m in PanelInsertEnv.SUPPORTED_REWARD_MODES if m != "normalized_dense"],
    dict(control_mode="pd_joint_delta_pos"),
    dict(control_mode="pd_ee_delta_pose"),
])
def test_cell_makes_resets_and_steps_in_every_declared_mode(kwargs):
    env = gym.make(CELL, **kwargs)
    u = env.unwrapped
    assert u.obs_mode == kwargs.get("obs_mode", "state") and u.reward_mode == kwargs.get("reward_mode", "normalized_dense")
    assert u.control_mode == kwargs.get("control_mode", "impedance")
    obs, _ = env.reset(seed=1)
    for _ in range(1 if u.obs_mode == "rgb" else 2):  # rgb renders seven cameras a step (~7 s)
        obs, reward, terminated, truncated, info = env.step(_action(env))
    if u.obs_mode == "state_dict":
        assert set(obs["extra"]) == {"tcp_pose", "ft", "plug_pose", "seat_pose"}
    if u.obs_mode == "state":
        assert obs.shape == env.observation_space.shape
    if u.reward_mode in ("dense", "normalized_dense"):
        top = 2.0 if u.reward_mode == "dense" else 1.0
        assert 0.0 < float(reward[0]) < top
    assert not info["success"][0]
    env.close()


def test_cell_mode_errors_name_the_supported_ones():
    with pytest.raises(NotImplementedError, match="normalized_dense, dense, sparse, none"):
        gym.make(CELL, reward_mode="curriculum")
    with pytest.raises(NotImplementedError, match="state_dict"):
        gym.make(CELL, obs_mode="pointcloud")
    with pytest.raises(AssertionError, match="impedance"):
        gym.make(CELL, control_mode="pd_joint_vel")


def test_cell_seeded_reset_state_and_nan_action():
    """What ManiSkill's own task tests check: a seeded reset is repeatable,
    set_state_dict restores the observation, a NaN action is refused."""
    env = gym.make(CELL, obs_mode="state_dict")
    u = env.unwrapped
    obs0, _ = env.reset(seed=3)
    state = u.get_state_dict()
    for _ in range(3):
        env.step(_hold_action(env) + np.r_[0.0, 0.0, -0.01, 0, 0, 0, 0].astype(np.float32))
    moved = u.get_obs()
    assert not torch.allclose(moved["agent"]["qpos"], obs0["agent"]["qpos"])
    u.set_state_dict(state)
    back = u.get_obs()
    for part in ("agent", "extra"):
        for k, v in obs0[part].items():
            assert torch.allclose(back[part][k], v, atol=1e-6), k
    again, _ = env.reset(seed=3)
    for part in ("agent", "extra"):
        for k, v in obs0[part].items():
            assert torch.equal(again[part][k], v), k
    with pytest.raises(ValueError, match="NaN"):
        env.step(_hold_action(env) * np.nan)
    env.close()


def test_cell_observation_wrench_is_the_cells_reading():
    """Same seed, same actions: the observation's raw period equals what the
    cell's runner path (control_period, drain_ft) reads, and its ``ft`` is
    those readings Kalman-filtered, tared on the first period."""
    cell = make_env("usb-a")
    gym_env = gym.make(CELL, socket_type="usb-a", obs_mode="state_dict", reward_mode="sparse")
    cell.reset(seed=11)
    gym_env.reset(seed=11)
    kf, tare = make_ft_filter(1.0 / 500), None
    for k in range(4):
        a = _hold_action(cell) + np.r_[0.0, 0.0, -0.002 * k, 0, 0, 0, 0].astype(np.float32)
        cell.control_period(a)
        readings = cell.drain_ft()
        obs, *_ = gym_env.step(a)
        assert np.array_equal(gym_env.unwrapped.ft_period, readings)
        filtered = np.array([filter_step(kf, z) for z in readings])
        tare = filtered.mean(axis=0) if tare is None else tare
        assert np.allclose(obs["extra"]["ft"][0].numpy(), filtered[-1] - tare, atol=1e-5)
    assert np.abs(readings).max() > 1.0  # the hand's weight, bias: a real reading
    cell.close()
    gym_env.close()


# ----------------------------------------------------------- stock tasks
STOCK = {
    # task: (its part, the part's half width across the fingers)
    "PegInsertionSide-v1": (lambda b: b.peg, lambda b: float(b.peg_half_sizes[0, 1])),
    "PickCube-v1": (lambda b: b.cube, lambda b: float(b.cube_half_size[0]) if torch.is_tensor(b.cube_half_size)
                    else float(b.cube_half_size)),
}


def _stock(env_id: str, **sensor):
    env = vms.WristFT(gym.make(env_id, obs_mode="state_dict", control_mode="impedance",
                               sim_config=dict(sim_freq=vms.MIN_SIM_FREQ)), vms.WristFTConfig(**sensor))
    env.reset(seed=5)
    return env


def _part(env, env_id):
    part, half = STOCK[env_id]
    actor = part(env.base)
    vms.hand_over(env, actor, np.eye(4), half(env.base))
    return actor._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent), half(env.base)


def _move(arm, X, steps):
    for Y in interpolate_poses(arm.tool_pose(), X, steps):
        arm.step(Y)


def _hold(arm, X, steps):
    """Hold X for ``steps`` periods; the filtered readings' mean over the
    last half, tared (the sensor's output averaged, as a static reading)."""
    out = []
    for _ in range(steps):
        arm.step(X)
        out.append(arm.env.period_filtered.mean(axis=0) - arm.env.tare_wrench)
    return np.mean(out[steps // 2:], axis=0)


@pytest.mark.parametrize("env_id", list(STOCK))
def test_stock_task_static_reading_is_the_payloads_gravity(env_id):
    """Tared in one pose, tilted 0.4 rad: the reading's change is the change
    of the gravity wrench of hand, fingers and held part (their masses and
    centres of mass in the simulator)."""
    env = _stock(env_id)
    body, _ = _part(env, env_id)
    arm = vms.ManiSkillArm(env)
    arm.set_payload(body.mass, np.zeros(3))
    arti = env.base.agent.robot._objs[0]
    X_A = arm.tool_pose()
    _hold(arm, X_A, 20)
    env.tare()
    truth_A = gravity_wrench_truth(arti, [body])
    X_B = X_A @ make_pose(rot_x(0.4))
    _move(arm, X_B, 20)
    reading = _hold(arm, X_B, 30)
    d_truth = gravity_wrench_truth(arti, [body]) - truth_A
    assert np.linalg.norm(d_truth[:3]) > 1.0  # the payload weighs (the hand's gravity is on)
    assert np.all(np.abs(reading[:3] - d_truth[:3]) <= 0.05), (reading, d_truth)
    assert np.all(np.abs(reading[3:] - d_truth[3:]) <= 0.005), (reading, d_truth)
    env.close()


@pytest.mark.parametrize("env_id", list(STOCK))
def test_stock_task_pressed_part_reads_the_contact_force(env_id):
    """The held part pressed on the table under a 10 N command: the tared
    reading is the simulator's contact force on hand and part (F frame),
    plus the change of their weight's share since the tare."""
    env = _stock(env_id)
    body, half = _part(env, env_id)
    arm = vms.ManiSkillArm(env)
    arm.set_payload(body.mass, np.zeros(3))
    base = env.base
    # PhysX reports contacts' normal impulses only: a frictionless part and
    # table, so that the simulator's contact report is the whole contact force.
    table = base.table_scene.table._objs[0].find_component_by_type(physx.PhysxRigidBaseComponent)
    for shape in body.collision_shapes + table.collision_shapes:
        shape.set_physical_material(physx.PhysxMaterial(0.0, 0.0, 0.0))
    arti = base.agent.robot._objs[0]
    X0 = arm.tool_pose()
    X_hover = X0.copy()
    X_hover[2, 3] = half + 0.003
    _move(arm, X_hover, 40)
    _hold(arm, X_hover, 20)
    env.tare()
    gravity_at_tare = gravity_wrench_truth(arti, [body])
    kz = 1000.0
    arm.set_stiffness([2000.0, 2000.0, kz, 60.0, 60.0, 60.0])
    X_press = X_hover.copy()
    X_press[2, 3] = half - 10.0 / kz
    _move(arm, X_press, 20)
    truths = []
    after = base._after_simulation_step

    def sample_contacts():
        # Each simulation step, as the sensor samples: contact forces chatter
        # within a control period.
        after()
        truths.append(contact_wrench_truth(base.scene.sub_scenes[0], arti, [body], 1.0 / vms.MIN_SIM_FREQ))

    readings = []
    for k in range(30):
        if k == 10:
            base._after_simulation_step = sample_contacts
        arm.step(X_press)
        if k >= 10:
            readings.append(env.period_raw - env.tare_wrench)
    reading, truth = np.mean(np.vstack(readings), axis=0), np.mean(truths, axis=0)
    # The press turns hand and part a little in the compliant grasp and arm:
    # their weight's share in F changes from the tare's, a truth too.
    d_gravity = gravity_wrench_truth(arti, [body]) - gravity_at_tare
    assert 8.0 < np.linalg.norm(truth[:3]) < 12.0, truth  # the 10 N press
    truth = truth + d_gravity
    assert np.all(np.abs(reading[:3] - truth[:3]) <= 0.1), (reading, truth)
    env.close()


def test_stock_impedance_stiffness_within_5_percent():
    """10 N at the TCP along each world axis: the static displacement is
    F / K to 5 %."""
    env = _stock("PickCube-v1")
    arm = vms.ManiSkillArm(env, gripper=1.0)
    base = env.base
    hand = next(lk for lk in base.agent.robot._objs[0].get_links() if lk.name.endswith("panda_hand"))
    push = {}
    before = base._before_simulation_step

    def with_push():
        before()
        if push:
            hand.add_force_at_point(push["f"], arm.tool_pose()[:3, 3])

    base._before_simulation_step = with_push
    K = 2000.0
    X0 = arm.tool_pose()
    _hold(arm, X0, 10)
    k = []
    for axis in range(3):
        push["f"] = 10.0 * np.eye(3)[axis]
        _hold(arm, X0, 40)
        k.append(10.0 / (arm.tool_pose()[axis, 3] - X0[axis, 3]))
        push.clear()
        _hold(arm, X0, 20)
    assert np.all(np.abs(np.array(k) / K - 1) < 0.05), k
    env.close()


def test_stock_sensor_is_seeded_and_configurable():
    def one_period(**sensor):
        env = _stock("PickCube-v1", **sensor)
        arm = vms.ManiSkillArm(env)
        arm.step(arm.tool_pose())
        return env

    a, b, c = one_period(seed=3), one_period(seed=3), one_period(seed=4)
    assert np.array_equal(a.period_raw, b.period_raw) and len(a.period_raw) == a.base._sim_steps_per_control
    assert not np.array_equal(a.period_raw, c.period_raw)
    ideal = one_period(noise_scale=0.0, sheet=dict(resolution=np.full(6, 1e-9)))
    truth = gravity_wrench_truth(ideal.base.agent.robot._objs[0])
    assert np.allclose(ideal.period_raw[-1], truth, atol=0.02), (ideal.period_raw[-1], truth)
    with pytest.raises(ValueError, match="sim_freq"):
        gym.make("PickCube-v1", control_mode="impedance")


def _digest(env_id: str, variant: str) -> str:
    here = os.path.dirname(__file__)
    out = subprocess.run([sys.executable, os.path.join(here, "stock_trajectory.py"), env_id, variant], check=True,
                         capture_output=True, text=True, timeout=300, cwd=os.path.dirname(here)).stdout
    return next(line.split()[1] for line in out.splitlines() if line.startswith("digest"))


def test_stock_trajectory_is_the_same_with_vfi():
    """A stock task's trajectory under a fixed action sequence, bit for bit:
    without vfi, with vfi imported, after a vfi cell was made and closed, and
    wrapped with vfi's sensor (which only reads). Before issue 37 importing
    vfi made PhysX's engine with the cell's tolerance length at import."""
    ref = _digest("PickCube-v1", "stock")
    for variant in ("import", "cell_closed", "sensor"):
        assert _digest("PickCube-v1", variant) == ref, variant
