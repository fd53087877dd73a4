"""Trial runner, per-episode result records, resume, and summary statistics.

Results are JSON Lines: one object per episode, appended and flushed when the
episode ends, so an interrupted campaign loses nothing; re-running the same
command resumes after the last complete episode.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import time
from dataclasses import dataclass, field

import numpy as np

from vfi.config import CellConfig, parse_perturb
from vfi.connectors import get_spec
from vfi.geometry import inv, pose_error

RECORD_FIELDS = ("success", "eps_pos_mm", "eps_ori_deg", "t_detect_s", "t_insert_s", "t_total_s", "attempts",
                 "peak_force_n", "failure")
WALL_CLOCK_FIELDS = ("t_detect_s", "wall_s")
"""Fields measured in wall-clock time: they differ between identical runs."""


@dataclass
class TrialConfig:
    """One campaign: a policy on a socket type over seeded episodes."""

    policy: str = "oracle"
    """Policy name (see policies.POLICIES)."""
    socket: str = "hdmi"
    """Target connector type."""
    episodes: int = 10
    """Number of episodes."""
    seed: int = 0
    """Campaign seed; episode i uses seed + i, the same for every policy (paired trials)."""
    out: str = "out/trial.jsonl"
    """Results file (JSON lines, appended)."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (vfi.config.CellConfig fields)."""
    force_limit: float = 40.0
    """Wrench bound that stops a motion and fails the episode (N)."""
    calib_dir: str | None = None
    """Directory of calibration files handed to the policy."""
    video: str | None = None
    """Record chosen episodes (overview camera) to this path: an MP4, or a PNG
    strip of six frames if it ends in .png; with several episodes the episode
    index is appended to the name."""
    video_episodes: list[int] = field(default_factory=lambda: [0])
    """Episode indices to record with --video."""


def code_version() -> str:
    import vfi

    try:
        h = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                           cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        return f"{vfi.__version__}+{h.stdout.strip()}" if h.returncode == 0 else vfi.__version__
    except (OSError, subprocess.SubprocessError):
        return vfi.__version__


def campaign_config(cfg: TrialConfig, cell: CellConfig) -> dict:
    """Everything needed to re-run an episode, recorded in every line."""
    cfg_dict = dict(policy=cfg.policy, socket=cfg.socket, campaign_seed=cfg.seed, perturb=sorted(cfg.perturb),
                    cell=cell.to_dict(), force_limit=cfg.force_limit, calib_dir=cfg.calib_dir,
                    code_version=code_version())
    # Normalised through JSON so it compares equal to what a file holds.
    return json.loads(json.dumps(cfg_dict))


