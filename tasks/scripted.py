"""Truth-scripted insertion: the physics check of the cell (tests and
``scripts/measure_cell.py``). Reads the true socket pose, so it lives in
``tasks/`` and is never a policy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasks.interface import CellArm
from tasks.panel_insert import PanelInsertEnv
from vfi.control.motion import INSERT_STIFFNESS, ForceWatch, insert_compliant, move_linear, pre_insertion_pose, tare
from vfi.geometry import make_pose, rot_z
from vfi.paths import DEFAULT_FORCE_LIMIT


@dataclass
class ScriptedResult:
    success: bool
    seat_depth: float
    peak_force: float
    reason: str | None


def scripted_insert(env: PanelInsertEnv, offset_xy=(0.0, 0.0), force_limit: float = DEFAULT_FORCE_LIMIT,
                    speed: float = 0.01, start_dz: float = 0.01, yaw: float = 0.0,
                    stiffness=INSERT_STIFFNESS) -> ScriptedResult:
    """Insert at the true target socket pose shifted by ``offset_xy`` (m, in
    the socket frame) and turned by ``yaw`` (rad) about the socket axis, with
    the insertion's ``stiffness`` (socket frame)."""
    arm = CellArm(env)
    X_Ws = env.target_socket_pose @ make_pose(rot_z(yaw), np.array([offset_xy[0], offset_xy[1], 0.0]))
    r = move_linear(arm, pre_insertion_pose(X_Ws, start_dz))
    if not r.ok:
        return ScriptedResult(False, env.seated()[1], 0.0, r.reason)
    watch = ForceWatch(tare(arm), force_limit)
    r = insert_compliant(arm, X_Ws, start_dz, env.connector.insertion_depth, speed, watch, stiffness=stiffness)
    ok, depth = env.seated()
    return ScriptedResult(ok, depth, watch.peak, r.reason)


def measure_stiffness(env: PanelInsertEnv, K: float = 2000.0, F: float = 10.0, settle_steps: int = 60) -> np.ndarray:
    """TCP stiffness per world axis: F over the static displacement under a
    known external force at the tool point (a test rig, like hanging a weight)."""
    arm = CellArm(env)
    arm.set_stiffness([K, K, K, 60, 60, 60])
    X0 = arm.tool_pose()
    for _ in range(20):
        arm.step(X0)
    out = []
    for axis in range(3):
        f = np.zeros(3)
        f[axis] = F
        env.apply_disturbance(f, arm.tool_pose()[:3, 3])
        for _ in range(settle_steps):
            arm.step(X0)
        d = arm.tool_pose()[axis, 3] - X0[axis, 3]
        env.apply_disturbance(None)
        for _ in range(40):
            arm.step(X0)
        out.append(F / d)
    return np.array(out)


def measure_tracking(env: PanelInsertEnv, distance: float = 0.05, speed: float = 0.1) -> dict:
    """Track a straight 5 cm move: largest deviation from the commanded
    waypoint during the move, error at its end and after settling."""
    from vfi.control.motion import interpolate_poses

    arm = CellArm(env)
    X0 = arm.tool_pose()
    X1 = X0 @ make_pose(p=np.array([distance, 0.0, 0.0]))
    n = int(np.ceil(distance / speed / arm.dt))
    dev = []
    for X in interpolate_poses(X0, X1, n):
        arm.step(X)
        dev.append(float(np.linalg.norm(arm.tool_pose()[:3, 3] - X[:3, 3])))
    end = float(np.linalg.norm(arm.tool_pose()[:3, 3] - X1[:3, 3]))
    k = 0
    while np.linalg.norm(arm.tool_pose()[:3, 3] - X1[:3, 3]) > 1e-5 and k < 200:
        arm.step(X1)
        k += 1
    return dict(max_dev_mm=max(dev) * 1e3, end_err_mm=end * 1e3, settle_to_10um_s=k * arm.dt,
                final_err_mm=float(np.linalg.norm(arm.tool_pose()[:3, 3] - X1[:3, 3])) * 1e3)


def measure_press(env: PanelInsertEnv, k: float = 1000.0, force: float = 10.0) -> dict:
    """Command a ``force`` newton press of the plug on a solid patch of the
    panel face (impedance target ``force / k`` below the resting tool, set
    twice so the grasp compliance is taken up), read the tared F/T sensor,
    then slide 8 mm while pressing and read the tangential (friction) force."""
    arm = CellArm(env)
    i = env.target_index
    cx = env.layout.centres_mm[i][0] + env.connector.cell_mm[0] / 2 + 2.0
    X_Wface = env._X_W_panel @ make_pose(p=np.array([cx * 1e-3, 0.0, 0.0]))
    n = X_Wface[:3, 2]
    move_linear(arm, pre_insertion_pose(X_Wface, 0.004))
    t0 = tare(arm, 10)
    arm.set_stiffness([3000, 3000, k, 60, 60, 60], X_Wface[:3, :3])
    X_press = pre_insertion_pose(X_Wface, -force / k)
    for _ in range(3):
        for _ in range(50):
            arm.step(X_press)
        X_press = arm.tool_pose().copy()
        X_press[:3, :3] = X_Wface[:3, :3]
        X_press[:3, 3] -= n * force / k
    for _ in range(25):
        arm.step(X_press)
    readings = np.vstack([arm.step(X_press) for _ in range(10)])
    f_W = arm.tool_R_WF() @ (readings.mean(0)[:3] - t0[:3])
    commanded = k * (arm.tool_pose()[:3, 3] - X_press[:3, 3]) @ n
    tang = []
    for j in range(1, 40):
        r = arm.step(X_press @ make_pose(p=np.array([0.0, 0.0002 * j, 0.0])))
        if j > 20:
            tang.append(arm.tool_R_WF() @ (r.mean(0)[:3] - t0[:3]))
    ft = np.mean(tang, axis=0)
    return dict(commanded_n=float(commanded), read_normal_n=float(f_W @ n),
                slide_tangential_n=float(ft @ X_press[:3, 1]), slide_normal_n=float(ft @ n))
