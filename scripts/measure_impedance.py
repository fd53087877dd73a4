"""Impedance controller figures: TCP stiffness per axis and tracking of a 5 cm move.

    python scripts/measure_impedance.py --seeds 5
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import tyro

import tasks  # noqa: F401
from tasks import make_env
from tasks.scripted import measure_stiffness, measure_tracking


@dataclass
class Args:
    seeds: int = 5
    """Episodes (different panel/clutter; same robot) to measure on."""
    stiffness: float = 2000.0
    """Set translational stiffness (N/m)."""


def main(a: Args) -> None:
    env = make_env("hdmi")
    ks, tr = [], []
    for s in range(a.seeds):
        env.reset(seed=s)
        ks.append(measure_stiffness(env.unwrapped, a.stiffness))
        env.reset(seed=s)
        tr.append(measure_tracking(env.unwrapped))
    ks = np.array(ks)
    print(json.dumps(dict(
        set_n_per_m=a.stiffness, measured_mean_n_per_m=[round(v, 1) for v in ks.mean(0)],
        worst_rel_err_pct=round(float(np.max(np.abs(ks / a.stiffness - 1))) * 100, 2),
        tracking_5cm_at_0p1mps={k: round(float(np.mean([t[k] for t in tr])), 4) for k in tr[0]})))


if __name__ == "__main__":
    main(tyro.cli(Args))
