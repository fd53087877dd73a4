"""`vfi trial`: the trial runner, its checked inputs, truth-side scoring and
summary statistics.

Records go through :mod:`vfi.results` (one per episode, fsynced; a re-run
of the same command resumes). Every record carries the configuration that
produced it, the resume key: policy, socket, seeds, perturbations, the whole
cell, the force limit, the calibration files and checkpoints with their
hashes, and the code version (``-dirty`` for uncommitted code).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vfi.cell_calibration import CellCalibration
from vfi.config import CellConfig, check_range, parse_perturb
from vfi.connectors import get_spec, spec_data
from vfi.errors import InputError
from vfi.eval.stats import wilson_interval
from vfi.geometry import inv, pose_error
from vfi.paths import DEFAULT_CALIB_DIR, DEFAULT_FORCE_LIMIT, calib_path, model_file
from vfi.provenance import checkpoint_hashes, code_version, parse_calib_dir
from vfi.results import RUN_IDENTITY_IGNORES, ResultsWriter, check_output_path, normalise, read_records, run_identity
from vfi.seeds import DEVELOPMENT, check_evaluation_seeds

RECORD_FIELDS = ("success", "eps_pos_mm", "eps_ori_deg", "t_detect_s", "t_insert_s", "t_total_s", "attempts",
                 "peak_force_n", "failure", "force_limit_tripped")
WALL_CLOCK_FIELDS = ("t_detect_s", "t_total_s", "wall_s")
"""Fields measured in wall-clock time: they differ between identical runs."""


@dataclass
class RunOptions:
    """The options of a run of policies on the cell that `vfi trial` and
    `vfi campaign` share, with one meaning and one default: the seeds, the
    cell, the calibration and the safety bound. A campaign hands its own to
    each of its trials (:func:`vfi.eval.campaign.trials`)."""

    seed: int = DEVELOPMENT.start
    """Campaign seed; episode i uses seed + i, the same for every policy (paired
    trials). Development seeds by default; headline figures use test seeds
    (vfi.seeds.TEST)."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (vfi.config.CellConfig fields, each key once)."""
    force_limit: float = DEFAULT_FORCE_LIMIT
    """Wrench bound that stops a motion and fails the episode (N, in (0, 100])."""
    calib_dir: str = DEFAULT_CALIB_DIR
    """Directory of the calibration files the policy reads (checked before the
    run: present, schema, taught on this cell); 'none' for the data-sheet
    values (the ablation). The default names the shipped files wherever
    the command runs."""
    allow_truth_labels: bool = False
    """Run a policy whose force network was trained on the simulator's truth
    labels (`vfi train force --labels truth`, the ablation); refused otherwise.
    The records then name those networks (config.truth_labelled)."""
    policy_option: list[str] = field(default_factory=list)
    """The policy's options as KEY=VALUE (its Options dataclass: docs/policies.md;
    'none' for no value where allowed), each key once; written into every
    record's config.policy_options. In a campaign each key goes to the
    policies that have it."""

    def run_options(self) -> dict:
        """These options as keyword arguments (of another command's options)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(RunOptions)}


@dataclass
class TrialConfig(RunOptions):
    """One campaign: a policy on a socket type over seeded episodes."""

    policy: str = "oracle"
    """Policy name (see policies.POLICIES), or package.module:Class for your own
    (docs/policies.md); it runs in a process of its own."""
    socket: str = "hdmi"
    """Target connector type."""
    episodes: int = 10
    """Number of episodes (1 to 100000)."""
    out: str = "out/trial.jsonl"
    """Results file (JSON lines, appended; a re-run of the same command resumes)."""
    video: str | None = None
    """Record chosen episodes (--video-camera) to this path: an MP4, or a PNG
    strip of six frames if it ends in .png; with several episodes the episode
    index is appended to the name."""
    video_episodes: list[int] = field(default_factory=lambda: [0])
    """Episode indices to record with --video."""
    video_camera: Literal["insertion", "overview"] = "insertion"
    """'insertion': beside the target socket, level with its face (the plug
    going in); 'overview': the whole cell (the hand hides the opening)."""


FORCE_LIMIT_MAX = 100.0
"""Largest force limit accepted (N): the plugs' data-sheet insertion forces
are under 40 N; a limit far above them is no safety."""


def check_force_limit(value: float) -> float:
    """``--force-limit``: a finite force in (0, FORCE_LIMIT_MAX] N, or an InputError."""
    if not math.isfinite(value) or not 0 < value <= FORCE_LIMIT_MAX:
        raise InputError(f"--force-limit {value}: must be a finite force in (0, {FORCE_LIMIT_MAX:g}] N")
    return float(value)


@dataclass(frozen=True)
class Prepared:
    """A trial's checked inputs: nothing is built or written before these pass."""

    policy: type
    """The policy's class (its declarations: truth, calibration files,
    checkpoints, cameras); it runs in the policy host, never here."""
    cell: CellConfig
    calibration: CellCalibration
    """The policy's declared calibration files, checked and read once here
    (the data-sheet values for ``--calib-dir none``): every episode's policy,
    in any worker, is given this, and no file is read again; the record's
    ``config`` names the directory as given and the files by their hashes."""
    config: dict
    seed_split: str
    options: object
    """The policy's options (its class's ``Options``), checked."""


