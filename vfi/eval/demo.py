"""`vfi demo`: the mission on shipped checkpoints and calibration, no training.

A short paired campaign of `vision-only`, `vision-approach` and
`vision-force` on two socket types, in the default cell and in one condition
vision alone cannot fix, on a process pool; its report (HTML and markdown);
the cell's three camera views; and the first vision-force episode of the
condition filmed from the camera beside the target socket (MP4, and a PNG
strip captioning each press: stalled or in, its depth, the probe that read
it and the correction).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from vfi.errors import InputError
from vfi.seeds import TEST

POLICIES = ("vision-only", "vision-approach", "vision-force")


@dataclass
class Demo:
    """vision-only against vision-approach against vision-force, paired, on
    shipped files; the report, the camera views and a filmed insertion."""

    sockets: list[str] = field(default_factory=lambda: ["hdmi", "usb-a"])
    """Connector types compared (each needs its shipped force network)."""
    condition: str = "grasp_pos_err=0.0015 grasp_rot_err_deg=2"
    """The condition beside the default cell, as space-separated KEY=VALUE: by
    default the plug held up to 1.5 mm / 2 deg off its nominal grasp, where
    vision-only seats a few in ten and the force stage has to act (the filmed
    episode runs in it). ``grasp_slip=0.0005``, a slip at first contact that
    no camera sees, is another."""
    episodes: int = 4
    """Episodes per policy, socket type and condition."""
    workers: int = 2
    """Episodes run at once (local processes)."""
    seed: int = TEST.start
    """First episode seed (test seeds: vfi.seeds)."""
    out: str = "out/demo"
    """Output directory (a re-run resumes the campaign)."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE applied everywhere (see vfi.config.CellConfig)."""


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


def write_views(socket: str, cell, seed: int, path: str) -> dict:
    """The wrist RGB, its depth and the two fixed cameras, the plug hovering
    over the panel's nominal centre (no truth used)."""
    import cv2

    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear, pre_insertion_pose

    env = make_env(socket, cell)
    env.reset(seed=seed)
    arm = CellArm(env)
    X_nom = np.eye(4)
    X_nom[:3, 3] = np.asarray(env.cell.panel_xyz)
    X_nom[:3, :3] = arm.tool_pose()[:3, :3]
    move_linear(arm, pre_insertion_pose(X_nom, 0.2))
    frames = env.render_cameras(("wrist", "mono1_full", "mono2_full"))
    frames = dict(wrist=frames["wrist"], mono1=frames["mono1_full"], mono2=frames["mono2_full"])
    d = frames["wrist"].depth
    dvis = cv2.applyColorMap(np.clip((d - 0.15) / 0.35 * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    dvis[d == 0] = 0
    frames = dict(frames, depth=cv2.cvtColor(dvis, cv2.COLOR_BGR2RGB))
    cv2.imwrite(path, cv2.cvtColor(_montage(frames), cv2.COLOR_RGB2BGR))
    env.close()
    return dict(path=path, depth_valid_fraction=round(float((d > 0).mean()), 3))


def press_marks(rec: dict, dt: float) -> list[tuple[int, str]]:
    """(frame index, caption) of each press of a force policy's record: when
    it went in or stalled, how deep, which probe read it, the correction."""
    from vfi.eval.trial import VIDEO_EVERY

    marks = []
    for k, st in enumerate(rec.get("force_steps") or [], start=1):
        frame = max(0, int(round(st.get("t_contact_s", 0.0) / dt)) // VIDEO_EVERY - 1)
        if st["seated"]:
            text = f"press {k}: in"
        else:
            text = f"press {k}: stall {st['depth_mm']:.2f} mm"
            if st.get("correction"):
                c = st["correction"]
                text += f" | {st.get('probe', 'straight')}: {c[0]:+.2f} {c[1]:+.2f} mm {c[2]:+.2f} deg"
        marks.append((frame, text))
    return marks


def write_strip(path: str, frames: list, marks: list[tuple[int, str]]) -> None:
    """A PNG strip: the first frame, one per mark (captioned), the last."""
    import cv2

    picks = [(0, "start")] + [(min(i, len(frames) - 1), t) for i, t in marks] + [(len(frames) - 1, "end")]
    tiles = []
    for i, text in picks:
        tile = np.ascontiguousarray(frames[i][::2, ::2])
        # One line per part of the caption: a tile is too narrow for the whole.
        for k, line in enumerate(text.split(" | ")):
            cv2.putText(tile, line, (6, 18 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    cv2.imwrite(path, cv2.cvtColor(np.concatenate(tiles, axis=1), cv2.COLOR_RGB2BGR))


def film_episode(socket: str, perturb: list[str], seed: int, out: str) -> dict:
    """One vision-force episode filmed from the insertion camera: MP4, PNG
    strip marking each press and correction, and its record (in ``out``)."""
    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.eval.trial import TrialConfig, _write_video, episode_job, prepare, run_episode
    from vfi.results import write_records

    cfg = TrialConfig(policy="vision-force", socket=socket, episodes=1, seed=seed, perturb=perturb,
                      out=os.path.join(out, "filmed_episode.jsonl"))
    p = prepare(cfg)
    env = make_env(socket, p.cell)
    rec, frames = run_episode(env, episode_job(cfg, p, 0), video="insertion")
    env.close()
    mp4, png = os.path.join(out, "insertion.mp4"), os.path.join(out, "insertion_strip.png")
    _write_video(mp4, frames)
    write_strip(png, frames, press_marks(rec, CellArm.dt))
    write_records(os.path.join(out, "filmed_episode.jsonl"), [dict(rec, config=p.config)])
    return dict(video=mp4, strip=png, seated=bool(rec["success"]), seed=seed, socket=socket, perturb=perturb)


def run_demo(a: Demo) -> dict:
    from vfi.config import parse_perturb
    from vfi.eval.campaign import Campaign, check, run_campaign
    from vfi.eval.report import write_report
    from vfi.eval.trial import summary_table

    t0 = time.time()
    c = Campaign(policies=list(POLICIES), sockets=a.sockets, episodes=a.episodes, seed=a.seed, perturb=a.perturb,
                 condition=["default", a.condition], workers=a.workers, out=os.path.join(a.out, "campaign"))
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        raise InputError(f"--out {a.out!r} is a file; give a directory")
    n = len(POLICIES) * len(a.sockets) * 2 * a.episodes
    print(f"vfi demo: {n} paired episodes ({', '.join(POLICIES)} on {', '.join(a.sockets)}; default cell and "
          f"{a.condition}) with {a.workers} workers, then the report and a filmed vision-force episode, into {a.out}",
          flush=True)
    check(c)  # every option and file checked before anything is built or written
    os.makedirs(a.out, exist_ok=True)
    views = write_views(a.sockets[0], parse_perturb(a.perturb), a.seed, os.path.join(a.out, "views.png"))
    res = run_campaign(c)
    rep = write_report([c.out], os.path.join(a.out, "report"))
    film = film_episode(a.sockets[0], a.perturb + a.condition.split(), a.seed, a.out)
    print(summary_table(res["summary"]))
    return dict(command="demo", out=a.out, report=rep["html"], views=views["path"], video=film["video"],
                strip=film["strip"], filmed_seated=film["seated"], wall_s=round(time.time() - t0, 1),
                success={k: f"{v['success']}/{v['n']}" for k, v in res["summary"].items()},
                paired=[q for q in res["paired"] if q["b"] == "vision-force" or q["a"] == "vision-force"])
