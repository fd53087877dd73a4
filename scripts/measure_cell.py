"""Measure the cell's contact physics with truth-scripted insertions.

    python scripts/measure_cell.py --episodes 100 --out out/cell.jsonl

Aligned insertion (default grasp error) per type, and a lateral offset of
chamfer + clearance + 1 mm (must never seat). Prints one JSON summary line.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import tyro
from tqdm import tqdm

import tasks  # noqa: F401
from tasks import make_env
from tasks.scripted import scripted_insert
from vfi.connectors import CONNECTORS


@dataclass
class Args:
    episodes: int = 100
    """Aligned episodes per type."""
    blocked_episodes: int = 20
    """Offset episodes per type and direction (+x, +y)."""
    seed: int = 0
    """First episode seed."""
    out: str = "out/cell.jsonl"
    """Per-episode records (JSON lines)."""


def main(a: Args) -> None:
    from vfi.results import ResultsWriter

    summary = {}
    config = dict(script="measure_cell", episodes=a.episodes, blocked_episodes=a.blocked_episodes, seed=a.seed)
    with ResultsWriter(a.out, config, key="key") as f:
        if f.done:
            raise SystemExit(f"{a.out} already holds {len(f.done)} records of this run; use another --out")
        for name, spec in CONNECTORS.items():
            env = make_env(name)
            ok = blocked_seated = 0
            t0 = time.time()
            for i in tqdm(range(a.episodes), desc=f"{name} aligned"):
                env.reset(seed=a.seed + i)
                r = scripted_insert(env.unwrapped)
                ok += r.success
                f.append(dict(key=f"{name}/aligned/{i}", type=name, case="aligned", seed=a.seed + i, success=r.success,
                              seat_depth_mm=r.seat_depth * 1e3, peak_force_n=r.peak_force, reason=r.reason))
            wall = (time.time() - t0) / max(a.episodes, 1)
            cx, cy = spec.capture_range
            n_blocked = 0
            for axis, off in (("x", (cx + 1e-3, 0.0)), ("y", (0.0, cy + 1e-3))):
                for i in tqdm(range(a.blocked_episodes), desc=f"{name} offset {axis}"):
                    env.reset(seed=a.seed + 10_000 + i)
                    r = scripted_insert(env.unwrapped, off)
                    blocked_seated += r.success
                    n_blocked += 1
                    f.append(dict(key=f"{name}/offset_{axis}/{i}", type=name, case=f"offset_{axis}",
                                  seed=a.seed + 10_000 + i, offset_mm=[v * 1e3 for v in off], success=r.success,
                                  seat_depth_mm=r.seat_depth * 1e3, peak_force_n=r.peak_force, reason=r.reason))
            env.close()
            summary[name] = dict(aligned_seated=ok, aligned_n=a.episodes, offset_seated=blocked_seated,
                                 offset_n=n_blocked, wall_s_per_episode=round(wall, 2))
    print(json.dumps(summary))


if __name__ == "__main__":
    main(tyro.cli(Args))