@dataclass(frozen=True)
class EpisodeJob:
    """One episode and everything its record depends on: a trial's checked
    inputs (:class:`Prepared`) and the episode's index and seed. A trial runs
    its jobs in turn; a campaign's driver makes them and its workers run them
    (pickled to a pool process or a Ray task), so a job is plain data."""

    policy: str
    """A registered policy name or ``package.module:Class``."""
    socket: str
    """Target connector type."""
    cell: CellConfig
    """The cell the episode's environment is built as, parsed once from
    ``--perturb`` when the trial was prepared."""
    episode: int
    """Index of the episode in its trial."""
    seed: int
    """Reset seed (the trial's seed + ``episode``)."""
    seed_split: str
    """The declared seed range the seed lies in (:mod:`vfi.seeds`)."""
    calibration: CellCalibration
    """The calibration, read once when the trial was prepared."""
    force_limit: float
    """Wrench bound that stops a motion (N)."""
    policy_options: tuple[tuple[str, object], ...] = ()
    """The policy's options as (field, value) pairs, checked when the trial
    was prepared; the policy host makes the policy with them."""


def episode_job(cfg: TrialConfig, p: Prepared, episode: int) -> EpisodeJob:
    """Episode ``episode`` of the trial ``cfg`` prepared as ``p``."""
    return EpisodeJob(policy=cfg.policy, socket=cfg.socket, cell=p.cell, episode=episode,
                      seed=cfg.seed + episode, seed_split=p.seed_split, calibration=p.calibration,
                      force_limit=cfg.force_limit, policy_options=tuple(dataclasses.asdict(p.options).items()))


def prepare(cfg: TrialConfig) -> Prepared:
    """Validate every option of ``cfg`` and the files it names (an InputError
    naming the option if one is bad); the resume key."""
    from policies import policy_class
    from policies.base import parse_options

    cls = policy_class(cfg.policy)
    options = parse_options({cfg.policy: cls}, cfg.policy_option)[cfg.policy]
    get_spec(cfg.socket)
    check_range("--episodes", cfg.episodes, 1, 100_000)
    split = check_evaluation_seeds(cfg.seed, cfg.episodes)
    check_force_limit(cfg.force_limit)
    cell = parse_perturb(cfg.perturb)
    if cls.needs_approach_cameras and not cell.approach_cameras:
        raise InputError(f"--policy {cfg.policy} needs the fixed cameras; this cell has none (approach_cameras=False)")
    check_output_path(cfg.out)
    if cfg.video is not None:
        if os.path.splitext(cfg.video)[1] not in (".mp4", ".png"):
            raise InputError(f"--video {cfg.video!r}: must end in .mp4 or .png")
        bad = [i for i in cfg.video_episodes if not 0 <= i < cfg.episodes]
        if bad:
            raise InputError(f"--video-episodes {bad}: must be within [0, {cfg.episodes - 1}]")
    calib_dir = parse_calib_dir(cfg.calib_dir)
    # The records name the directory as given; the default reads the shipped files from any working directory.
    calibration = CellCalibration.read(calib_path(calib_dir), cls.calib_files, cell.hardware())
    checkpoints = tuple(model_file(p) for p in cls.checkpoints) + cls.extra_checkpoints(cfg.socket, options)
    missing = [p for p in checkpoints if not os.path.isfile(p)]
    if missing:
        raise InputError(f"--policy {cfg.policy} --socket {cfg.socket} needs {missing[0]}, which does not exist "
                         "(the force network is made by `vfi collect force` + `vfi train force`)")
    truth = truth_labelled_checkpoints(checkpoints)
    if truth and not cfg.allow_truth_labels:
        raise InputError(f"--policy {cfg.policy} --socket {cfg.socket} loads {truth[0]}, a force network trained on the "
                         "simulator's truth labels (the ablation: no cell has them); give --allow-truth-labels to run it")
    config = normalise(dict(
        policy=cfg.policy, socket=cfg.socket, campaign_seed=cfg.seed, perturb=sorted(cfg.perturb), cell=cell.to_dict(),
        force_limit=cfg.force_limit, calib_dir=calib_dir, calibration=calibration.files,
        checkpoints=checkpoint_hashes(checkpoints), policy_options=dataclasses.asdict(options), code_version=code_version()))
    if truth:
        # Only when used: the resume key of every other run stays as it was.
        config["truth_labelled"] = [os.path.basename(p) for p in truth]
    return Prepared(cls, cell, calibration, config, split, options)


