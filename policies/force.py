"""The force-stage policies.

- ``vision-force``: the hybrid. Zhang et al.'s coarse pose from the wrist
  camera, the two-camera paper's approach correction, then the paper's force
  stage: a press that either seats the plug or stalls; a stalled press's wrench
  goes through the force network, whose correction (lateral and yaw, socket
  frame) the next press takes, at most ``max_corrections`` times (the paper
  inserts "in two steps"); then the same compliant insertion as every policy.
- ``wrist-force``: the same without the fixed cameras (coarse pose, force stage).
- ``spiral``: the classic force-guided search from the approach pose (the
  coarse pose in a cell without fixed cameras): a spiral on the socket face
  under a light press until the plug drops in, then the insertion.

The force limit is armed in every motion. A reading the sensor cannot be
trusted on (saturated, non-finite, or far outside what the network was trained
on) ends the episode with its reason instead of a correction.
"""

from __future__ import annotations

import os

import numpy as np

from policies import steps
from policies.base import EpisodeContext, Policy, PolicyOutcome
from policies.bounds import INSERT_SPEED, MAX_REPRESS
from policies.vision import CHECKPOINTS, WRIST_FILE, VisionOnlyPolicy
from vfi.connectors import ConnectorSpec
from vfi.control.motion import ForceWatch, insert_compliant, move_linear, pre_insertion_pose
from vfi.control.probe import SET_FORCE_N, ProbeReading, press_probe, probe_pose, run_probe
from vfi.control.search import spiral_search
from vfi.geometry import make_pose, rot_z
from vfi.paths import CHECKPOINT_DIR, STEREO_FILE, model_file

MAX_CORRECTION_MM = 3.0
"""A correction larger than this (mm, lateral) is outside the network's training
range: the reading is refused, not followed."""
SPIRAL_PITCH = 0.5e-3
"""Spiral pitch (m): under twice the smallest capture range, so the plug passes
within it of the opening's centre."""
SPIRAL_RADIUS = 2.0e-3
"""Spiral extent (m)."""


FACE_PROBE = "corner"
"""The probe design a press that stalled on the face is followed by
(``vfi.control.probe.PROBE_DESIGNS``; chosen in docs/force.md, "Probes")."""


def force_checkpoint(socket: str, probe: str = "straight") -> str:
    """The force network of a socket type for a probe design: the shipped
    file, or the user's of the same name (``--models``, :func:`vfi.paths.model_file`)."""
    suffix = "" if probe == "straight" else f"_{probe}"
    return model_file(os.path.join(CHECKPOINT_DIR, f"force_{socket}{suffix}.pt"))


def press_correction(net, rd: ProbeReading, spec: ConnectorSpec) -> tuple[np.ndarray, bool]:
    """The correction (dx, dy mm, yaw deg; socket frame) a stalled press asks
    for, and whether its lateral part was held at zero.

    A press that stalled past the lead-in chamfer has its tip inside the
    opening: the lateral offset is within the body's clearance and what jams
    is the yaw, so only the network's yaw is taken; its lateral output (its
    error is larger than the clearance) would put the plug back on the face.
    That holds where nothing recessed lies ahead: with one
    (``spec.inner_stop``: USB-A's tongue, RJ45's stepped latch) the lateral
    tolerance that binds is the feature's, and the lateral correction is
    taken (docs/force.md, "Inside the opening")."""
    from vfi.force.network import predict

    c = predict(net, rd.features(SET_FORCE_N)[None])[0]
    held = bool(spec.inner_stop is None and rd.depth > spec.chamfer and np.all(np.isfinite(c)))
    if held:
        c[:2] = 0.0
    return c, held


YAW_JAM_MZ = 4e-3
"""Moment about the socket axis (N m) above which a stall is a yaw jam in the
chamfer, not a plug resting on the face: a jam presses two opposite corners
(HDMI at the 2.7 N set force: |M_z| 8-9.5 mN m over 15 such presses of the
probe collection, against a 95th percentile of 1.2 mN m on the face)."""


def on_face(rd: ProbeReading, spec: ConnectorSpec) -> bool:
    """The press stalled on the face (lateral offset, or a yaw too large for
    the chamfer), not in the chamfer with a yaw jam nor inside the opening."""
    return rd.depth <= spec.chamfer and abs(rd.wrench_s[5]) < YAW_JAM_MZ


