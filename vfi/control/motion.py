"""Motion primitives shared by every policy.

They drive any :class:`Arm` (the cell's interface in ``tasks/``, or a test
double) through Cartesian impedance targets and watch the wrist F/T sensor. The
geometry helpers are pure functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vfi.geometry import R_to_quat_wxyz, make_pose, quat_wxyz_to_R


class Arm(Protocol):
    """What a primitive may do with the robot: no simulator truth."""

    dt: float
    """Control period (s)."""

    def step(self, X_WD: np.ndarray) -> np.ndarray:
        """Command the tool target for one control period; returns the F/T
        readings taken during it, (n, 6), raw, in the sensor frame."""

    def tool_pose(self) -> np.ndarray:
        """Tool pose from joint encoders and forward kinematics."""

    def tool_R_WF(self) -> np.ndarray:
        """Rotation of the F/T sensor frame in the world (kinematics)."""

    def set_stiffness(self, K, R_Wk=None) -> None:
        """Diagonal impedance stiffness (6) in frame k (default world)."""


@dataclass
class MotionResult:
    ok: bool
    reason: str | None
    """None, or why the motion stopped: 'force_limit', 'no_contact', ..."""
    t: float
    """Duration (simulated s)."""
    peak_force: float
    """Largest tared force magnitude seen (N)."""
    travel: float = 0.0
    """Distance moved along the commanded axis (m), for guarded moves."""
    attempts: int = 1
    """Presses of an insertion (re-seats after a stall count)."""


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)


def interpolate_poses(X0: np.ndarray, X1: np.ndarray, n: int) -> list[np.ndarray]:
    """Zhang et al. (IV-A): linear interpolation of position, slerp of rotation;
    ``n`` waypoints ending exactly at X1."""
    q0, q1 = R_to_quat_wxyz(X0[:3, :3]), R_to_quat_wxyz(X1[:3, :3])
    out = []
    for i in range(1, n + 1):
        s = i / n
        out.append(make_pose(quat_wxyz_to_R(slerp(q0, q1, s)), (1 - s) * X0[:3, 3] + s * X1[:3, 3]))
    return out


def pre_insertion_pose(X_Ws: np.ndarray, dz: float) -> np.ndarray:
    """Zhang et al. (III-C): (0, 0, dz) in the socket frame, plug axes = socket axes."""
    return X_Ws @ make_pose(p=np.array([0.0, 0.0, dz]))


def rectangular_search_path(X_center: np.ndarray, width: float, height: float, rows: int) -> list[np.ndarray]:
    """Zhang et al. (III-A): a boustrophedon over a width x height rectangle in the
    plane of X_center's x/y axes, visited when no socket is detected."""
    pts = []
    for r in range(rows):
        y = -height / 2 + height * r / max(rows - 1, 1)
        xs = (-width / 2, width / 2) if r % 2 == 0 else (width / 2, -width / 2)
        pts += [X_center @ make_pose(p=np.array([x, y, 0.0])) for x in xs]
    return pts


class ForceWatch:
    """Tared F/T force magnitude against a bound (protects the connector)."""

    def __init__(self, tare: np.ndarray, limit: float):
        self.tare = np.asarray(tare, float)
        self.limit = limit
        self.peak = 0.0

    def contact_force(self, readings: np.ndarray) -> np.ndarray:
        """Mean tared force over the control period (F frame)."""
        return np.mean(np.atleast_2d(readings), axis=0)[:3] - self.tare[:3]

    def update(self, readings: np.ndarray) -> float:
        f = float(np.linalg.norm(self.contact_force(readings)))
        self.peak = max(self.peak, f)
        return f


def step_through(arm: Arm, targets: list[np.ndarray]) -> list[np.ndarray]:
    """Step ``arm`` through ``targets``, one per control period, with nothing
    read between them; each period's F/T readings. An arm that takes a whole
    trajectory in one command (``step_many``: the policy's arm, whose every
    command is a round trip to the cell) gets it so; the periods are the same."""
    many = getattr(arm, "step_many", None)
    return many(targets) if many is not None else [arm.step(X) for X in targets]


def tare(arm: Arm, n_steps: int = 5) -> np.ndarray:
    """Average reading while holding still (gravity and bias removed by it)."""
    X = arm.tool_pose()
    return np.mean(np.vstack(step_through(arm, [X] * n_steps)), axis=0)


def pose_gap(X: np.ndarray, Y: np.ndarray) -> tuple[float, float]:
    """Distance (m) and rotation angle (rad) between two poses."""
    d = float(np.linalg.norm(X[:3, 3] - Y[:3, 3]))
    a = float(np.arccos(np.clip((np.trace(X[:3, :3].T @ Y[:3, :3]) - 1) / 2, -1, 1)))
    return d, a