def truth_labelled_checkpoints(paths) -> list[str]:
    """Those of ``paths`` that are force networks trained on truth labels."""
    if not any(p.endswith(".pt") for p in paths):
        return []
    from vfi.force.network import truth_labelled

    return [p for p in paths if p.endswith(".pt") and truth_labelled(p)]


def episode_context(env, arm, policy, calibration: CellCalibration | None = None,
                    force_limit: float = DEFAULT_FORCE_LIMIT):
    """What a policy is handed for one episode: the narrow arm, the nominal
    cell, the board drawing, the calibration read by the runner (None: the
    data-sheet values); the true target pose for a policy that declares
    ``uses_truth`` (the oracle)."""
    from policies import EpisodeContext
    from tasks.builders import port_poses_in_panel

    return EpisodeContext(arm=arm, spec=env.connector, cell=env.cell.nominal(), X_panel_s_cad=port_poses_in_panel(env.layout),
                          port_types=list(env.layout.types),
                          calibration=CellCalibration.nominal() if calibration is None else calibration, force_limit=force_limit,
                          oracle_X_Ws=env.target_socket_pose if getattr(policy, "uses_truth", False) else None)


def episode_start(env, arm, episode: int, calibration: CellCalibration, force_limit: float, uses_truth: bool):
    """The first message of an episode to the policy's process: what
    :func:`episode_context` hands an in-process policy, as plain data; the
    true target pose only for a class that declares ``uses_truth``."""
    from tasks.builders import port_poses_in_panel
    from vfi.eval.cell import arm_state
    from vfi.protocol import EpisodeStart

    return EpisodeStart(episode=episode, socket=env.connector.name, connector=spec_data(env.connector),
                        cell=dataclasses.asdict(env.cell.nominal()),
                        X_panel_s_cad=port_poses_in_panel(env.layout), port_types=list(env.layout.types),
                        calibration=calibration, force_limit=force_limit, dt=arm.dt, state=arm_state(arm),
                        oracle_X_Ws=env.target_socket_pose if uses_truth else None)


def score_episode(env, outcome) -> dict:
    """Truth-side scoring (eq. 8 against the nearest true port of the type).
    ``success`` is the seat alone; ``force_limit_tripped`` says whether the
    force limit stopped the policy's motion, seated or not (a plug can be
    seated when the limit stops the press that pushed it in: its ``failure``
    is then None, the trip is said here)."""
    spec = env.connector
    socks = [X for t, X in zip(env.layout.types, env.socket_poses()) if t == spec.name]
    eps_pos = eps_ori = None
    if outcome.X_Ws_est is not None:
        errs = [pose_error(outcome.X_Ws_est, X) for X in socks]
        eps_pos, eps_ori = min(errs, key=lambda e: e[0])
    success, depth = env.seated()
    failure = outcome.failure
    if not success and failure is None:
        failure = "not_seated"
    if success:
        failure = None
    t_total = outcome.t_detect_s + outcome.t_insert_s
    return _approach_score(env, outcome) | _force_score(env, outcome) | dict(
        success=success,
        eps_pos_mm=None if eps_pos is None else eps_pos * 1e3,
        eps_ori_deg=None if eps_ori is None else math.degrees(eps_ori),
        t_detect_s=outcome.t_detect_s, t_insert_s=outcome.t_insert_s, t_total_s=t_total,
        attempts=outcome.attempts, peak_force_n=outcome.peak_force_n, failure=failure,
        force_limit_tripped=outcome.failure == "force_limit", seat_depth_mm=depth * 1e3,
        plug_in_target_mm=[float(v) * 1e3 for v in (inv(env.target_socket_pose) @ env.plug_pose())[:3, 3]],
    )


