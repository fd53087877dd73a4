"""Measure what the insertion's yaw stiffness does to a plug turned about the
socket axis, with truth-scripted insertions at the true position.

    python scripts/measure_yaw_compliance.py --sockets hdmi usb-c displayport \\
        --stiffness 40 0.5 0.1 --yaw-deg 0 1.5 -1.5 2.5 -2.5 --seeds 2

Prints one JSON line: for each type and yaw stiffness (N m/rad about the
socket axis, the rest of ``INSERT_STIFFNESS`` unchanged), how many of the
insertions seated, per yaw (docs/cell.md, "Yaw compliance").
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import tyro

from tasks import make_env
from tasks.scripted import scripted_insert
from vfi.control.motion import INSERT_STIFFNESS


@dataclass
class Args:
    sockets: list[str] = field(default_factory=lambda: ["hdmi", "usb-c", "displayport"])
    """Connector types."""
    stiffness: list[float] = field(default_factory=lambda: [40.0, 0.5, 0.1])
    """Yaw stiffnesses to compare (N m/rad); 40 is the tilt stiffness."""
    yaw_deg: list[float] = field(default_factory=lambda: [0.0, 1.5, -1.5, 2.5, -2.5])
    """Yaw of the plug about the socket axis at the start (deg)."""
    seeds: int = 2
    """Episodes per type, stiffness and yaw (development seeds from 5000)."""


def main(a: Args) -> None:
    out = {}
    for socket in a.sockets:
        env = make_env(socket)
        for k in a.stiffness:
            K = INSERT_STIFFNESS[:5] + (k,)
            row = {}
            for yaw in a.yaw_deg:
                seated = 0
                for seed in range(5000, 5000 + a.seeds):
                    env.reset(seed=seed)
                    seated += scripted_insert(env.unwrapped, yaw=np.radians(yaw), stiffness=K, start_dz=0.005).success
                row[f"{yaw:+.1f}"] = f"{seated}/{a.seeds}"
            out[f"{socket} k_yaw={k:g}"] = row
        env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main(tyro.cli(Args))
