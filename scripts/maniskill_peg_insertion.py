"""PegInsertionSide-v1 with vfi's wrist F/T sensor and impedance controller:
a force-guided insertion (vfi's spiral search under a light press) against a
scripted position-only insertion, from the same perturbed starts.

Each seed: the task resets (its peg and box drawn by ManiSkill); the peg is
handed to the robot (``tasks.maniskill.hand_over``: held 3 cm from its tail,
its axis along the TCP's x); the hole's entry, known from the task, is
perturbed laterally by 1-3 mm in a direction drawn from the seed: the
estimate both strategies get. Position-only moves to 10 mm in front of the
estimate and pushes straight in, stiff (2000 N/m). Force-guided presses at
the estimate until the peg stalls on the box face (~2.4 N), slides the press
along vfi's Archimedean spiral until the peg drops into the opening, then
pushes in with vfi's lateral compliance. Success is the task's own
(``info["success"]``: the peg head within 15 mm of the box centre, inside
the hole). Prints one JSON line per seed and episode, then the totals.

    python scripts/maniskill_peg_insertion.py --seeds 50
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers the stock tasks)
import numpy as np
import sapien.physx as physx
import tyro

import tasks.maniskill as vms
from vfi.control.motion import PRESS_STIFFNESS, ForceWatch, guarded, move_linear, tare
from vfi.control.probe import FREE_SPACE_STIFFNESS, probe_pose
from vfi.control.search import spiral_search
from vfi.geometry import make_pose, quat_wxyz_to_R, rot_x, rot_y

GRASP_FROM_TAIL = 0.03
"""Where the hand holds the peg (m from its tail): the rest sticks out."""
START_DZ = 0.03
"""The peg head's start in front of the hole estimate (m)."""
HOVER_TOL = (3e-4, np.radians(0.3))
"""How still a move must settle (m, rad): the arm's static error with the
held peg is ~0.12 mm at the head (three times the stiffness: 0.07 mm,
measured); vfi's cell, its plug tip near the TCP, settles to 50 um / 0.05 deg."""


@dataclass
class Args:
    seeds: int = 50
    """Episodes: seeds first_seed .. first_seed + seeds - 1."""
    first_seed: int = 0
    """First episode seed (the task's reset seed and the perturbation's)."""
    perturb_mm: tuple[float, float] = (1.0, 3.0)
    """Range of the lateral error of the hole estimate (mm), uniform."""
    clearance: float | None = None
    """The hole's radial clearance (m); None: the task's own (3 mm). Set on
    the task instance before each reset (its reconfiguration reads it)."""
    pitch: float = 0.001
    """Spiral pitch (m): under twice the clearance, so no opening is stepped over."""
    max_radius: float = 0.005
    """Spiral extent (m): beyond the largest perturbation."""
    force_limit: float = 30.0
    """Tared force that stops a strategy (N)."""
    out: str | None = None
    """Also write the per-episode lines to this file (JSON lines)."""


def socket_frame(base) -> tuple[np.ndarray, float]:
    """X_Ws of the hole's entry (z out of the box, toward the peg) and the
    depth from the entry to the box centre, from the task's state."""
    raw = base.box_hole_pose.raw_pose[0].numpy().astype(float)
    X_W_hole = make_pose(quat_wxyz_to_R(raw[3:]), raw[:3])
    half_depth = float(base.peg_half_sizes[0, 0])  # the box is as deep as the peg is long (half sizes)
    return X_W_hole @ make_pose(rot_y(-np.pi / 2), np.array([-half_depth, 0.0, 0.0])), half_depth


def start_episode(env: vms.WristFT, seed: int, a: Args) -> tuple[vms.ManiSkillArm, np.ndarray, np.ndarray, float, np.ndarray]:
    """Reset, bring the empty hand to where the peg head will be 30 mm in
    front of the hole estimate, hand the peg over there, control the peg
    head: returns the arm, the true socket frame, its estimate, the
    insertion depth and the estimate's lateral error (m)."""
    base = env.base
    if a.clearance is not None:
        base._clearance = a.clearance
    env.reset(seed=seed)
    X_Ws, depth = socket_frame(base)
    X_est, d = perturbed(X_Ws, seed, a.perturb_mm)
    L, r = float(base.peg_half_sizes[0, 0]), float(base.peg_half_sizes[0, 1])
    # The peg's x along the TCP's x, its z against the approach axis; the
    # TCP GRASP_FROM_TAIL from the tail. The tool: the peg head, z back
    # along the peg (vfi's plug-tip convention).
    X_TO = make_pose(rot_x(np.pi), np.array([L - GRASP_FROM_TAIL, 0.0, 0.0]))
    X_T_tip = X_TO @ make_pose(rot_y(-np.pi / 2), np.array([L, 0.0, 0.0]))
    arm = vms.ManiSkillArm(env, gripper=1.0)
    X_start = X_est @ make_pose(p=np.array([0.0, 0.0, START_DZ])) @ np.linalg.inv(X_T_tip)
    X_high = X_start.copy()
    X_high[2, 3] = max(X_high[2, 3], arm.tool_pose()[2, 3])
    for X in (X_high, X_start):
        move_linear(arm, X, speed=0.2, ang_speed=1.0, pos_tol=1e-3, ang_tol=np.radians(1.0))
    vms.hand_over(env, base.peg, X_TO, r)
    arm.set_payload(float(base.peg._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent).mass), X_TO[:3, 3])
    arm.set_tool(X_T_tip)
    arm.rest_here()
    return arm, X_Ws, X_est, depth, d