POLICY_RECORD_OMITS = ("approach_X_WT", "force_steps", "stage_s")
"""What of a policy's own account the record leaves out: tool poses the
truth-side scores turn into residuals, the force steps they carry, and the
perception stages' wall-clock times (``t_detect_s`` is their sum; a record
differs between identical runs in its WALL_CLOCK_FIELDS only)."""


def policy_record(outcome) -> dict:
    """The policy's own account of its episode (``PolicyOutcome.extra``):
    what each stage measured, accepted or rejected, and why."""
    return {k: v for k, v in (outcome.extra or {}).items() if k not in POLICY_RECORD_OMITS}


def _force_score(env, outcome) -> dict:
    """Where each force-stage press put the plug against the target opening
    (x, y in mm, yaw about the socket axis in deg), from the tool pose the
    policy pressed at and the true grasp: what the policy never sees."""
    steps = (outcome.extra or {}).get("force_steps")
    if not steps:
        return {}
    X_TP = inv(env.X_HP_nominal) @ env.X_HP_true
    out = []
    for st in steps:
        X = inv(env.target_socket_pose) @ np.asarray(st["X_WT"]) @ X_TP
        out.append([float(X[0, 3] * 1e3), float(X[1, 3] * 1e3), float(np.degrees(np.arctan2(X[1, 0], X[0, 0])))])
    # The policy's own account of each step (offset pressed at, depth, wrench, correction) beside the truth's.
    return dict(force_residuals=out, force_steps=[{k: v for k, v in st.items() if k != "X_WT"} for st in steps])


def _approach_score(env, outcome) -> dict:
    """Where the plug hung when the approach step (the two-camera paper) handed over:
    its tip against the target opening, in the socket's x, y, and whether
    that is inside the chamfer + clearance capture range."""
    X_WT = (outcome.extra or {}).get("approach_X_WT")
    if X_WT is None:
        return {}
    X_TP = inv(env.X_HP_nominal) @ env.X_HP_true
    r = (inv(env.target_socket_pose) @ np.asarray(X_WT) @ X_TP)[:2, 3]
    cap = env.connector.capture_range
    return dict(approach_residual_mm=[float(v) * 1e3 for v in r],
                approach_captured=bool(abs(r[0]) < cap[0] and abs(r[1]) < cap[1]))


def run_episode(env, job: EpisodeJob, video: str | None = None) -> tuple[dict, list | None]:
    """The episode ``job`` on ``env`` (built for its socket type and cell):
    reset to its seed, the run of a fresh policy of its class in this
    process's policy host (:mod:`vfi.eval.cell`), the truth-side score. The
    record depends on ``job`` only, never on what the env or the host ran
    before (a campaign's workers rely on it). Returns (record without
    ``config``, the frames of the camera named by ``video`` if given)."""
    import torch

    from policies.base import PolicyOutcome
    from tasks.interface import CellArm, on_arm_step
    from vfi.eval.cell import policy_host

    # One torch thread wherever an episode runs: the thread count changes the
    # detector's float sums and, through RANSAC, a pose estimate.
    torch.set_num_threads(1)
    host = policy_host()
    t_wall = time.time()
    env.reset(seed=job.seed)
    arm = CellArm(env)
    frames = _attach_video(env, arm, on_arm_step, video) if video else None

    def start(truth: bool):
        return episode_start(env, arm, job.episode, job.calibration, job.force_limit, truth)

    done, uses_truth = host.run(job.policy, dict(job.policy_options), arm, start)
    outcome = PolicyOutcome(**{f.name: getattr(done, f.name) for f in dataclasses.fields(done)})
    rec = dict(episode=job.episode, seed=job.seed, seed_split=job.seed_split, uses_truth=uses_truth,
               ports=list(env.layout.types), panel_offset=env.panel_offset, grasp_error=env.grasp_error,
               **score_episode(env, outcome), policy_record=policy_record(outcome))
    rec["wall_s"] = time.time() - t_wall
    return rec, frames


