"""The ``vfi`` command (docs/architecture.md). Subcommands are typed dataclasses parsed
by tyro; each prints one JSON object with its headline figures as its last line."""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import tyro

from vfi.connectors import CONNECTORS, get_spec


@dataclass
class Demo:
    """The main job on shipped defaults: the cell's three camera views as a
    montage, then a few oracle and blind episodes per socket type with their
    results files, a summary table and a PNG strip of one episode."""

    socket: str = "hdmi"
    """Connector type of the camera montage."""
    episodes: int = 2
    """Episodes per policy and socket type."""
    seed: int = 0
    """Episode seed."""
    out: str = "out/demo"
    """Output directory."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (see vfi.config.CellConfig)."""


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


def _make_env(socket: str, perturb: list[str] | None = None):
    import gymnasium as gym

    import tasks  # noqa: F401  (registers the task)
    from vfi.config import parse_perturb

    cell = parse_perturb(perturb or [])
    return gym.make("VfiPanelInsert-v1", socket_type=socket, cell=cell, obs_mode="none", reward_mode="sparse")


def _montage(frames: dict) -> np.ndarray:
    import cv2

    tiles = []
    for name in ("wrist", "mono1", "mono2"):
        img = frames[name].image
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        img = cv2.resize(img, (int(img.shape[1] * 480 / img.shape[0]), 480), interpolation=cv2.INTER_AREA)
        cv2.putText(img, name, (12, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 0), 2)
        tiles.append(img)
    if "depth" in frames:
        tiles.insert(1, frames["depth"])
    return np.concatenate(tiles, axis=1)


