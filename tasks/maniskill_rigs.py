"""Test rigs of vfi's sensor and impedance mode on stock ManiSkill tasks,
against the simulator's truths (tests/test_maniskill.py asserts on them;
scripts/maniskill_figures.py prints them). As :mod:`tasks.scripted` for the
cell: only ``tasks/`` reads these truths.

Each rig: the task made with the impedance mode at 500 Hz and :class:`WristFT`
(reset seed 5), its part handed to the hand at the TCP (:func:`hand_over`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import sapien.physx as physx
import torch

import tasks.maniskill as vms
from tasks.wrist_ft import FT_LINK, contact_wrench_truth, gravity_wrench_truth
from vfi.control.motion import interpolate_poses
from vfi.geometry import make_pose, rot_x

PARTS = {
    # task: (its part, the part's half width across the fingers)
    "PegInsertionSide-v1": (lambda b: b.peg, lambda b: float(b.peg_half_sizes[0, 1])),
    "PickCube-v1": (lambda b: b.cube, lambda b: float(torch.as_tensor(b.cube_half_size).reshape(-1)[0])),
}
"""The stock Panda tasks the rigs know, with the part each hands over."""


def stock_env(env_id: str, **sensor) -> vms.WristFT:
    """``env_id`` in the impedance mode at 500 Hz with vfi's sensor
    (``sensor``: :class:`WristFTConfig` fields), reset with seed 5."""
    env = vms.WristFT(gym.make(env_id, obs_mode="state_dict", control_mode="impedance",
                               sim_config=dict(sim_freq=vms.MIN_SIM_FREQ)), vms.WristFTConfig(**sensor))
    env.reset(seed=5)
    return env


def held_part(env: vms.WristFT, env_id: str) -> tuple[physx.PhysxRigidDynamicComponent, float]:
    """Hand the task's part over at the TCP; its body and half width."""
    part, half = PARTS[env_id]
    actor = part(env.base)
    vms.hand_over(env, actor, np.eye(4), half(env.base))
    return actor._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent), half(env.base)


def move(arm: vms.ManiSkillArm, X: np.ndarray, steps: int) -> None:
    for Y in interpolate_poses(arm.tool_pose(), X, steps):
        arm.step(Y)


def hold(arm: vms.ManiSkillArm, X: np.ndarray, steps: int) -> np.ndarray:
    """Hold X for ``steps`` periods; the tared filtered readings' mean over
    the last half (the sensor's output averaged: a static reading)."""
    out = []
    for _ in range(steps):
        arm.step(X)
        out.append(arm.env.period_filtered.mean(axis=0) - arm.env.tare_wrench)
    return np.mean(out[steps // 2:], axis=0)


def payload_reading(env_id: str, tilt: float = 0.4) -> dict:
    """Tare in the reset pose, tilt the tool ``tilt`` rad about its x: the
    tared reading there and the truth, the change of the gravity wrench of
    hand, fingers and part (their masses and centres of mass in the
    simulator), F frame."""
    env = stock_env(env_id)
    body, _ = held_part(env, env_id)
    arm = vms.ManiSkillArm(env)
    arm.set_payload(body.mass, np.zeros(3))
    arti = env.base.agent.robot._objs[0]
    X_A = arm.tool_pose()
    hold(arm, X_A, 20)
    env.tare()
    truth_A = gravity_wrench_truth(arti, [body])
    X_B = X_A @ make_pose(rot_x(tilt))
    move(arm, X_B, 20)
    reading = hold(arm, X_B, 30)
    out = dict(reading=reading, truth=gravity_wrench_truth(arti, [body]) - truth_A)
    env.close()
    return out


def press_reading(env_id: str, force: float = 10.0, kz: float = 1000.0) -> dict:
    """The held part pressed on the table, commanded ``force`` N below the
    surface at ``kz`` N/m: the tared raw readings' mean and the truth, the
    contact wrench on hand and part sampled at every simulation step plus
    the change of their weight's share since the tare (the press turns them
    a little in the compliant hold and arm), F frame; ``contact`` alone too.
    Part and table are frictionless here: PhysX reports contacts' normal
    impulses only, so its report is then the whole contact force."""
    env = stock_env(env_id)
    body, half = held_part(env, env_id)
    arm = vms.ManiSkillArm(env)
    arm.set_payload(body.mass, np.zeros(3))
    base = env.base
    table = base.table_scene.table._objs[0].find_component_by_type(physx.PhysxRigidBaseComponent)
    for shape in body.collision_shapes + table.collision_shapes:
        shape.set_physical_material(physx.PhysxMaterial(0.0, 0.0, 0.0))
    arti = base.agent.robot._objs[0]
    X_hover = arm.tool_pose()
    X_hover[2, 3] = half + 0.003
    move(arm, X_hover, 40)
    hold(arm, X_hover, 20)
    env.tare()
    gravity_at_tare = gravity_wrench_truth(arti, [body])
    arm.set_stiffness([2000.0, 2000.0, kz, 60.0, 60.0, 60.0])
    X_press = X_hover.copy()
    X_press[2, 3] = half - force / kz
    move(arm, X_press, 20)
    contacts, readings = [], []
    after = base._after_simulation_step

    def sample_contacts():
        # At every simulation step, as the sensor samples.
        after()
        contacts.append(contact_wrench_truth(base.scene.sub_scenes[0], arti, [body], 1.0 / vms.MIN_SIM_FREQ))

    for k in range(30):
        if k == 10:  # settled
            base._after_simulation_step = sample_contacts
        arm.step(X_press)
        if k >= 10:
            readings.append(env.period_raw - env.tare_wrench)
    contact = np.mean(contacts, axis=0)
    out = dict(reading=np.mean(np.vstack(readings), axis=0), contact=contact,
               truth=contact + gravity_wrench_truth(arti, [body]) - gravity_at_tare)
    env.close()
    return out


def impedance_stiffness(env_id: str = "PickCube-v1", force: float = 10.0) -> tuple[np.ndarray, float]:
    """``force`` N at the TCP along each world axis, in turn: F over the
    static displacement (N/m, 3) and the stiffness set."""
    env = stock_env(env_id)
    arm = vms.ManiSkillArm(env, gripper=1.0)
    base = env.base
    hand = next(lk for lk in base.agent.robot._objs[0].get_links() if lk.name.endswith(FT_LINK))
    push = {}
    before = base._before_simulation_step

    def with_push():
        before()
        if push:
            hand.add_force_at_point(push["f"], arm.tool_pose()[:3, 3])

    base._before_simulation_step = with_push
    X0 = arm.tool_pose()
    hold(arm, X0, 10)
    k = []
    for axis in range(3):
        push["f"] = force * np.eye(3)[axis]
        hold(arm, X0, 40)
        k.append(force / (arm.tool_pose()[axis, 3] - X0[axis, 3]))
        push.clear()
        hold(arm, X0, 20)
    K = float(np.diag(arm.ctrl.K)[0])
    env.close()
    return np.array(k), K
