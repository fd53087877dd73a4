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


@dataclass(frozen=True)
class Guard:
    """Stop conditions of a guarded trajectory, checked after every control
    period in the order of the fields, as a robot controller checks a guarded
    move's contact thresholds: the trajectory stops after the first period
    that meets one, and the run names it. Every check reads what the policy
    could read between periods (the tared F/T mean, the encoder-measured tool
    pose), so a guarded trajectory is the same motion as the loop of single
    periods it replaces, without a round trip per period."""

    tare: np.ndarray | None = None
    """Tare (6) of the force checks; None: no force check."""
    force_limit: float | None = None
    """Stop ``force_limit`` when the tared force of a period exceeds it (N)."""
    contact: float | None = None
    """Stop ``contact`` when it exceeds this (N)."""
    X_kW: np.ndarray | None = None
    """Frame k of the height checks, as the world in k (the inverse of X_Wk);
    None: no height check. The height is the tool's z in k from the encoders."""
    below: float | None = None
    """Stop ``below`` when the height falls under this (m)."""
    lag_ref: np.ndarray | None = None
    """Commanded height of each period (n); stop ``lag`` when the measured
    height exceeds it by more than ``lag_gap`` (the plug stalls)..."""
    lag_gap: float = 0.0
    lag_above: float | None = None
    """... while the measured height is above this (m; None: anywhere)."""
    goal: np.ndarray | None = None
    """Stop ``settled`` when the tool is within ``pos_tol``/``ang_tol`` of
    this pose, checked from period ``settle_from`` (1-based) on."""
    settle_from: int = 1
    pos_tol: float = 0.0
    ang_tol: float = 0.0
    record: bool = False
    """Return the tool pose and the F/T frame after every period."""


@dataclass(frozen=True)
class GuardRun:
    """What a guarded trajectory did: the F/T samples of each period it ran
    (one (n, 6) array each, as :meth:`Arm.step` returns them) and the guard
    that stopped it (None: it ran to its end)."""

    ft: list
    stop: str | None
    X_WTs: np.ndarray | None = None
    """(periods, 4, 4) tool poses after each period, if the guard records."""
    R_WFs: np.ndarray | None = None
    """(periods, 3, 3) F/T frame rotations after each period, if it records."""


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
        return contact_force(readings, self.tare)

    def update(self, readings: np.ndarray) -> float:
        f = float(np.linalg.norm(self.contact_force(readings)))
        self.peak = max(self.peak, f)
        return f

    def update_all(self, readings: list[np.ndarray]) -> None:
        """:meth:`update` with each period's readings in turn."""
        for r in readings:
            self.update(r)

    def guard(self, **checks) -> Guard:
        """A :class:`Guard` that stops on this watch's bound (and ``checks``)."""
        return Guard(tare=self.tare, force_limit=self.limit, **checks)


def contact_force(readings: np.ndarray, tare: np.ndarray) -> np.ndarray:
    """Mean tared force over a control period's readings (F frame)."""
    return np.mean(np.atleast_2d(readings), axis=0)[:3] - tare[:3]


def run_guarded(arm: Arm, X_WDs: list[np.ndarray], guard: Guard) -> GuardRun:
    """Step ``arm`` through ``X_WDs``, one per control period, until a check
    of ``guard`` stops it. This is the controller's side of a guarded
    trajectory: the cell runs it for the policy's arm, a test double runs it
    in place (:func:`guarded`)."""
    ft, poses, frames = [], [], []
    stop = None
    for k, X in enumerate(X_WDs, start=1):
        r = arm.step(X)
        ft.append(r)
        if guard.record:
            poses.append(arm.tool_pose())
            frames.append(arm.tool_R_WF())
        if guard.tare is not None:
            f = float(np.linalg.norm(contact_force(r, guard.tare)))
            if guard.force_limit is not None and f > guard.force_limit:
                stop = "force_limit"
                break
            if guard.contact is not None and f > guard.contact:
                stop = "contact"
                break
        if guard.X_kW is not None:
            z = (guard.X_kW @ arm.tool_pose())[2, 3]
            if guard.below is not None and z < guard.below:
                stop = "below"
                break
            if (guard.lag_ref is not None and z - guard.lag_ref[k - 1] > guard.lag_gap
                    and (guard.lag_above is None or z > guard.lag_above)):
                stop = "lag"
                break
        if guard.goal is not None and k >= guard.settle_from:
            d, a = pose_gap(arm.tool_pose(), guard.goal)
            if d < guard.pos_tol and a < guard.ang_tol:
                stop = "settled"
                break
    return GuardRun(ft, stop, np.array(poses) if guard.record else None, np.array(frames) if guard.record else None)


