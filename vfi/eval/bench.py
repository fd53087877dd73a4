"""`vfi bench`: per-stage timings of the cell and the perception pipelines on this machine."""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import dataclass

import numpy as np

from tasks import make_env


@dataclass
class Bench:
    """Median timings of the cell on this machine."""

    socket: str = "hdmi"
    """Target connector type."""
    seed: int = 0
    """First episode seed."""
    repeats: int = 20
    """Samples per figure."""
    out: str = "out/bench"
    """Output directory (bench.json)."""


def _bench_approach(u, repeats: int) -> list[float]:
    """The two-camera paper's processing of one image pair (both cameras, kernel to E) on
    one core, the plug hovering above the target socket."""
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear, pre_insertion_pose
    from vfi.paths import APPROACH_DZ
    from vfi.perception.approach_measure import approach_estimate
    from vfi.perception.approach_model import fixed_views, nominal_mono_cameras

    arm = CellArm(u)
    X_Ws = u.target_socket_pose
    move_linear(arm, pre_insertion_pose(X_Ws, APPROACH_DZ))
    cams = nominal_mono_cameras(u.cell.panel_xyz)
    imgs, cams = fixed_views(u.render_cameras(("mono1", "mono2")), cams)
    pair = [imgs]
    X_WT = arm.tool_pose()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        approach_estimate(pair, cams, X_WT, X_Ws, u.connector)
        out.append((time.perf_counter() - t) * 1e3)
    return out


RENDERS = ("wrist", "mono1", "mono2", "mono1_full", "mono1_again")
"""Timed readouts: the wrist RGB-D, each fixed camera's window around the tool
(what the approach reads), a whole fixed-camera frame, and a second exposure
of a scene that has not moved (sensor noise only, no render)."""


def _bench_sim_step(u, seed: int) -> dict[str, float]:
    """Mean wall-clock per simulation step of each stage (ms) over a 5 cm
    move: the impedance law (with the model's terms once per control
    period), the F/T model, the PhysX step, and the whole step with
    ManiSkill's bookkeeping."""
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear
    from vfi.geometry import make_pose

    u.reset(seed=seed)
    arm = CellArm(u)
    ctrl = u.agent.controller.controllers["arm"]
    spent = dict(law=0.0, ft_model=0.0, physx=0.0)

    def timed(stage, f):
        def g(*args):
            t0 = time.perf_counter()
            out = f(*args)
            spent[stage] += time.perf_counter() - t0
            return out
        return g

    # Instance attributes over the bound methods, for this measurement only.
    ctrl.before_simulation_step = timed("law", ctrl.before_simulation_step)
    u._after_simulation_step = timed("ft_model", u._after_simulation_step)
    u.drain_ft = timed("ft_model", u.drain_ft)
    u.scene.step = timed("physx", u.scene.step)
    n0, t0 = arm.steps, time.perf_counter()
    move_linear(arm, arm.tool_pose() @ make_pose(p=np.array([0.05, 0.0, 0.0])))
    total = time.perf_counter() - t0
    del ctrl.before_simulation_step, u._after_simulation_step, u.drain_ft, u.scene.step
    n = (arm.steps - n0) * 10
    return dict({k: v / n * 1e3 for k, v in spent.items()}, total=total / n * 1e3)


