"""`vfi demo`: the cell's views and a short paired comparison on shipped files."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from tasks import make_env
from vfi.config import parse_perturb
from vfi.connectors import CONNECTORS, get_spec
from vfi.eval.results import read_records
from vfi.eval.trial import TrialConfig, prepare, run_trial, summarize, summary_table
from vfi.seeds import TEST


@dataclass
class Demo:
    """The main job on shipped defaults: the cell's three camera views as a
    montage, then a few oracle and blind episodes per socket type with their
    results files, a summary table and a PNG strip of one episode."""

    socket: str = "hdmi"
    """Connector type of the camera montage."""
    episodes: int = 2
    """Episodes per policy and socket type."""
    seed: int = TEST.start
    """First episode seed (test seeds: vfi.seeds)."""
    out: str = "out/demo"
    """Output directory."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (see vfi.config.CellConfig)."""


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

    get_spec(a.socket)
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        raise ValueError(f"--out {a.out!r} is a file; give a directory")
    trials = [TrialConfig(policy=pol, socket=name, episodes=a.episodes, seed=a.seed, perturb=a.perturb,
                          out=os.path.join(a.out, f"{pol}_{name}.jsonl"),
                          video=os.path.join(a.out, "episode_strip.png") if (pol, name) == ("oracle", a.socket) else None)
              for name in CONNECTORS for pol in ("oracle", "blind")]
    for cfg in trials:
        prepare(cfg)  # every option checked before anything is built or written
    os.makedirs(a.out, exist_ok=True)
    u = make_env(a.socket, parse_perturb(a.perturb))
    u.reset(seed=a.seed)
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
    u.close()
    records = []
    for cfg in trials:
        run_trial(cfg)
        records += read_records(cfg.out)
    summary = summarize(records)
    table = summary_table(summary)
    with open(os.path.join(a.out, "summary.md"), "w") as f:
        f.write(table + "\n")
    print(table)
    return dict(command="demo", socket=a.socket, seed=a.seed, ports=list(u.layout.types), montage=path,
                render_s=round(t_render, 3), depth_valid_fraction=round(float((d > 0).mean()), 3),
                strip=os.path.join(a.out, "episode_strip.png"),
                success={k: f"{v['success']}/{v['n']}" for k, v in summary.items()})