def run_demo(a: Demo) -> dict:
    import cv2

    from tasks.interface import CellArm
    from vfi.control.motion import move_linear, pre_insertion_pose

    if a.socket not in CONNECTORS:
        raise ValueError(f"unknown socket type {a.socket!r}; known types: {', '.join(sorted(CONNECTORS))}")
    os.makedirs(a.out, exist_ok=True)
    env = _make_env(a.socket, a.perturb)
    env.reset(seed=a.seed)
    u = env.unwrapped
    arm = CellArm(u)
    # Show the plug hovering above the panel's nominal centre (no truth used):
    # the view the approach cameras are aimed at.
    X_nom = np.eye(4)
    X_nom[:3, 3] = np.asarray(u.cell.panel_xyz)
    X_nom[:3, :3] = arm.tool_pose()[:3, :3]
    move_linear(arm, pre_insertion_pose(X_nom, 0.2))
    t = time.time()
    frames = u.render_cameras()
    t_render = time.time() - t
    d = frames["wrist"].depth
    dvis = cv2.applyColorMap(np.clip((d - 0.15) / 0.35 * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    dvis[d == 0] = 0
    frames = dict(frames, depth=cv2.cvtColor(dvis, cv2.COLOR_BGR2RGB))
    path = os.path.join(a.out, "views.png")
    cv2.imwrite(path, cv2.cvtColor(_montage(frames), cv2.COLOR_RGB2BGR))
    env.close()
    from vfi.eval.trial import TrialConfig, read_results, run_trial, summarize, summary_table

    records = []
    for name in CONNECTORS:
        for pol in ("oracle", "blind"):
            cfg = TrialConfig(policy=pol, socket=name, episodes=a.episodes, seed=a.seed, perturb=a.perturb,
                              out=os.path.join(a.out, f"{pol}_{name}.jsonl"),
                              video=os.path.join(a.out, "episode_strip.png") if (pol, name) == ("oracle", a.socket) else None)
            run_trial(cfg)
            records += read_results(cfg.out)
    summary = summarize(records)
    table = summary_table(summary)
    with open(os.path.join(a.out, "summary.md"), "w") as f:
        f.write(table + "\n")
    print(table)
    return dict(command="demo", socket=a.socket, seed=a.seed, ports=list(u.layout.types), montage=path,
                render_s=round(t_render, 3), depth_valid_fraction=round(float((d > 0).mean()), 3),
                strip=os.path.join(a.out, "episode_strip.png"),
                success={k: f"{v['success']}/{v['n']}" for k, v in summary.items()})


def _bench_approach(u, repeats: int) -> list[float]:
    """The two-camera paper's processing of one image pair (both cameras, kernel to E) on
    one core, the plug hovering above the target socket."""
    from policies.approach import APPROACH_DZ
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear, pre_insertion_pose
    from vfi.hardware import mono_camera_poses, mono_K
    from vfi.perception.approach_measure import approach_estimate
    from vfi.perception.approach_model import MonoCamera

    arm = CellArm(u)
    X_Ws = u.target_socket_pose
    move_linear(arm, pre_insertion_pose(X_Ws, APPROACH_DZ))
    cams = [MonoCamera(mono_K(), X) for X in mono_camera_poses(u.cell.panel_xyz)]
    fr = u.render_cameras(("mono1", "mono2"))
    pair = [[fr["mono1"].image, fr["mono2"].image]]
    X_WT = arm.tool_pose()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        approach_estimate(pair, cams, X_WT, X_Ws, u.connector)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def run_bench(a: Bench) -> dict:
    from tqdm import tqdm

    from tasks.interface import CellArm

    os.makedirs(a.out, exist_ok=True)
    t = time.time()
    env = _make_env(a.socket)
    t_make = time.time() - t
    u = env.unwrapped
    resets, steps, renders = [], [], {n: [] for n in ("wrist", "mono1", "mono2")}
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
            t = time.perf_counter()
            u.render_cameras((n,))
            renders[n].append(time.perf_counter() - t)
    stages = _bench_pose_pipeline(u, a)
    approach_ms = _bench_approach(u, a.repeats)
    env.close()
    res = dict(command="bench", socket=a.socket, make_s=round(t_make, 2), first_render_s=round(t_first_render, 2),
               **{f"pose_{k}_s_median": round(statistics.median(v), 4) for k, v in stages.items()},
               approach_pair_ms_median=round(statistics.median(approach_ms), 2),
               reset_s_median=round(statistics.median(resets), 4),
               step_s_median=round(statistics.median(steps), 4),
               sim_substeps_per_step=10,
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

    from policies import EpisodeContext
    from policies.vision import VisionOnlyPolicy, detection_pose, wrist_camera
    from tasks.builders import port_poses_in_panel
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    pol = VisionOnlyPolicy()
    pol._load()
    K, X_HC, _ = wrist_camera(None)
    out: dict[str, list[float]] = {}
    for i in range(max(1, a.repeats // 4)):
        u.reset(seed=a.seed + i)
        arm = CellArm(u)
        ctx = EpisodeContext(arm=arm, spec=u.connector, cell=u.cell, port_types=list(u.layout.types),
                             X_panel_s_cad=port_poses_in_panel(u.layout))
        move_linear(arm, detection_pose(ctx, X_HC))
        obs = arm.observe(("wrist",))
        for _ in range(4):
            c0 = time.process_time()
            _, failure, t_total, st = pol.estimate(ctx, obs.cameras["wrist"], obs.q, K, X_HC, np.random.default_rng(i))
            for k, v in dict(st, t_detect=t_total, t_detect_cpu=time.process_time() - c0).items():
                out.setdefault(k, []).append(v)
    return out


@dataclass
class CalibrateFt:
    """F/T bias and payload from static poses; written to DIR/ft.json and
    compared with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held during calibration (part of the payload)."""
    seed: int = 0
    """Episode seed."""
    poses: int = 12
    """Static poses."""
    out: str = "out/calib"
    """Output directory."""


def run_calibrate_ft(a: CalibrateFt) -> dict:
    from calibration.ft import run_ft_calibration
    from tasks.interface import CellArm

    env = _make_env(a.socket)
    env.reset(seed=a.seed)
    u = env.unwrapped
    cal = run_ft_calibration(CellArm(u), a.poses, seed=a.seed)
    path = cal.save(os.path.join(a.out, "ft.json"))
    truth = u.ft_payload_truth()
    env.close()
    return dict(command="calibrate ft", file=path, mass_kg=round(cal.mass, 4), mass_true_kg=round(truth["mass"], 4),
                com_err_mm=round(float(np.linalg.norm(cal.com_F - truth["com_F"])) * 1e3, 3),
                bias_force_err_n=round(float(np.linalg.norm(cal.bias[:3] - truth["bias"][:3])), 3),
                bias_torque_err_nm=round(float(np.linalg.norm(cal.bias[3:] - truth["bias"][3:])), 4),
                residual_force_rms_n=round(cal.residual_force_rms, 3))


@dataclass
class CalibrateIntrinsics:
    """Wrist-camera intrinsics: the robot shows the camera the chessboard from
    many poses, OpenCV calibrates (Zhang); written to DIR/wrist_intrinsics.json
    and compared with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held (it hangs outside the camera's view)."""
    seed: int = 0
    """Episode seed (lighting, board placement) and seed of the view poses."""
    views: int = 25
    """Board views to collect."""
    out: str = "out/calib"
    """Output directory."""


@dataclass
class CalibrateHandEye:
    """Hand-eye X_HC from a fresh set of board views (FK gripper poses,
    solvePnP board poses), every OpenCV method compared, then a joint
    reprojection refinement; writes DIR/wrist.json (K, distortion, X_HC: what
    the wrist pipeline loads) and compares with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held (it hangs outside the camera's view)."""
    seed: int = 1
    """Episode seed and seed of the view poses (differs from the intrinsics run's)."""
    views: int = 25
    """Board views to collect."""
    intrinsics: str | None = None
    """Intrinsics file from ``vfi calibrate intrinsics`` (default DIR/wrist_intrinsics.json)."""
    method: str = "park"
    """Closed-form hand-eye solver whose result is refined and written (all are reported)."""
    refine: bool = True
    """Refine K, distortion and X_HC jointly by reprojection over all views."""
    out: str = "out/calib"
    """Output directory."""


def _board_views(socket: str, seed: int, n: int, desc: str):
    """Board views collected by the robot in the calibration scene, with the
    corners found in each; returns (views, corners or None, env)."""
    from tqdm import tqdm

    from calibration.wrist import collect_board_views, find_board_corners
    from tasks.interface import CellArm
    from vfi.control.robot_model import PandaModel
    from vfi.hardware import calib_board_pose_nominal

    env = _make_env(socket)
    env.reset(seed=seed, options=dict(calib_board=True))
    u = env.unwrapped
    arm = CellArm(u)
    with tqdm(total=n, desc=desc) as bar:
        views = collect_board_views(arm, PandaModel(), calib_board_pose_nominal(), n, seed=seed, progress=bar.update)
    return views, [find_board_corners(v.image) for v in views], env


def _K_errors(K: np.ndarray, K_true: np.ndarray) -> dict:
    return dict(fx_err_pct=round(100 * (K[0, 0] / K_true[0, 0] - 1), 4), fy_err_pct=round(100 * (K[1, 1] / K_true[1, 1] - 1), 4),
                cx_err_px=round(float(K[0, 2] - K_true[0, 2]), 3), cy_err_px=round(float(K[1, 2] - K_true[1, 2]), 3))


def _pose_errors(X: np.ndarray, X_true: np.ndarray) -> dict:
    from vfi.geometry import pose_error

    e_p, e_r = pose_error(X, X_true)
    return dict(trans_err_mm=round(e_p * 1e3, 4), rot_err_deg=round(float(np.degrees(e_r)), 4))


def run_calibrate_intrinsics(a: CalibrateIntrinsics) -> dict:
    from calibration.wrist import calibrate_intrinsics
    from vfi.hardware import WRIST_H, WRIST_K_NOMINAL, WRIST_W

    views, corners, env = _board_views(a.socket, a.seed, a.views, "intrinsics views")
    found = [c for c in corners if c is not None]
    intr = calibrate_intrinsics(found, (WRIST_W, WRIST_H))
    path = intr.save(os.path.join(a.out, "wrist_intrinsics.json"))
    K_true = env.unwrapped.true_intrinsics_opencv("wrist")
    env.close()
    return dict(command="calibrate intrinsics", file=path, views=len(views), views_with_board=len(found),
                rms_px=round(intr.rms, 4), K=np.round(intr.K, 3).tolist(), dist=np.round(intr.dist, 5).tolist(),
                **_K_errors(intr.K, K_true), nominal=_K_errors(WRIST_K_NOMINAL, K_true))


def run_calibrate_hand_eye(a: CalibrateHandEye) -> dict:
    from calibration.wrist import (
        HAND_EYE_METHODS,
        REFINED,
        Intrinsics,
        WristCalibration,
        board_pose,
        board_spread,
        calibrate_hand_eye,
        refine_wrist_calibration,
    )
    from vfi.hardware import X_HC_CAD

    if a.method not in HAND_EYE_METHODS:
        raise ValueError(f"unknown hand-eye method {a.method!r}; known: {', '.join(HAND_EYE_METHODS)}")
    intr = Intrinsics.load(a.intrinsics or os.path.join(a.out, "wrist_intrinsics.json"))
    views, corners, env = _board_views(a.socket, a.seed, a.views, "hand-eye views")
    u = env.unwrapped
    X_HC_true, K_true = u.true_X_HC(), u.true_intrinsics_opencv("wrist")
    env.close()
    X_WH = [v.X_WH for v, c in zip(views, corners) if c is not None]
    found = [c for c in corners if c is not None]
    X_CB = [board_pose(c, intr.K, intr.dist) for c in found]
    methods, X_HC = {}, {}
    for m in HAND_EYE_METHODS:
        X_HC[m] = calibrate_hand_eye(X_WH, X_CB, m)
        sp, sr = board_spread(X_WH, X_CB, X_HC[m])
        methods[m] = dict(**_pose_errors(X_HC[m], X_HC_true), board_spread_mm=round(sp * 1e3, 4),
                          board_spread_deg=round(float(np.degrees(sr)), 4))
    K, dist, X, rms = intr.K, intr.dist, X_HC[a.method], intr.rms
    res = dict(command="calibrate hand-eye", views=len(views), views_with_board=len(found), method=a.method,
               refined=a.refine, methods=methods)
    if a.refine:
        r = refine_wrist_calibration(found, X_WH, K, dist, X)
        K, dist, X, rms = r.K, r.dist, r.X_HC, r.rms
        res["refined_errors"] = dict(**_pose_errors(X, X_HC_true), rms_px=round(rms, 4), **_K_errors(K, K_true))
    path = WristCalibration(K, dist, X, intr.image_size, rms, a.method + REFINED * a.refine, len(found)).save(
        os.path.join(a.out, "wrist.json"))
    return dict(file=path, **res, **_pose_errors(X, X_HC_true), **_K_errors(K, K_true),
                nominal=_pose_errors(X_HC_CAD, X_HC_true))


def run_trial_cmd(a) -> dict:
    from vfi.eval.trial import run_trial, summary_table

    summary = run_trial(a)
    print(summary_table(summary))
    return dict(command="trial", out=a.out, summary=summary)


@dataclass
class Report:
    """Markdown report and PNG plots of one or more results files."""

    files: tyro.conf.Positional[list[str]]
    """Results files (JSON lines)."""
    out: str = "out/report"
    """Output directory."""
    seed: int = 0
    """Unused (every subcommand takes --seed)."""


def run_report(a: Report) -> dict:
    from vfi.eval.report import write_report

    return dict(command="report", **write_report(a.files, a.out))


@dataclass
class TrainSuperres:
    """Train the ESPCN x4 of the yaw step on pairs of wrist renders (normal
    render with sensor noise -> real 4x-focal render of the same window) and
    report PSNR against bicubic on held-out episodes."""

    pairs: int = 48
    """Training pairs (one per episode)."""
    test_pairs: int = 12
    """Held-out pairs (episodes seeded apart from the training ones)."""
    epochs: int = 60
    """Training epochs."""
    seed: int = 0
    """Seed of the episodes, patches and initial weights."""
    out: str = "checkpoints/espcn_x4.pt"
    """Checkpoint to write."""


def run_train_superres(a: TrainSuperres) -> dict:
    import torch
    from tqdm import tqdm

    from tasks.truth_views import superres_pairs
    from vfi.perception.superres import psnr, save_espcn, train_espcn, upscale

    torch.set_num_threads(1)
    env = _make_env("hdmi")
    rng = np.random.default_rng(a.seed)
    lo, hi = superres_pairs(env.unwrapped, tqdm(range(a.seed, a.seed + a.pairs), desc="render train"), rng)
    lo_t, hi_t = superres_pairs(env.unwrapped, tqdm(range(a.seed + 50_000, a.seed + 50_000 + a.test_pairs),
                                                    desc="render test"), rng)
    env.close()
    t = time.time()
    model, losses = train_espcn(lo, hi, epochs=a.epochs, seed=a.seed, progress=lambda r: tqdm(r, desc="train"))
    t_train = time.time() - t
    p_sr = [psnr(upscale(model, x), y) for x, y in zip(lo_t, hi_t)]
    p_bi = [psnr(upscale(None, x, "bicubic"), y) for x, y in zip(lo_t, hi_t)]
    meta = dict(pairs=a.pairs, epochs=a.epochs, seed=a.seed, psnr_test_espcn_db=float(np.mean(p_sr)),
                psnr_test_bicubic_db=float(np.mean(p_bi)), command=f"vfi train superres --pairs {a.pairs} "
                f"--test-pairs {a.test_pairs} --epochs {a.epochs} --seed {a.seed} --out {a.out}")
    save_espcn(model, a.out, meta)
    return dict(command="train superres", out=a.out, train_s=round(t_train, 1), final_loss=round(losses[-1], 6),
                psnr_test_espcn_db=round(float(np.mean(p_sr)), 2), psnr_test_bicubic_db=round(float(np.mean(p_bi)), 2),
                test_pairs=a.test_pairs)


def _eval_pose_cls():
    from vfi.eval.pose import EvalPose

    return EvalPose


def run_eval_pose_cmd(a) -> dict:
    from vfi.eval.pose import run_eval_pose

    return run_eval_pose(a)
class DatasetDetector:
    """Render the detector's data set from the cell (Zhang et al. III-A): wrist RGB
    images across the randomization and viewpoints around the detection pose,
    one box + type per socket in view; PNGs + labels.json in DIR."""

    n: int = 100
    """Images (Zhang et al.: 100, split 72 train / 18 val / 10 test)."""
    seed: int = 0
    """First episode seed; image i uses episode seed + i."""
    out: str = "out/detector_data"
    """Output directory."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (see vfi.config.CellConfig)."""


def run_dataset_detector(a: DatasetDetector) -> dict:
    from tqdm import tqdm

    from tasks.datasets import render_dataset
    from vfi.config import parse_perturb

    if a.n < 1:
        raise ValueError(f"--n {a.n}: need at least one image")
    res = render_dataset(a.out, a.n, a.seed, cell=parse_perturb(a.perturb), progress=lambda it: tqdm(it, desc="render"))
    return dict(command="dataset detector", out=a.out, seed=a.seed, **res)


def _fig(v: float) -> float | None:
    """A figure for the JSON line: 4 decimals, None where undefined (NaN)."""
    return None if v != v else round(v, 4)


@dataclass
class TrainDetector:
    """Train the socket detector from scratch on a data set from `vfi dataset
    detector` (train split; the best validation mAP@0.5 is kept) and write the
    checkpoint."""

    data: str = "out/detector_data"
    """Data set directory (labels.json + PNGs)."""
    out: str = "checkpoints/detector.pt"
    """Checkpoint path."""
    seed: int = 0
    """Initialisation and augmentation seed."""
    iters: int = 1800
    """Optimizer steps (batches of 8 crops)."""
    widths: tuple[int, int, int] = (32, 64, 96)
    """Network channels at strides 4, 8, 16."""
    threads: int = 1
    """Torch CPU threads (the machine is shared)."""


def run_train_detector(a: TrainDetector) -> dict:
    import shlex
    import sys

    import torch
    from tqdm import tqdm

    from vfi.perception.detector import save_detector
    from vfi.perception.detector_data import load_dataset
    from vfi.perception.detector_train import TrainConfig, evaluate, train_detector

    torch.set_num_threads(a.threads)
    data = load_dataset(a.data)
    command = "vfi " + " ".join(shlex.quote(x) for x in sys.argv[1:])
    det, log = train_detector(data, TrainConfig(iters=a.iters, widths=a.widths), a.seed, command,
                              progress=lambda it: tqdm(it, desc="train"))
    path = save_detector(det, a.out)
    val = evaluate(det, data, "val")
    test = evaluate(det, data, "test") if data.split("test") else None
    return dict(command="train detector", out=str(path), data=a.data, seed=a.seed, n_train=len(data.split("train")),
                n_val=len(data.split("val")), n_test=len(data.split("test")), train_time_s=log["train_time_s"],
                val_map50=_fig(val["map50"]), val_type_accuracy=_fig(val["type_accuracy"]),
                test_map50=None if test is None else _fig(test["map50"]), size_bytes=os.path.getsize(path),
                curve=log["log"])


@dataclass
class EvalDetector:
    """Score a detector checkpoint on fresh renders (episode seeds not used in
    its training): mAP@0.5 per type and mean, type accuracy, and time per
    image on one core."""

    n: int = 200
    """Fresh images to render (or the size of --data if given)."""
    seed: int = 100000
    """First episode seed of the fresh renders (must not overlap training)."""
    out: str = "out/detector_eval"
    """Output directory (the renders, eval.json)."""
    checkpoint: str = "checkpoints/detector.pt"
    """Checkpoint to score."""
    data: str | None = None
    """Score on an existing data set instead of rendering (all its images)."""


def run_eval_detector(a: EvalDetector) -> dict:
    import torch
    from tqdm import tqdm

    from vfi.perception.detector import load_detector
    from vfi.perception.detector_data import load_dataset
    from vfi.perception.detector_train import score_detections

    torch.set_num_threads(1)
    det = load_detector(a.checkpoint)
    if a.data is None:
        from tasks.datasets import render_dataset

        render_dataset(a.out, a.n, a.seed, splits=(0.0, 0.0), progress=lambda it: tqdm(it, desc="render"))
    data = load_dataset(a.data or a.out)
    overlap = {im.episode_seed for im in data.images} & set(det.meta["train_seeds"])
    if overlap:
        raise ValueError(f"{len(overlap)} evaluation episode seeds were used in training (e.g. {min(overlap)}): "
                         "choose fresh seeds with --seed")
    per, times = [], []
    for im in tqdm(data.images, desc="detect"):
        rgb = data.load_rgb(im)
        t = time.perf_counter()
        dets = det.detect(rgb, 0.05)
        times.append(time.perf_counter() - t)
        per.append((dets, im))
    m = score_detections(per, data.types)
    res = dict(command="eval detector", checkpoint=a.checkpoint, data=a.data or a.out, n_images=len(data.images),
               first_seed=min(im.episode_seed for im in data.images), map50=_fig(m["map50"]),
               ap50={k: _fig(v) for k, v in m["ap50"].items()}, type_accuracy=_fig(m["type_accuracy"]),
               n_sockets=m["n_gt"], ms_per_image_median=round(1e3 * statistics.median(times), 1),
               ms_per_image_p90=round(1e3 * float(np.percentile(times, 90)), 1), threads=1)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(res, f, indent=1)
    return res


def _trial_cls():
    from vfi.eval.trial import TrialConfig

    return TrialConfig


@dataclass
class CalibrateStereo:
    """The two-camera paper's vision calibration with the robot as the measuring system:
    the robot is taught one port (plug seated, lifted straight out to the
    hover height), moves the plug by known displacements, and each camera's
    linear pixel->mm factor and image-axis direction are fitted; then each
    socket type's zero-error offset is taught the same way, in several
    episodes. Written to DIR/stereo.json and compared with the
    cell's true cameras."""

    socket: str = "rj45"
    """Plug/socket type whose port the displacements are made above."""
    offset_types: list[str] = field(default_factory=lambda: list(CONNECTORS))
    """Socket types whose zero-error offsets are taught."""
    seed: int = 0
    """Episode seed."""
    offset_episodes: int = 20
    """Randomized episodes (seeds seed, seed + 1, ...) each type's zero is
    taught in (`calibration.stereo.taught_zero`: the offsets as a line in the
    plug's view yaw, the plug-angle zero their median): an episode's panel
    pose, lighting and port neighbours put their own into the offset (sd
    over 20 episodes: 0.24 / 0.43 px for HDMI's cameras, 0.56 / 0.56 px for
    USB-A's), so five episodes left HDMI's and USB-A's means 0.24-0.42 px
    from those of 80 other episodes."""
    half_range_mm: float = 2.0
    """Displacements on a square grid within +-this (mm)."""
    grid: int = 5
    """Grid points per axis."""
    acquisitions: int = 3
    """Image pairs averaged per displacement."""
    out: str = "out/calib"
    """Output directory."""


def _taught_hover(socket: str, seed: int, drawing_pose: bool = True):
    """An env of ``socket`` with the plug taught into the target port and
    lifted straight out to the approach height, as an integrator jogs it.
    ``drawing_pose``: the panel at its drawing pose and the socket pose the
    drawing's; otherwise the panel as the episode randomizes it and the
    socket pose where the robot seated the plug (its kinematics: the tool
    frame at the seat, raised by the insertion depth). Returns (env, arm,
    X_Ws, hover pose), or raises ValueError if the insertion failed."""
    from policies.approach import APPROACH_DZ
    from tasks.builders import socket_pose_in_panel
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert
    from vfi.control.motion import move_linear
    from vfi.geometry import make_pose

    env = _make_env(socket, ["panel_rot_range_deg=0", "panel_pos_range=0", "panel_z_range=0"] if drawing_pose else [])
    env.reset(seed=seed)
    u = env.unwrapped
    taught = scripted_insert(u)
    if not taught.success:
        env.close()
        raise ValueError(f"calibrate stereo: teaching the {socket} insertion position in episode {seed} failed "
                         f"({taught.reason})")
    arm = CellArm(u)
    X_seat = arm.tool_pose()
    X0 = X_seat.copy()
    X0[:3, 3] += X0[:3, 2] * (u.connector.insertion_depth + APPROACH_DZ)
    move_linear(arm, X0, speed=0.01)
    if drawing_pose:
        X_Ws = u.cell.X_W_panel_nominal() @ socket_pose_in_panel(u.layout, u.target_index)
    else:
        X_Ws = X_seat @ make_pose(p=np.array([0.0, 0.0, u.connector.insertion_depth]))
    return env, arm, X_Ws, X0


def run_calibrate_stereo(a: CalibrateStereo) -> dict:
    from calibration.stereo import calibration_displacements, collect_stereo, fit_stereo, measure_offset, taught_zero
    from vfi.calib_io import CalibrationError
    from vfi.config import parse_perturb
    from vfi.hardware import mono_camera_poses, mono_K
    from vfi.perception.approach_model import MonoCamera, view_yaw_deg

    if a.offset_episodes < 1:
        raise ValueError(f"offset_episodes={a.offset_episodes}: at least one episode is needed")
    cams = [MonoCamera(mono_K(), X) for X in mono_camera_poses(parse_perturb([]).panel_xyz)]
    env, arm, X_Ws, X0 = _taught_hover(a.socket, a.seed)
    u = env.unwrapped
    d, dx, _, ang, failed = collect_stereo(arm, cams, u.connector, X_Ws, X0,
                                           calibration_displacements(a.half_range_mm * 1e-3, a.grid), a.acquisitions)
    cal = fit_stereo(d, dx, a.socket, ang)
    G_true = u.true_mono_G()
    env.close()
    skipped, spread, episodes = {}, {}, []
    for t in a.offset_types:
        # Taught on panels as the episodes randomize them, where the approach
        # step will work; an episode whose teaching fails is skipped and
        # reported, never filled in.
        skipped[t] = []
        for seed in range(a.seed, a.seed + a.offset_episodes):
            try:
                e, arm_t, X_Ws_t, X0_t = _taught_hover(t, seed, drawing_pose=False)
            except ValueError as err:
                skipped[t].append(str(err))
                continue
            try:
                dx_t, ang_t = measure_offset(arm_t, cams, e.unwrapped.connector, X_Ws_t, X0_t, a.acquisitions, cal.G)
                episodes.append(dict(socket=t, episode=seed, dx_px=np.where(np.isnan(dx_t), None, dx_t).tolist(),
                                     angle_deg=[float(v) for v in ang_t],
                                     view_yaw_deg=[view_yaw_deg(cam, X0_t) for cam in cams]))
            except CalibrationError as err:
                skipped[t].append(f"episode {seed}: {err}")
            finally:
                e.close()
        taught = [r for r in episodes if r["socket"] == t]
        if not taught:
            raise CalibrationError(f"calibrate stereo: no {t} offset could be taught: {skipped[t][0]}")
        z = cal.zeros[t] = taught_zero(*(np.array([r[k] for r in taught], float)
                                         for k in ("dx_px", "view_yaw_deg", "angle_deg")))
        # What is left of each episode's offset, per camera and rim, once the yaw line is taken out.
        spread[t] = np.nanstd([np.array(r["dx_px"], float) - z.offset_at(np.array(r["view_yaw_deg"]))
                               for r in taught], axis=0)
    path = cal.save(os.path.join(a.out, "stereo.json"))
    with open(os.path.join(a.out, "stereo_samples.jsonl"), "w") as f:
        for dk, xk, ak in zip(d, dx, ang):
            f.write(json.dumps(dict(d_mm=[float(v) * 1e3 for v in dk], dx_px=[float(v) for v in xk],
                                    angle_deg=[float(v) for v in ak])) + "\n")
        for why in failed:
            f.write(json.dumps(dict(failure=why)) + "\n")
        for rec in episodes:
            f.write(json.dumps(rec) + "\n")
        for t, whys in skipped.items():
            for why in whys:
                f.write(json.dumps(dict(socket=t, failure=why)) + "\n")
    f_true = 1.0 / np.linalg.norm(G_true, axis=1)
    zf = cal.zero_fields()
    return dict(command="calibrate stereo", file=path, samples=cal.n_samples, failed=len(failed),
                factor_um_per_px=[round(float(v) * 1e6, 3) for v in cal.factor_m_per_px],
                factor_true_um_per_px=[round(float(v) * 1e6, 3) for v in f_true],
                factor_err_pct=[round(float(v), 3) for v in (cal.factor_m_per_px / f_true - 1) * 100],
                axis_deg=[round(float(v), 2) for v in cal.axis_deg],
                axis_true_deg=[round(float(v), 2) for v in np.degrees(np.arctan2(G_true[:, 1], G_true[:, 0]))],
                offsets_px={k: np.round(v, 3).tolist() for k, v in zf["offsets_px"].items()},
                offset_episodes_skipped=skipped,
                offset_spread_px={k: np.round(v, 3).tolist() for k, v in spread.items()},
                offset_slopes_px_per_deg={k: np.round(v, 4).tolist() for k, v in zf["offset_slopes_px_per_deg"].items()},
                angle_offsets_deg={k: [round(float(x), 3) for x in v] for k, v in zf["angle_offsets_deg"].items()},
                residual_max_px=[round(float(v), 4) for v in cal.residual_px],
                residual_rms_px=[round(float(v), 4) for v in cal.rms_px],
                accuracy_um=[round(float(v) * 1e6, 1) for v in cal.accuracy_m])


@dataclass
class EvalApproach:
    """The two-camera paper's tests (section 5-6) in the cell: the position test (plug at
    positions over a +-2 mm work area around the insertion position, finer
    near the centre, several acquisitions each; Fig. 6 as a PNG, accuracy,
    repeatability) and the inclination test (positions at constant plug
    inclination). The panel is square to the cameras as in the paper."""

    socket: str = "rj45"
    """Plug/socket type."""
    seed: int = 0
    """Episode seed (and of the work-area positions)."""
    points: int = 72
    """Positions of the position test (the paper: 72)."""
    incl_points: int = 194
    """Positions of the inclination test (the paper: 194); 0 skips it."""
    incl_deg: float = 3.0
    """Constant in-hand inclination of the plug in the inclination test."""
    acquisitions: int = 3
    """Image pairs per position (the paper: three)."""
    half_range_mm: float = 2.0
    """Half-width of the work area (mm)."""
    calib: str | None = None
    """stereo.json from `vfi calibrate stereo`; without it, the drawing's G."""
    capture_trials: int = 0
    """Trials of the capture test (default randomization, seed-000 coarse pose,
    in-hand offset up to capture_grasp_mm); 0 skips it."""
    capture_grasp_mm: float = 1.5
    """Largest in-hand plug offset of the capture test (mm)."""
    capture_grasp: Literal["disc", "pads"] = "disc"
    """In-hand offset of the capture test: uniform in a disc in the plug's
    cross-section, or along the finger pads only (the plug's long side; a
    parallel gripper centres the plug between its jaws)."""
    capture_acquisitions: int = 1
    """Image pairs per look in the capture test."""
    calib_dir: str | None = "calibration/data"
    """Calibration files the capture test's policies read (wrist.json, stereo.json)."""
    out: str = "out/approach"
    """Output directory."""


def _run_rig(a: EvalApproach, n: int, grasp_error: dict | None, name: str) -> list[dict]:
    from tqdm import tqdm

    from calibration.stereo import StereoCalibration
    from policies.approach import APPROACH_DZ
    from tasks.approach_rig import measure_at_offsets, work_area_offsets
    from vfi.hardware import mono_camera_poses, mono_K
    from vfi.perception.approach_model import MonoCamera

    env = _make_env(a.socket, ["panel_rot_range_deg=0"])
    opts = dict(panel_pose=dict(dxyz=(0.0, 0.0, 0.0), abg_deg=(0.0, 0.0, 0.0)))
    if grasp_error is not None:
        opts["grasp_error"] = grasp_error
    env.reset(seed=a.seed, options=opts)
    cams = [MonoCamera(mono_K(), X) for X in mono_camera_poses(env.unwrapped.cell.panel_xyz)]
    cal = StereoCalibration.load(a.calib) if a.calib else None
    G = None if cal is None else cal.G
    zero = None if cal is None else cal.zero(a.socket)
    offsets = work_area_offsets(n, a.half_range_mm * 1e-3, np.random.default_rng([a.seed, len(name)]))
    with tqdm(total=n, desc=name) as bar:
        recs = measure_at_offsets(env.unwrapped, cams, offsets, a.acquisitions, APPROACH_DZ, G, zero, bar)
    env.close()
    with open(os.path.join(a.out, f"{name}.jsonl"), "w") as f:
        for r in recs:
            f.write(json.dumps(r) + "\n")
    return recs


def run_eval_approach(a: EvalApproach) -> dict:
    from vfi.eval.approach import inclination_summary, plot_fig6, position_summary

    os.makedirs(a.out, exist_ok=True)
    res = dict(command="eval approach", socket=a.socket, position_calib=a.calib)
    if a.points:
        pos = _run_rig(a, a.points, dict(dxy=(0.0, 0.0), rotvec=(0.0, 0.0, 0.0)), "position")
        res["position"] = position_summary(pos)
        res["fig6"] = plot_fig6(pos, os.path.join(a.out, "fig6.png")) if res["position"].get("n_ok", 0) >= 4 else None
    if a.incl_points:
        t = np.radians(a.incl_deg) / np.sqrt(2)
        inc = _run_rig(a, a.incl_points, dict(dxy=(0.0, 0.0), rotvec=(t, t, 0.0)), "inclination")
        res["inclination"] = inclination_summary(inc)
    if a.capture_trials:
        res["capture"] = _run_capture(a)
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(res, f, indent=1)
    return res


def _run_capture(a: EvalApproach) -> dict:
    from tqdm import tqdm

    from tasks.approach_rig import capture_trial
    from vfi.eval.trial import wilson_interval

    path = os.path.join(a.out, "capture.jsonl")
    done = {}
    if os.path.exists(path):
        for line in open(path):
            try:
                r = json.loads(line)
                # Records of another configuration in the same file are not this run's.
                if (r.get("grasp", "disc"), r.get("acquisitions", a.capture_acquisitions)) == (
                        a.capture_grasp, a.capture_acquisitions):
                    done[r["seed"]] = r
            except (json.JSONDecodeError, KeyError, AttributeError):
                continue
    env = _make_env(a.socket)
    with open(path, "a") as f:
        for i in tqdm(range(a.capture_trials), desc="capture"):
            if a.seed + i in done:
                continue
            r = capture_trial(env.unwrapped, a.seed + i, a.capture_grasp_mm, a.capture_acquisitions, 3, a.calib_dir,
                              grasp=a.capture_grasp)
            done[r["seed"]] = r
            f.write(json.dumps(r) + "\n")
            f.flush()
    env.close()
    rs = [done[a.seed + i] for i in range(a.capture_trials)]
    k = sum(r["captured"] for r in rs)
    lo, hi = wilson_interval(k, len(rs))
    res = np.abs([r["residual_mm"] for r in rs if r["residual_mm"] is not None])
    coarse = np.abs([r["coarse_residual_mm"] for r in rs if r["coarse_residual_mm"] is not None])
    fails: dict[str, int] = {}
    for r in rs:
        if r["failure"]:
            fails[r["failure"][:60]] = fails.get(r["failure"][:60], 0) + 1
    return dict(n=len(rs), captured=k, rate=k / len(rs), ci95=[round(lo, 4), round(hi, 4)],
                residual_p95_mm=[round(float(v), 3) for v in np.percentile(res, 95, axis=0)] if len(res) else None,
                coarse_in_range=int(np.sum(np.all(coarse < np.array(get_spec(a.socket).capture_range) * 1e3, axis=1))),
                looks_mean=round(float(np.mean([r["looks"] for r in rs])), 2), failures=fails)


COMMANDS = {
    ("demo",): (Demo, run_demo),
    ("trial",): (_trial_cls, run_trial_cmd),
    ("report",): (Report, run_report),
    ("bench",): (Bench, run_bench),
    ("calibrate", "ft"): (CalibrateFt, run_calibrate_ft),
    ("calibrate", "stereo"): (CalibrateStereo, run_calibrate_stereo),
    ("eval", "approach"): (EvalApproach, run_eval_approach),
    ("train", "superres"): (TrainSuperres, run_train_superres),
    ("eval", "pose"): (_eval_pose_cls, run_eval_pose_cmd),
    ("dataset", "detector"): (DatasetDetector, run_dataset_detector),
    ("train", "detector"): (TrainDetector, run_train_detector),
    ("eval", "detector"): (EvalDetector, run_eval_detector),
    ("calibrate", "intrinsics"): (CalibrateIntrinsics, run_calibrate_intrinsics),
    ("calibrate", "hand-eye"): (CalibrateHandEye, run_calibrate_hand_eye),
}


def main(argv: list[str] | None = None) -> None:
    import sys

    argv = sys.argv[1:] if argv is None else argv
    for key, (cls, runner) in sorted(COMMANDS.items(), key=lambda kv: -len(kv[0])):
        if tuple(argv[: len(key)]) == key:
            cls = cls if isinstance(cls, type) else cls()
            cfg = tyro.cli(cls, args=argv[len(key):], prog="vfi " + " ".join(key))
            try:
                res = runner(cfg)
            except ValueError as e:
                raise SystemExit(f"vfi: error: {e}") from None
            print(json.dumps(res))
            return
    names = ", ".join(" ".join(k) for k in COMMANDS)
    raise SystemExit(f"vfi: unknown command {' '.join(argv[:2])!r}; commands: {names}")


if __name__ == "__main__":
    main()