def stall_correction(arm, X_Ws: np.ndarray, off: np.ndarray, rd: ProbeReading, spec: ConnectorSpec, force_limit: float,
                     net, face_net=None, face_probe: str = FACE_PROBE) -> tuple[np.ndarray, dict]:
    """The correction (dx, dy mm, yaw deg) after the straight press ``rd``
    stalled at ``off`` (dx, dy m, yaw rad about ``X_Ws``), and what to record
    of it: which probe it came from, the tilted presses' depths, whether the
    lateral part was held, the probe's peak force and failure."""
    if face_net is None or not on_face(rd, spec):
        c, held = press_correction(net, rd, spec)
        return c, dict(probe="straight", lateral_held=held, correction=[float(v) for v in c], peak_force=rd.peak_force,
                       failure=None)
    from vfi.force.network import predict

    ps = run_probe(arm, X_Ws, off[0], off[1], off[2], spec.insertion_depth, force_limit, face_probe, first=rd)
    c = predict(face_net, ps.features()[None])[0] if ps.failure is None else np.full(3, np.nan)
    return c, dict(probe=face_probe, tilted_depth_mm=[r.depth * 1e3 for r in ps.steps], lateral_held=False,
                   correction=[float(v) for v in c], peak_force=ps.peak_force, failure=ps.failure)


def force_insert(ctx: EpisodeContext, X_Ws: np.ndarray, net, max_corrections: int, face_net=None,
                 face_probe: str = FACE_PROBE) -> PolicyOutcome:
    """Presses at the estimated socket, network corrections between them,
    then the compliant insertion; every step recorded in ``extra``.

    A straight press that stalled on the face (``on_face``) is followed, when
    a ``face_net`` is given, by the tilted presses of ``face_probe`` at the
    same offset and yaw, and that network gives the correction: the straight
    press there tells the side of the offset, the tilted ones its size
    (docs/force.md, "Probes"). A stall inside the opening is a yaw jam and
    takes the straight network's correction (``press_correction``).

    Where the last press still stalls, the compliant insertion is tried at
    its offset (``extra["last_insertion"]``): the press stops at its first
    stall, the insertion pushes on through a larger lag and re-seats
    (docs/force.md, "The policies")."""
    arm, spec = ctx.arm, ctx.spec
    t0 = arm.t
    r = move_linear(arm, pre_insertion_pose(X_Ws, 0.03))
    if not r.ok:
        return PolicyOutcome(X_Ws, t_insert_s=arm.t - t0, failure=r.reason)
    off = np.zeros(3)  # dx, dy (m), yaw (rad) about the estimate
    steps, peak, failure, insert, last = [], 0.0, None, False, False
    for attempt in range(max_corrections + 1):
        rd = press_probe(arm, X_Ws, off[0], off[1], off[2], spec.insertion_depth, ctx.force_limit)
        peak = max(peak, rd.peak_force)
        step = dict(offset=[off[0] * 1e3, off[1] * 1e3, float(np.degrees(off[2]))], depth_mm=rd.depth * 1e3,
                    seated=rd.went_in, wrench_s=rd.wrench_s.tolist(), failure=rd.failure, t_contact_s=rd.t_contact,
                    X_WT=probe_pose(X_Ws, *off, 0.0).tolist())
        steps.append(step)
        if rd.failure is not None:
            failure = rd.failure
            break
        if rd.went_in:
            insert = True
            break
        if attempt == max_corrections:
            insert = last = True
            break
        c, info = stall_correction(arm, X_Ws, off, rd, spec, ctx.force_limit, net, face_net, face_probe)
        peak = max(peak, info.pop("peak_force"))
        step.update(info)
        if info["failure"] is not None:
            failure = info["failure"]
            break
        if not np.all(np.isfinite(c)) or np.hypot(c[0], c[1]) > MAX_CORRECTION_MM:
            failure = "ft_implausible"
            break
        off = off + np.array([c[0] * 1e-3, c[1] * 1e-3, np.radians(c[2])])
    attempts = len(steps)
    if insert:
        X_target = X_Ws @ make_pose(rot_z(off[2]), np.array([off[0], off[1], 0.0]))
        watch = ForceWatch(rd.tare, ctx.force_limit)
        z_now = (np.linalg.inv(X_target) @ arm.tool_pose())[2, 3]
        r = insert_compliant(arm, X_target, z_now, spec.insertion_depth, INSERT_SPEED, watch, max_repress=MAX_REPRESS)
        peak = max(peak, watch.peak)
        failure = "not_seated_after_corrections" if last and r.reason is None else r.reason
        attempts += r.attempts - (0 if last else 1)
    return PolicyOutcome(X_Ws, t_insert_s=arm.t - t0, attempts=attempts, peak_force_n=peak, failure=failure,
                         extra=dict(force_steps=steps, last_insertion=last))


