"""The acceptance figures of vfi's sensor and impedance mode on stock
ManiSkill tasks (docs/maniskill.md), one JSON line each: the rigs of
tasks/maniskill_rigs.py, the residuals tests/test_maniskill.py bounds.

    python scripts/maniskill_figures.py
"""

import json

import numpy as np

import tasks.maniskill_rigs as rigs


def _r(v) -> list:
    return [round(float(x), 4) for x in v]


def main() -> None:
    for env_id in rigs.PARTS:
        r = rigs.payload_reading(env_id)
        e = r["reading"] - r["truth"]
        print(json.dumps(dict(figure="static payload, tared, tilted 0.4 rad", task=env_id, truth=_r(r["truth"]),
                              max_force_err_N=round(float(np.abs(e[:3]).max()), 4),
                              max_torque_err_Nm=round(float(np.abs(e[3:]).max()), 5))), flush=True)
        r = rigs.press_reading(env_id)
        e = r["reading"] - r["truth"]
        print(json.dumps(dict(figure="10 N press on the table", task=env_id, contact_N=_r(r["contact"][:3]),
                              weight_share_change_N=_r((r["truth"] - r["contact"])[:3]),
                              max_force_err_N=round(float(np.abs(e[:3]).max()), 4))), flush=True)
    k, K = rigs.impedance_stiffness()
    print(json.dumps(dict(figure="impedance stiffness, 10 N at the TCP", task="PickCube-v1", set_N_per_m=K,
                          measured_N_per_m=[round(float(v), 1) for v in k],
                          max_rel_err=round(float(np.abs(k / K - 1).max()), 4))))


if __name__ == "__main__":
    main()