def guarded(arm: Arm, X_WDs: list[np.ndarray], guard: Guard) -> GuardRun:
    """A guarded trajectory on ``arm``: the policy's arm sends it to the cell
    in one command (``arm.guarded``); any other arm runs :func:`run_guarded`."""
    if len(X_WDs) == 0:
        return GuardRun([], None, np.zeros((0, 4, 4)) if guard.record else None,
                        np.zeros((0, 3, 3)) if guard.record else None)
    many = getattr(arm, "guarded", None)
    return many(X_WDs, guard) if many is not None else run_guarded(arm, X_WDs, guard)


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
    settle = dict(goal=X_goal, settle_from=n, pos_tol=pos_tol, ang_tol=ang_tol)
    run = guarded(arm, interpolate_poses(X0, X_goal, n) + [X_goal] * max_settle_steps,
                  watch.guard(**settle) if watch is not None else Guard(**settle))
    k = len(run.ft)
    if watch is not None:
        watch.update_all(run.ft)
        if run.stop == "force_limit":
            arm.step(arm.tool_pose())
            return MotionResult(False, "force_limit", k * arm.dt, watch.peak)
    return MotionResult(run.stop == "settled", None if run.stop else "not_converged", k * arm.dt,
                        watch.peak if watch is not None else 0.0)


def move_until_contact(arm: Arm, X_start: np.ndarray, axis_W: np.ndarray, speed: float, max_dist: float,
                       threshold: float, watch: ForceWatch) -> MotionResult:
    """Guarded move from X_start along ``axis_W`` until the tared force exceeds
    ``threshold`` (contact) or the bound of ``watch`` (failure)."""
    axis_W = np.asarray(axis_W, float) / np.linalg.norm(axis_W)
    n = int(np.ceil(max_dist / (speed * arm.dt)))
    ds = [k * speed * arm.dt for k in range(1, n + 1)]
    run = guarded(arm, [X_start @ make_pose(p=X_start[:3, :3].T @ axis_W * d) for d in ds],
                  watch.guard(contact=threshold))
    watch.update_all(run.ft)
    k = len(run.ft)
    if run.stop == "force_limit":
        arm.step(arm.tool_pose())
        return MotionResult(False, "force_limit", k * arm.dt, watch.peak, ds[k - 1])
    if run.stop == "contact":
        return MotionResult(True, None, k * arm.dt, watch.peak, ds[k - 1])
    return MotionResult(False, "no_contact", n * arm.dt, watch.peak, max_dist)


PRESS_STIFFNESS = (400.0, 400.0, 800.0, 40.0, 40.0, 40.0)
"""Socket-frame stiffness of the force stage's probing press: the
insertion's, but stiff about the socket axis, so that a yaw-jammed plug holds
its yaw and its moment about the axis is read (``vfi.control.probe``)."""
INSERT_YAW_STIFFNESS = 0.1
"""Stiffness about the socket axis while inserting (N m/rad): a remote-centre
compliance's yaw. A plug turned 1.5-2.5 deg whose corners meet the chamfer is
turned into line by the contact's moment (a few mN m) and goes in, where at
the tilt stiffness (40 N m/rad) it jams (docs/cell.md, "Yaw compliance")."""
INSERT_STIFFNESS = PRESS_STIFFNESS[:5] + (INSERT_YAW_STIFFNESS,)
"""Socket-frame stiffness while inserting: soft laterally and in tilt so the
chamfer can steer the plug, softer still about the socket axis
(``INSERT_YAW_STIFFNESS``), stiffer along the insertion axis."""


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
        # The rest of the press as one guarded trajectory: it stops on the
        # force bound, or where the plug stalls while re-seats are left.
        zs, zz, dw = [], z, dwell
        while dw < dwell_steps and k + len(zs) < max_steps:
            zz = max(zz - step, z_end)
            zs.append(zz)
            dw += zz == z_end
        stall = dict(X_kW=X_sW, lag_ref=np.array(zs), lag_gap=stall_gap, lag_above=-depth + 5e-4)
        run = guarded(arm, [pre_insertion_pose(X_Ws, v) for v in zs],
                      watch.guard(**stall) if attempts <= max_repress else watch.guard())
        watch.update_all(run.ft)
        j = len(run.ft)
        k += j
        z = zs[j - 1]
        dwell += sum(v == z_end for v in zs[:j])
        if run.stop == "force_limit":
            arm.step(arm.tool_pose())
            return MotionResult(False, "force_limit", k * arm.dt, watch.peak, attempts=attempts)
        if run.stop == "lag":
            z_up = (X_sW @ arm.tool_pose())[2, 3] + lift
            ups = []
            while z < z_up:
                z = min(z + 2 * step, z_up)
                ups.append(z)
            k += len(ups)
            watch.update_all(step_through(arm, [pre_insertion_pose(X_Ws, v) for v in ups]))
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