def read_results(path: str) -> list[dict]:
    """Complete records of a results file; a torn last line (a crash while
    writing) is dropped from the file so the episode is re-run."""
    if not os.path.exists(path):
        return []
    with open(path, "rb") as f:
        raw = f.read()
    keep = raw[: raw.rfind(b"\n") + 1] if not raw.endswith(b"\n") else raw
    if len(keep) != len(raw):
        with open(path, "r+b") as f:
            f.truncate(len(keep))
    out = []
    for n, line in enumerate(keep.decode().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise ValueError(f"{path}:{n}: not a JSON line; refusing to append to a corrupt results file") from None
        if not isinstance(rec, dict) or "episode" not in rec or "config" not in rec:
            raise ValueError(f"{path}:{n}: not a vfi result record")
        out.append(rec)
    return out


def check_resumable(path: str, config: dict) -> set[int]:
    """Episode indices already done; a clear error if the file was written by
    a different configuration (nothing in it is touched)."""
    done = set()
    for rec in read_results(path):
        if rec["config"] != config:
            diff = sorted(k for k in set(config) | set(rec["config"]) if config.get(k) != rec["config"].get(k))
            raise ValueError(f"{path} holds results of a different configuration (differs in: {', '.join(diff)}); "
                             "use another --out")
        done.add(int(rec["episode"]))
    return done


def score_episode(env, outcome) -> dict:
    """Truth-side scoring (eq. 8 against the nearest true port of the type)."""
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
    return _approach_score(env, outcome) | dict(
        success=success,
        eps_pos_mm=None if eps_pos is None else eps_pos * 1e3,
        eps_ori_deg=None if eps_ori is None else math.degrees(eps_ori),
        t_detect_s=outcome.t_detect_s, t_insert_s=outcome.t_insert_s, t_total_s=t_total,
        attempts=outcome.attempts, peak_force_n=outcome.peak_force_n, failure=failure,
        seat_depth_mm=depth * 1e3,
        plug_in_target_mm=[float(v) * 1e3 for v in (inv(env.target_socket_pose) @ env.plug_pose())[:3, 3]],
    )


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


def run_trial(cfg: TrialConfig, progress: bool = True) -> dict:
    """Run (or resume) a campaign; returns the summary."""
    import gymnasium as gym
    from tqdm import tqdm

    import tasks  # noqa: F401
    from policies import EpisodeContext, make_policy
    from tasks.builders import port_poses_in_panel
    from tasks.interface import CellArm

    policy = make_policy(cfg.policy)
    get_spec(cfg.socket)
    cell = parse_perturb(cfg.perturb)
    if cfg.episodes < 1:
        raise ValueError(f"--episodes {cfg.episodes}: must be at least 1")
    config = campaign_config(cfg, cell)
    done = check_resumable(cfg.out, config)
    os.makedirs(os.path.dirname(cfg.out) or ".", exist_ok=True)
    env = gym.make("VfiPanelInsert-v1", socket_type=cfg.socket, cell=cell, obs_mode="none", reward_mode="sparse")
    u = env.unwrapped
    todo = [i for i in range(cfg.episodes) if i not in done]
    with open(cfg.out, "a") as f:
        for i in tqdm(todo, desc=f"{cfg.policy}/{cfg.socket}", disable=not progress):
            t_wall = time.time()
            env.reset(seed=cfg.seed + i)
            arm = CellArm(u)
            frames = _attach_video(u, arm) if (cfg.video and i in cfg.video_episodes) else None
            ctx = EpisodeContext(
                arm=arm, spec=u.connector, cell=cell,
                X_panel_s_cad=port_poses_in_panel(u.layout),
                port_types=list(u.layout.types), calib_dir=cfg.calib_dir, force_limit=cfg.force_limit,
                oracle_X_Ws=u.target_socket_pose if getattr(policy, "uses_truth", False) else None,
            )
            outcome = policy.run(ctx)
            rec = dict(episode=i, seed=cfg.seed + i, config=config, uses_truth=bool(getattr(policy, "uses_truth", False)),
                       ports=list(u.layout.types), panel_offset=u.panel_offset, grasp_error=u.grasp_error,
                       **score_episode(u, outcome))
            rec["wall_s"] = time.time() - t_wall
            f.write(json.dumps(rec) + "\n")
            f.flush()
            os.fsync(f.fileno())
            if frames is not None:
                _write_video(video_path(cfg.video, i, len(cfg.video_episodes)), frames)
    env.close()
    return summarize(read_results(cfg.out))


def video_path(path: str, episode: int, n_recorded: int) -> str:
    """The file for one recorded episode (index appended when several)."""
    if n_recorded <= 1:
        return path
    stem, ext = os.path.splitext(path)
    return f"{stem}_ep{episode}{ext}"


def _attach_video(env, arm, every: int = 3) -> list:
    frames: list = []
    cam = env.scene.human_render_cameras["overview"].camera._render_cameras[0]

    def grab():
        if arm.steps % every == 0:
            env.scene.update_render()
            cam.take_picture()
            frames.append((np.clip(cam.get_picture("Color")[..., :3], 0, 1) * 255).astype(np.uint8))

    arm.on_step = grab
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


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def summarize(records: list[dict]) -> dict:
    """Per (policy, socket): success with 95% Wilson interval, t_insert mean
    and 95th percentile, peak force, mean eps_pos / eps_ori, T_detect and
    T_total (eq. 9), failure reasons."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["config"]["policy"], r["config"]["socket"]), []).append(r)
    out = {}
    for (pol, sock), rs in sorted(groups.items()):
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
        out[f"{pol}/{sock}"] = dict(
            n=n, success=k, rate=k / n, ci95=[round(lo, 4), round(hi, 4)],
            t_insert_mean_s=round(float(ti.mean()), 3), t_insert_p95_s=round(float(np.percentile(ti, 95)), 3),
            peak_force_mean_n=round(float(pf.mean()), 2), peak_force_p95_n=round(float(np.percentile(pf, 95)), 2),
            eps_pos_mean_mm=round(float(np.mean(eps)), 3) if eps else None,
            eps_ori_mean_deg=round(float(np.mean(eo)), 3) if eo else None,
            t_detect_mean_s=round(float(np.mean(td)), 4) if td else None,
            t_total_mean_s=round(float(np.mean(tt)), 3) if tt else None,
            wall_s_mean=round(float(np.mean([r["wall_s"] for r in rs])), 2), failures=fails,
        )
        cap = [r["approach_captured"] for r in rs if "approach_captured" in r]
        if cap:
            lo, hi = wilson_interval(sum(cap), len(cap))
            res = np.abs([r["approach_residual_mm"] for r in rs if "approach_residual_mm" in r])
            out[f"{pol}/{sock}"].update(approach_captured=int(sum(cap)), approach_n=len(cap),
                                        approach_ci95=[round(lo, 4), round(hi, 4)],
                                        approach_residual_p95_mm=[round(float(v), 3) for v in np.percentile(res, 95, axis=0)])
    return out


def summary_table(summary: dict) -> str:
    """Markdown table of :func:`summarize`."""
    lines = ["| policy/socket | n | success | 95% CI | t_insert mean / p95 (s) | peak force mean / p95 (N) | failures |",
             "|---|---|---|---|---|---|---|"]
    for key, s in summary.items():
        lines.append(f"| {key} | {s['n']} | {s['success']} ({100 * s['rate']:.1f}%) | "
                     f"{100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f}% | {s['t_insert_mean_s']} / {s['t_insert_p95_s']} | "
                     f"{s['peak_force_mean_n']} / {s['peak_force_p95_n']} | "
                     f"{', '.join(f'{k}: {v}' for k, v in s['failures'].items()) or '-'} |")
    return "\n".join(lines)
