"""Simulation tests: vfi in the ManiSkill ecosystem (issue 37).

VfiPanelInsert-v1 as a ManiSkill task; vfi's wrist F/T sensor (WristFT) and
impedance mode on stock Panda tasks against the simulator's truths; a stock
task's physics untouched by vfi."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import numpy as np
import pytest
import torch

import tasks  # noqa: F401
import tasks.maniskill as vms
import tasks.maniskill_rigs as rigs
from tasks import make_env
from tasks.panel_insert import PanelInsertEnv
from tasks.wrist_ft import gravity_wrench_truth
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
    for _ in range(1 if u.obs_mode == "rgb" else 2):  # rgb renders seven cameras an observation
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
def _rig(name: str, *args):
    """``tasks.maniskill_rigs.<name>(*args)`` in a process of its own: PhysX
    has one engine per process, and a vfi cell that another test module
    left alive would lend the stock task its settings (docs/maniskill.md,
    "Limit"). Its arrays come back as arrays."""
    code = ("import json, sys, numpy as np, tasks.maniskill_rigs as R\n"
            f"r = R.{name}(*json.loads(sys.argv[1]))\n"
            "print(json.dumps(r, default=lambda a: np.asarray(a).tolist()))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code, json.dumps(list(args))], capture_output=True, text=True,
                         cwd=root, check=True, timeout=300).stdout
    r = json.loads(out.strip().splitlines()[-1])
    return {k: np.asarray(v) for k, v in r.items()} if isinstance(r, dict) else tuple(np.asarray(v) for v in r)


@pytest.mark.parametrize("env_id", list(rigs.PARTS))
def test_stock_task_static_reading_is_the_payloads_gravity(env_id):
    """Tared in one pose, tilted 0.4 rad: the reading's change is the change
    of the gravity wrench of hand, fingers and held part."""
    r = _rig("payload_reading", env_id)
    assert np.linalg.norm(r["truth"][:3]) > 1.0  # the payload weighs (the hand's gravity is on)
    assert np.all(np.abs(r["reading"][:3] - r["truth"][:3]) <= 0.05), r
    assert np.all(np.abs(r["reading"][3:] - r["truth"][3:]) <= 0.005), r


@pytest.mark.parametrize("env_id", list(rigs.PARTS))
def test_stock_task_pressed_part_reads_the_contact_force(env_id):
    """The held part pressed on the table under a 10 N command: the tared
    reading is the simulator's contact force (plus the weight's share the
    press turned)."""
    r = _rig("press_reading", env_id)
    assert 8.0 < np.linalg.norm(r["contact"][:3]) < 12.0, r  # the 10 N press
    assert np.all(np.abs(r["reading"][:3] - r["truth"][:3]) <= 0.1), r


def test_stock_impedance_stiffness_within_5_percent():
    """10 N at the TCP along each world axis: the static displacement is
    F / K to 5 %."""
    k, K = _rig("impedance_stiffness")
    assert np.all(np.abs(k / K - 1) < 0.05), k


def test_stock_sensor_is_seeded_and_configurable():
    def one_period(**sensor):
        env = rigs.stock_env("PickCube-v1", **sensor)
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