def move_linear(arm: Arm, X_goal: np.ndarray, speed: float = 0.15, ang_speed: float = 1.0,
                watch: ForceWatch | None = None, pos_tol: float = 5e-5, ang_tol: float = np.radians(0.05),
                max_settle_steps: int = 100) -> MotionResult:
    """Interpolated move of the tool to X_goal, then hold until the tool is
    within tolerance (from the joint encoders); stops on the force bound."""
    X0 = arm.tool_pose()
    dist, ang = pose_gap(X0, X_goal)
    n = max(1, int(np.ceil(max(dist / speed, ang / ang_speed) / arm.dt)))
    path = interpolate_poses(X0, X_goal, n)
    first = 1
    if watch is None and n > 1:
        # Nothing is read before the path's end: one trajectory.
        step_through(arm, path[:n - 1])
        first = n
    k = 0
    for k, X in enumerate((path + [X_goal] * max_settle_steps)[first - 1:], start=first):
        r = arm.step(X)
        if watch is not None and watch.update(r) > watch.limit:
            arm.step(arm.tool_pose())
            return MotionResult(False, "force_limit", k * arm.dt, watch.peak)
        if k >= n:
            d, a = pose_gap(arm.tool_pose(), X_goal)
            if d < pos_tol and a < ang_tol:
                return MotionResult(True, None, k * arm.dt, watch.peak if watch else 0.0)
    return MotionResult(False, "not_converged", k * arm.dt, watch.peak if watch else 0.0)


def move_until_contact(arm: Arm, X_start: np.ndarray, axis_W: np.ndarray, speed: float, max_dist: float,
                       threshold: float, watch: ForceWatch) -> MotionResult:
    """Guarded move from X_start along ``axis_W`` until the tared force exceeds
    ``threshold`` (contact) or the bound of ``watch`` (failure)."""
    axis_W = np.asarray(axis_W, float) / np.linalg.norm(axis_W)
    n = int(np.ceil(max_dist / (speed * arm.dt)))
    for k in range(1, n + 1):
        d = k * speed * arm.dt
        f = watch.update(arm.step(X_start @ make_pose(p=X_start[:3, :3].T @ axis_W * d)))
        if f > watch.limit:
            arm.step(arm.tool_pose())
            return MotionResult(False, "force_limit", k * arm.dt, watch.peak, d)
        if f > threshold:
            return MotionResult(True, None, k * arm.dt, watch.peak, d)
    return MotionResult(False, "no_contact", n * arm.dt, watch.peak, max_dist)


INSERT_STIFFNESS = (400.0, 400.0, 800.0, 40.0, 40.0, 40.0)
"""Socket-frame stiffness while inserting: soft laterally and in tilt so the
chamfer can steer the plug, stiffer along the insertion axis."""


def insert_compliant(arm: Arm, X_Ws: np.ndarray, start_dz: float, depth: float, speed: float,
                     watch: ForceWatch, overshoot: float = 0.002, dwell_steps: int = 15,
                     stiffness=INSERT_STIFFNESS, max_repress: int = 0, stall_gap: float = 0.0015,
                     lift: float = 0.001) -> MotionResult:
    """Compliant insertion along the socket's -z from (0, 0, start_dz) to
    ``depth`` (+ ``overshoot``, pressing against the back stop with the
    impedance stiffness). The plug stays axis-aligned with the estimated
    socket; the impedance absorbs the residual lateral error (Zhang et al., III-C).

    With ``max_repress`` > 0 a plug that stalls short of depth (the commanded
    depth runs ``stall_gap`` ahead of the encoder-measured one) is lifted by
    ``lift`` and pressed again, at the same pose: a re-seat, not a search.
    The result's ``attempts`` counts the presses."""
    arm.set_stiffness(stiffness, X_Ws[:3, :3])
    X_sW = np.linalg.inv(X_Ws)
    z_end = -depth - overshoot
    step = speed * arm.dt
    max_steps = int(np.ceil((start_dz - z_end) / step)) * (max_repress + 2) + dwell_steps
    z, k, dwell, attempts = start_dz, 0, 0, 1
    while dwell < dwell_steps and k < max_steps:
        z = max(z - step, z_end)
        dwell += z == z_end
        k += 1
        if watch.update(arm.step(pre_insertion_pose(X_Ws, z))) > watch.limit:
            arm.step(arm.tool_pose())
            return MotionResult(False, "force_limit", k * arm.dt, watch.peak, attempts=attempts)
        z_meas = (X_sW @ arm.tool_pose())[2, 3]
        if attempts <= max_repress and z_meas - z > stall_gap and z_meas > -depth + 5e-4:
            z_up = z_meas + lift
            while z < z_up:
                z = min(z + 2 * step, z_up)
                k += 1
                watch.update(arm.step(pre_insertion_pose(X_Ws, z)))
            attempts += 1
            dwell = 0
    return MotionResult(True, None, k * arm.dt, watch.peak, attempts=attempts)


def retreat(arm: Arm, X_Ws: np.ndarray, dz: float, speed: float = 0.02, watch: ForceWatch | None = None) -> MotionResult:
    """Back out along the socket's +z to (0, 0, dz) in the socket frame, keeping
    the current lateral position (the plug may sit off-centre)."""
    X_sT = np.linalg.inv(X_Ws) @ arm.tool_pose()
    X_goal = X_Ws @ make_pose(p=np.array([X_sT[0, 3], X_sT[1, 3], dz]))
    return move_linear(arm, X_goal, speed=speed, watch=watch)


def camera_above_pose(p_W_target: np.ndarray, height: float, R_WH: np.ndarray, X_HC: np.ndarray,
                      X_HT: np.ndarray) -> np.ndarray:
    """Tool pose X_WT that puts the camera C (mounted at X_HC on the hand H)
    ``height`` above ``p_W_target`` with its optical axis down and the hand
    orientation R_WH kept (Zhang et al., IV-A: the known detection pose)."""
    R_WC = R_WH @ X_HC[:3, :3]
    p_WC = np.asarray(p_W_target, float) + np.array([0.0, 0.0, height])
    return make_pose(R_WC, p_WC) @ np.linalg.inv(X_HC) @ X_HT
