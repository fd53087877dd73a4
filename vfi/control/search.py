"""The classic force-guided search baseline: an Archimedean spiral on the
socket face under a light press, until the plug drops into the opening."""

from __future__ import annotations

import numpy as np

from vfi.control.motion import PRESS_STIFFNESS, Arm, ForceWatch, MotionResult, guarded, move_linear, tare
from vfi.control.probe import PROBE_HOVER_DZ, PROBE_SPEED, STALL_GAP, probe_pose


def spiral_offsets(pitch: float, max_radius: float, step: float) -> np.ndarray:
    """Points (n, 2) of the spiral r = pitch * theta / (2 pi) from the centre
    out to ``max_radius``, ``step`` apart along the curve."""
    pts, th = [np.zeros(2)], 0.0
    while True:
        r = pitch * th / (2 * np.pi)
        if r > max_radius:
            break
        # d(arc)/d(theta) = sqrt(r^2 + (pitch / 2 pi)^2)
        th += step / np.hypot(r, pitch / (2 * np.pi))
        pts.append(np.array([r * np.cos(th), r * np.sin(th)]))
    return np.array(pts)


def spiral_search(arm: Arm, X_Ws: np.ndarray, depth: float, watch_limit: float, pitch: float, max_radius: float,
                  drop: float, speed: float = 0.004, stall_gap: float = STALL_GAP,
                  hover_tol: tuple[float, float] | None = None) -> tuple[MotionResult, np.ndarray, np.ndarray]:
    """Press at the estimated socket until contact, then slide the press along
    the spiral; stop where the plug drops ``drop`` below the contact height
    (it found the opening's chamfer). Returns the result, the lateral offset
    (socket frame) where it stopped and the free-space tare. ``hover_tol``
    (m, rad): how still the hover before the press must settle; None:
    :func:`move_linear`'s (an arm with a long held part settles coarser)."""
    t0 = arm.t
    X_sW = np.linalg.inv(X_Ws)
    watch = ForceWatch(np.zeros(6), watch_limit)
    tol = {} if hover_tol is None else dict(pos_tol=hover_tol[0], ang_tol=hover_tol[1])
    r = move_linear(arm, probe_pose(X_Ws, 0.0, 0.0, 0.0, PROBE_HOVER_DZ), speed=0.05, watch=watch, **tol)
    if not r.ok:
        return MotionResult(False, r.reason, arm.t - t0, watch.peak), np.zeros(2), np.zeros(6)
    watch = ForceWatch(tare(arm), watch_limit)
    arm.set_stiffness(PRESS_STIFFNESS, X_Ws[:3, :3])
    z, step = PROBE_HOVER_DZ, PROBE_SPEED * arm.dt
    zs = []
    while z > -depth:
        z -= step
        zs.append(z)
    run = guarded(arm, [probe_pose(X_Ws, 0.0, 0.0, 0.0, v) for v in zs],
                  watch.guard(X_kW=X_sW, below=-drop, lag_ref=np.array(zs), lag_gap=stall_gap))
    watch.update_all(run.ft)
    if run.stop == "force_limit":
        return MotionResult(False, "force_limit", arm.t - t0, watch.peak), np.zeros(2), watch.tare
    if run.stop != "lag":
        # In the opening at once, or no contact down to the depth.
        return MotionResult(True, None, arm.t - t0, watch.peak), np.zeros(2), watch.tare
    z = zs[len(run.ft) - 1]
    z_contact = (X_sW @ arm.tool_pose())[2, 3]
    path = spiral_offsets(pitch, max_radius, speed * arm.dt)[1:]
    run = guarded(arm, [probe_pose(X_Ws, p[0], p[1], 0.0, z) for p in path],
                  watch.guard(X_kW=X_sW, below=z_contact - drop))
    watch.update_all(run.ft)
    p = path[len(run.ft) - 1]
    if run.stop == "force_limit":
        return MotionResult(False, "force_limit", arm.t - t0, watch.peak), p, watch.tare
    if run.stop == "below":
        return MotionResult(True, None, arm.t - t0, watch.peak), p, watch.tare
    return MotionResult(False, "spiral_exhausted", arm.t - t0, watch.peak), p, watch.tare