def perturbed(X_Ws: np.ndarray, seed: int, lo_hi_mm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The hole estimate: X_Ws moved laterally 1-3 mm (``lo_hi_mm``) in a
    direction drawn from the seed."""
    rng = np.random.default_rng([seed, 37])
    r, phi = rng.uniform(*lo_hi_mm) * 1e-3, rng.uniform(0, 2 * np.pi)
    d = np.array([r * np.cos(phi), r * np.sin(phi)])
    return X_Ws @ make_pose(p=np.array([d[0], d[1], 0.0])), d


def approach(arm: vms.ManiSkillArm, X_est: np.ndarray, dz: float) -> bool:
    """Free-space move to ``dz`` in front of the estimate."""
    arm.set_stiffness(FREE_SPACE_STIFFNESS)
    return move_linear(arm, X_est @ make_pose(p=np.array([0.0, 0.0, dz])), speed=0.05, ang_speed=0.5,
                       pos_tol=HOVER_TOL[0], ang_tol=HOVER_TOL[1]).ok


def push_in(arm: vms.ManiSkillArm, X_Ws: np.ndarray, dx: float, dy: float, z0: float, depth: float,
            watch: ForceWatch, speed: float = 0.01) -> str | None:
    """Straight along the estimate's -z from z0 to ``depth``; the stop's name."""
    n = max(1, int(np.ceil((z0 + depth) / (speed * arm.dt))))
    zs = np.linspace(z0, -depth, n)
    run = guarded(arm, [probe_pose(X_Ws, dx, dy, 0.0, z) for z in zs] + [probe_pose(X_Ws, dx, dy, 0.0, -depth)] * 10,
                  watch.guard())
    return run.stop


def position_only(arm, X_est, depth, force_limit) -> str:
    if not approach(arm, X_est, 0.01):
        return "approach_failed"
    watch = ForceWatch(tare(arm), force_limit)
    arm.set_stiffness(FREE_SPACE_STIFFNESS)
    return push_in(arm, X_est, 0.0, 0.0, 0.01, depth, watch) or "pushed"


def force_guided(arm, X_est, depth, a: Args) -> str:
    if not approach(arm, X_est, 0.01):
        return "approach_failed"
    # The spiral: press at the estimate, spiral until the peg drops 1 mm below
    # contact. Its hover settles as the approach does (HOVER_TOL).
    r, p, free_tare = spiral_search(arm, X_est, depth, a.force_limit, a.pitch, a.max_radius, drop=0.001,
                                    hover_tol=HOVER_TOL)
    if not r.ok:
        return r.reason
    watch = ForceWatch(free_tare, a.force_limit)
    arm.set_stiffness(PRESS_STIFFNESS, X_est[:3, :3])
    z0 = (np.linalg.inv(X_est) @ arm.tool_pose())[2, 3]
    return push_in(arm, X_est, p[0], p[1], z0, depth, watch) or "pushed"


def main(a: Args) -> None:
    env = vms.WristFT(gym.make("PegInsertionSide-v1", obs_mode="state_dict", control_mode="impedance",
                               sim_config=dict(sim_freq=vms.MIN_SIM_FREQ)))
    totals = {"position_only": 0, "force_guided": 0}
    out = open(a.out, "w") if a.out else None
    t_start = time.time()
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        for name in totals:
            t0 = time.time()
            arm, X_Ws, X_est, depth, d = start_episode(env, seed, a)
            stop = position_only(arm, X_est, depth, a.force_limit) if name == "position_only" else force_guided(arm, X_est, depth, a)
            info = env.base.evaluate()
            ok = bool(info["success"][0])
            totals[name] += ok
            rec = dict(seed=seed, strategy=name, success=ok, stop=stop, perturb_mm=[round(v * 1e3, 3) for v in d],
                       sim_s=round(arm.t, 2), wall_s=round(time.time() - t0, 2))
            print(json.dumps(rec), flush=True)
            if out:
                out.write(json.dumps(rec) + "\n")
    n = a.seeds
    print(json.dumps(dict(seeds=n, clearance=a.clearance, perturb_mm=list(a.perturb_mm),
                          **{f"{k}_success": f"{v}/{n}" for k, v in totals.items()}, wall_s=round(time.time() - t_start, 1))))
    env.close()


if __name__ == "__main__":
    main(tyro.cli(Args))