def _bench_oracle_rtf(u, a: Bench) -> list[float]:
    """Real-time factor (simulated seconds per wall second) of oracle
    episodes, the physics-bound end of a campaign; after one untimed
    episode, which starts this process's policy host (an interpreter and
    the policies' imports, paid once per campaign worker)."""
    from vfi.cell_calibration import CellCalibration
    from vfi.eval.trial import EpisodeJob, run_episode
    from vfi.paths import DEFAULT_FORCE_LIMIT

    out = []
    for i in range(1 + max(1, a.repeats // 4)):
        t0 = time.perf_counter()
        run_episode(u, EpisodeJob("oracle", u.connector.name, u.cell, i, a.seed + i, "development", CellCalibration.nominal(),
                                  DEFAULT_FORCE_LIMIT))
        out.append(u._sim_time() / (time.perf_counter() - t0))
    return out[1:]


def run_bench(a: Bench) -> dict:
    from tqdm import tqdm

    from tasks.interface import CellArm

    os.makedirs(a.out, exist_ok=True)
    t = time.time()
    env = make_env(a.socket)
    t_make = time.time() - t
    u = env
    resets, steps, renders = [], [], {n: [] for n in RENDERS}
    # The first render of a process compiles the shaders (5-15 s here): warm
    # up once so the medians time rendering, not compilation.
    env.reset(seed=a.seed)
    t = time.perf_counter()
    u.render_cameras()
    t_first_render = time.perf_counter() - t
    for i in tqdm(range(a.repeats), desc="bench"):
        t = time.perf_counter()
        env.reset(seed=a.seed + i)
        resets.append(time.perf_counter() - t)
        arm = CellArm(u)
        X = arm.tool_pose()
        for _ in range(5):
            t = time.perf_counter()
            arm.step(X)
            steps.append(time.perf_counter() - t)
        for n in renders:
            cams = (n.removesuffix("_again"),)
            if n.endswith("_again"):
                u.render_cameras(cams)
            t = time.perf_counter()
            u.render_cameras(cams)
            renders[n].append(time.perf_counter() - t)
    sim_stages = _bench_sim_step(u, a.seed)
    rtf = _bench_oracle_rtf(u, a)
    stages = _bench_pose_pipeline(u, a)
    approach_ms = _bench_approach(u, a.repeats)
    env.close()
    res = dict(command="bench", socket=a.socket, make_s=round(t_make, 2), first_render_s=round(t_first_render, 2),
               **{f"pose_{k}_s_median": round(statistics.median(v), 4) for k, v in stages.items()},
               approach_pair_ms_median=round(statistics.median(approach_ms), 2),
               reset_s_median=round(statistics.median(resets), 4),
               step_s_median=round(statistics.median(steps), 4),
               sim_substeps_per_step=10,
               **{f"sim_step_{k}_ms": round(v, 4) for k, v in sim_stages.items()},
               oracle_real_time_factor_median=round(statistics.median(rtf), 2),
               **{f"render_{n}_s_median": round(statistics.median(v), 4) for n, v in renders.items()})
    with open(os.path.join(a.out, "bench.json"), "w") as f:
        json.dump(res, f, indent=1)
    return res


def _bench_pose_pipeline(u, a: Bench) -> dict[str, list[float]]:
    """Per-stage wall-clock of Zhang et al.'s pipeline on one core (torch and
    OpenCV at one thread) on wrist frames at the detection pose: detector,
    position (eq. 1-2), plane fit, super-resolution, warp + contour (yaw),
    and T_detect (detector + pose, rendering excluded), wall clock and CPU
    time (the CPU time is what one core spends when others compete for it)."""
    import cv2
    import torch

    from policies.vision import VisionOnlyPolicy, detection_pose, wrist_camera
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.control.motion import move_linear
    from vfi.eval.trial import episode_context

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    pol = VisionOnlyPolicy()
    pol._load()
    K, X_HC, _ = wrist_camera(CellCalibration.nominal())
    out: dict[str, list[float]] = {}
    for i in range(max(1, a.repeats // 4)):
        u.reset(seed=a.seed + i)
        arm = CellArm(u)
        ctx = episode_context(u, arm, pol)
        move_linear(arm, detection_pose(ctx, X_HC))
        obs = arm.observe(("wrist",))
        for _ in range(4):
            c0 = time.process_time()
            _, failure, t_total, st = pol.estimate(ctx, obs.cameras["wrist"], obs.q, K, X_HC, np.random.default_rng(i))
            for k, v in dict(st, t_detect=t_total, t_detect_cpu=time.process_time() - c0).items():
                out.setdefault(k, []).append(v)
    return out