class _ForcePolicy(Policy):
    uses_truth = False
    checkpoints = CHECKPOINTS

    def __init__(self, max_corrections: int = 2, face_probe: str | None = FACE_PROBE):
        self.coarse = VisionOnlyPolicy()
        self.max_corrections = max_corrections
        self.face_probe = face_probe
        self._nets: dict = {}

    def _load(self, path: str):
        from vfi.force.network import load_force_net

        if path not in self._nets:
            self._nets[path] = load_force_net(path)[0]
        return self._nets[path]

    def net(self, socket: str):
        return self._load(force_checkpoint(socket))

    def face_net(self, socket: str):
        """The face probe's network, or None for a type that ships none (the
        straight network then corrects every stall; the record says so)."""
        if self.face_probe is None or not os.path.isfile(force_checkpoint(socket, self.face_probe)):
            return None
        return self._load(force_checkpoint(socket, self.face_probe))

    def extra_checkpoints(self, socket: str) -> tuple[str, ...]:
        face = () if self.face_net(socket) is None else (force_checkpoint(socket, self.face_probe),)
        return (force_checkpoint(socket),) + face

    def force_stage(self, ctx: EpisodeContext, est: steps.Estimate) -> PolicyOutcome:
        return steps.force_stage(ctx, est, self.net(ctx.spec.name), self.max_corrections, self.face_net(ctx.spec.name),
                                 self.face_probe or "straight")


class VisionForcePolicy(_ForcePolicy):
    """Coarse pose, approach correction, force-network corrections, insertion."""

    name = "vision-force"
    calib_files = (WRIST_FILE, STEREO_FILE)
    needs_approach_cameras = True

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self.coarse)
        if est.X_Ws is None:
            return steps.stopped(est)
        est = steps.approach(ctx, est)
        return steps.finish(self.force_stage(ctx, est), est)


class WristForcePolicy(_ForcePolicy):
    """Coarse pose from the wrist camera, force-network corrections, insertion."""

    name = "wrist-force"
    calib_files = (WRIST_FILE,)

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self.coarse)
        if est.X_Ws is None:
            return steps.stopped(est)
        return steps.finish(self.force_stage(ctx, est), est)


def spiral_insert(ctx: EpisodeContext, X_Ws: np.ndarray) -> PolicyOutcome:
    """Above ``X_Ws``, the spiral search under a light press; where the plug
    drops into the chamfer, the compliant insertion."""
    arm, spec = ctx.arm, ctx.spec
    t0 = arm.t
    r = move_linear(arm, pre_insertion_pose(X_Ws, 0.03))
    if not r.ok:
        return PolicyOutcome(X_Ws, t_insert_s=arm.t - t0, failure=r.reason)
    r, p, tare0 = spiral_search(arm, X_Ws, spec.insertion_depth, ctx.force_limit, SPIRAL_PITCH, SPIRAL_RADIUS,
                                drop=0.5 * spec.chamfer)
    peak = r.peak_force
    failure, attempts = r.reason, 1
    if r.ok:
        X_target = X_Ws @ make_pose(p=np.array([p[0], p[1], 0.0]))
        watch = ForceWatch(tare0, ctx.force_limit)
        z_now = (np.linalg.inv(X_target) @ arm.tool_pose())[2, 3]
        ri = insert_compliant(arm, X_target, z_now, spec.insertion_depth, INSERT_SPEED, watch, max_repress=MAX_REPRESS)
        peak, failure, attempts = max(peak, watch.peak), ri.reason, ri.attempts
    return PolicyOutcome(X_Ws, t_insert_s=arm.t - t0, attempts=attempts, peak_force_n=peak, failure=failure,
                         extra=dict(spiral_stop_mm=[float(v) * 1e3 for v in p]))


class SpiralPolicy(Policy):
    """Approach pose (or the coarse pose without taught fixed cameras), spiral search, insertion.

    It declares ``stereo.json``: the approach step it starts from reads the
    fixed cameras' calibration, so that file is checked (taught on this
    cell, its fixed cameras included) like every file a policy uses. The
    runner reads it only in a cell with fixed cameras; without them, or with
    ``--calib-dir none``, the spiral starts from the coarse pose."""

    name = "spiral"
    uses_truth = False
    calib_files = (WRIST_FILE, STEREO_FILE)
    checkpoints = CHECKPOINTS

    def __init__(self):
        self.coarse = VisionOnlyPolicy()

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self.coarse)
        if est.X_Ws is None:
            return steps.stopped(est)
        if ctx.cell.approach_cameras and ctx.calibration.stereo is not None:
            est = steps.approach(ctx, est)
        return steps.finish(steps.spiral(ctx, est), est)