def run_trial(cfg: TrialConfig, progress: bool = True) -> dict:
    """Run (or resume) a campaign; returns the summary of its results file."""
    from tqdm import tqdm

    from tasks import make_env
    from vfi.eval.cell import policy_host

    p = prepare(cfg)
    with ResultsWriter(cfg.out, p.config) as out:
        todo = [i for i in range(cfg.episodes) if i not in out.done]
        if todo:
            # Started first: its interpreter and imports overlap the env's build.
            policy_host()
        env = make_env(cfg.socket, p.cell) if todo else None
        for i in tqdm(todo, desc=f"{cfg.policy}/{cfg.socket}", disable=not progress):
            video = cfg.video_camera if cfg.video and i in cfg.video_episodes else None
            rec, frames = run_episode(env, episode_job(cfg, p, i), video)
            out.append(rec)
            if frames is not None:
                _write_video(video_path(cfg.video, i, len(cfg.video_episodes)), frames)
        if env is not None:
            env.close()
    return summarize(read_records(cfg.out))


def run_trial_cmd(cfg: TrialConfig) -> dict:
    summary = run_trial(cfg)
    print(summary_table(summary))
    return dict(command="trial", out=cfg.out, summary=summary)


def video_path(path: str, episode: int, n_recorded: int) -> str:
    """The file for one recorded episode (index appended when several)."""
    if n_recorded <= 1:
        return path
    stem, ext = os.path.splitext(path)
    return f"{stem}_ep{episode}{ext}"


VIDEO_EVERY = 3
"""Control steps per filmed frame."""


def _attach_video(env, arm, on_arm_step, camera: str, every: int = VIDEO_EVERY) -> list:
    frames: list = []
    cam = env.scene.human_render_cameras[camera].camera._render_cameras[0]

    def grab(steps: int):
        if steps % every == 0:
            env.scene.update_render()
            cam.take_picture()
            frames.append((np.clip(cam.get_picture("Color")[..., :3], 0, 1) * 255).astype(np.uint8))

    on_arm_step(arm, grab)
    return frames


def _write_video(path: str, frames: list) -> None:
    import cv2

    if not frames:
        return
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    if path.endswith(".png"):
        pick = [frames[int(k)] for k in np.linspace(0, len(frames) - 1, 6)]
        cv2.imwrite(path, cv2.cvtColor(np.concatenate([f[::2, ::2] for f in pick], axis=1), cv2.COLOR_RGB2BGR))
        return
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 50 // 3, (w, h))
    for fr in frames:
        vw.write(cv2.cvtColor(fr, cv2.COLOR_RGB2BGR))
    vw.release()


def group_key(config: dict) -> str:
    """``policy/socket``, with the condition's perturbations in brackets when
    the cell is not the default one: the key of a summary row."""
    pert = " ".join(config.get("perturb", []))
    return f"{config['policy']}/{config['socket']}" + (f" [{pert}]" if pert else "")


def _shown(value) -> str:
    """A configuration value in a row label: a scalar as it is, None or an
    empty container as 'none', any other container by its hash."""
    if value is None or value in ({}, []):
        return "none"
    if isinstance(value, dict | list):
        return "#" + hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:7]
    return str(value)


def variants(records: list[dict]) -> list[str]:
    """For each record, what tells its run apart from the other runs of its
    ``group_key`` (policy, socket type, condition) among ``records``: '' where
    that key has one run (one :func:`~vfi.results.run_identity`), else
    ``{FIELD=VALUE, ...}`` over the configuration fields those runs differ in
    (calibration, force limit, code version, checkpoints, ...). Records of
    different runs so never share a summary row, nor a side of a paired comparison."""
    runs: dict[str, dict[str, dict]] = {}
    for r in records:
        runs.setdefault(group_key(r["config"]), {})[run_identity(r["config"])] = r["config"]
    differ = {}
    for key, by_run in runs.items():
        cfgs = list(by_run.values())
        fields = sorted({k for c in cfgs for k in c if k not in RUN_IDENTITY_IGNORES})
        differ[key] = [k for k in fields if len({json.dumps(c.get(k), sort_keys=True) for c in cfgs}) > 1]
    out = []
    for r in records:
        fields = differ[group_key(r["config"])]
        out.append("{" + ", ".join(f"{k}={_shown(r['config'].get(k))}" for k in fields) + "}" if fields else "")
    return out


