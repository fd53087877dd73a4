"""Truth-scripted insertion: the physics check of the cell (tests and
``scripts/measure_cell.py``). Reads the true socket pose, so it lives in
``tasks/`` and is never a policy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasks.interface import CellArm
from tasks.panel_insert import PanelInsertEnv
from vfi.control.motion import ForceWatch, insert_compliant, move_linear, pre_insertion_pose, tare
from vfi.geometry import make_pose


@dataclass
class ScriptedResult:
    success: bool
    seat_depth: float
    peak_force: float
    reason: str | None


def scripted_insert(env: PanelInsertEnv, offset_xy=(0.0, 0.0), force_limit: float = 40.0,
                    speed: float = 0.01, start_dz: float = 0.01) -> ScriptedResult:
    """Insert at the true target socket pose shifted by ``offset_xy`` (m, in
    the socket frame)."""
    arm = CellArm(env)
    X_Ws = env.target_socket_pose @ make_pose(p=np.array([offset_xy[0], offset_xy[1], 0.0]))
    r = move_linear(arm, pre_insertion_pose(X_Ws, start_dz))
    if not r.ok:
        return ScriptedResult(False, env.seated()[1], 0.0, r.reason)
    watch = ForceWatch(tare(arm), force_limit)
    r = insert_compliant(arm, X_Ws, start_dz, env.connector.insertion_depth, speed, watch)
    ok, depth = env.seated()
    return ScriptedResult(ok, depth, watch.peak, r.reason)