def row_labels(records: list[dict]) -> list[str]:
    """The summary row of each record: its ``group_key`` and its :func:`variants` label."""
    return [f"{group_key(r['config'])} {v}".rstrip() for r, v in zip(records, variants(records))]


def summarize(records: list[dict]) -> dict:
    """Per row (:func:`row_labels`: policy, socket, condition and, where runs
    of those differ, what tells them apart): success with 95% Wilson interval,
    t_insert mean and 95th percentile, peak force, mean eps_pos / eps_ori,
    T_detect and T_total (eq. 9), failure reasons, episodes the force limit stopped."""
    groups: dict[str, list[dict]] = {}
    for r, key in zip(records, row_labels(records)):
        groups.setdefault(key, []).append(r)
    out = {}
    for key, rs in sorted(groups.items()):
        k, n = sum(r["success"] for r in rs), len(rs)
        lo, hi = wilson_interval(k, n)
        ti = np.array([r["t_insert_s"] for r in rs])
        pf = np.array([r["peak_force_n"] for r in rs])
        eps = [r["eps_pos_mm"] for r in rs if r["eps_pos_mm"] is not None]
        eo = [r["eps_ori_deg"] for r in rs if r.get("eps_ori_deg") is not None]
        td = [r["t_detect_s"] for r in rs if "t_detect_s" in r]
        tt = [r["t_total_s"] for r in rs if "t_total_s" in r]
        fails: dict[str, int] = {}
        for r in rs:
            if r["failure"]:
                fails[r["failure"]] = fails.get(r["failure"], 0) + 1
        out[key] = dict(
            n=n, success=k, rate=k / n, ci95=[round(lo, 4), round(hi, 4)],
            t_insert_mean_s=round(float(ti.mean()), 3), t_insert_p95_s=round(float(np.percentile(ti, 95)), 3),
            peak_force_mean_n=round(float(pf.mean()), 2), peak_force_p95_n=round(float(np.percentile(pf, 95)), 2),
            eps_pos_mean_mm=round(float(np.mean(eps)), 3) if eps else None,
            eps_ori_mean_deg=round(float(np.mean(eo)), 3) if eo else None,
            t_detect_mean_s=round(float(np.mean(td)), 4) if td else None,
            t_total_mean_s=round(float(np.mean(tt)), 3) if tt else None,
            t_total_p95_s=round(float(np.percentile(tt, 95)), 3) if tt else None,
            attempts_mean=round(float(np.mean([r.get("attempts", 1) for r in rs])), 2),
            attempts_p95=round(float(np.percentile([r.get("attempts", 1) for r in rs], 95)), 2),
            wall_s_mean=round(float(np.mean([r["wall_s"] for r in rs])), 2), failures=fails,
            force_limit_tripped=sum(bool(r.get("force_limit_tripped")) for r in rs),
        )
        cap = [r["approach_captured"] for r in rs if "approach_captured" in r]
        if cap:
            lo, hi = wilson_interval(sum(cap), len(cap))
            res = np.abs([r["approach_residual_mm"] for r in rs if "approach_residual_mm" in r])
            out[key].update(approach_captured=int(sum(cap)), approach_n=len(cap),
                                        approach_ci95=[round(lo, 4), round(hi, 4)],
                                        approach_residual_p95_mm=[round(float(v), 3) for v in np.percentile(res, 95, axis=0)])
    return out


def summary_table(summary: dict) -> str:
    """Markdown table of :func:`summarize`."""
    lines = ["| policy/socket | n | success | 95% CI | T_total mean / p95 (s) | attempts mean / p95 | peak force mean / p95 (N) "
             "| failures |", "|---|---|---|---|---|---|---|---|"]
    for key, s in summary.items():
        lines.append(f"| {key} | {s['n']} | {s['success']} ({100 * s['rate']:.1f}%) | "
                     f"{100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f}% | {s['t_total_mean_s']} / {s['t_total_p95_s']} | "
                     f"{s['attempts_mean']} / {s['attempts_p95']} | "
                     f"{s['peak_force_mean_n']} / {s['peak_force_p95_n']} | "
                     f"{', '.join(f'{k}: {v}' for k, v in s['failures'].items()) or '-'} |")
    return "\n".join(lines)
