"""The force-stage policies.

- ``vision-force``: the hybrid. Zhang et al.'s coarse pose from the wrist
  camera, the two-camera paper's approach look, then one belief over the
  socket (:func:`belief_insert`, docs/belief.md) that weighs each of them
  and every contact after: the plug is inserted where the belief is sure it
  will be captured, and probed where it is not; a stalled press's wrench
  goes through the force network of the two-camera paper's force stage and
  its correction is fused, gated, into the belief; at most ``max_probes``
  presses (the paper inserts "in two steps"); then the same compliant
  insertion as every policy.
- ``wrist-force``: the same without the fixed cameras (coarse pose, force stage).
- ``spiral``: the classic force-guided search from the approach pose (the
  coarse pose in a cell without fixed cameras): a spiral on the socket face
  under a light press until the plug drops in, then the insertion.

The force limit is armed in every motion and ends the episode. A reading
that cannot be trusted (saturated, non-finite, implausible to the belief)
adds nothing, and the record says why.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from policies import steps
from policies.base import EpisodeContext, Policy, PolicyOutcome
from policies.bounds import INSERT_SPEED, MAX_REPRESS, insert_at
from policies.noise import P_SURE, P_TRY, PRIOR_TAIL, SEAT_TOL, NoiseModel, noise_model
from policies.vision import CHECKPOINTS, WRIST_FILE, VisionOnlyPolicy
from vfi.belief import GridBelief
from vfi.connectors import ConnectorSpec
from vfi.control.motion import ForceWatch, insert_compliant, move_linear, pre_insertion_pose, tare
from vfi.control.probe import PROBE_DESIGNS, PROBE_HOVER_DZ, SET_FORCE_N, ProbeReading, press_probe, probe_pose, run_probe
from vfi.control.search import spiral_search
from vfi.errors import InputError
from vfi.geometry import make_pose, rot_z
from vfi.paths import CHECKPOINT_DIR, STEREO_FILE, model_file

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


DEEP_STALL = 0.5
"""A press that stalled deeper than this share of the insertion depth is
finished by the compliant insertion where it is, not corrected."""
JAM_SIDE_P = 0.95
"""Probability that a jam's moment about the socket axis has the sign of the
yaw the plug must turn by: on development seeds 150000-151029 it had in
77 of 77 presses with |M_z| >= ``YAW_JAM_MZ`` (USB-C 57, DisplayPort 12,
HDMI 8); 0.95 leaves room for what those did not show."""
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


def offset_pose(X_Ws: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The socket pose ``X_Ws`` moved by the offset g = (dx, dy, yaw) in its own frame."""
    return X_Ws @ make_pose(rot_z(g[2]), np.array([g[0], g[1], 0.0]))


def seated_depth(arm, X_Ws: np.ndarray, spec: ConnectorSpec) -> tuple[float, bool]:
    """How deep the plug tip is below the estimated face (m, kinematics), and
    whether that is the full insertion depth (the press's own test)."""
    d = -float((np.linalg.inv(X_Ws) @ arm.tool_pose())[2, 3])
    return d, d >= spec.insertion_depth - SEAT_TOL


def insert_from_hover(ctx: EpisodeContext, X_target: np.ndarray, dz: float) -> tuple[PolicyOutcome, float]:
    """Hover ``dz`` above ``X_target``, tare, the compliant insertion (as
    every policy's); the outcome and the plug's depth after it."""
    arm = ctx.arm
    t0 = arm.t
    r = move_linear(arm, pre_insertion_pose(X_target, dz), speed=0.05)
    if not r.ok and r.reason != "not_converged":
        return PolicyOutcome(X_target, t_insert_s=arm.t - t0, failure=r.reason), 0.0
    watch = ForceWatch(tare(arm), ctx.force_limit)
    ri = insert_compliant(arm, X_target, dz, ctx.spec.insertion_depth, INSERT_SPEED, watch, max_repress=MAX_REPRESS)
    return (PolicyOutcome(X_target, t_insert_s=arm.t - t0, attempts=ri.attempts, peak_force_n=watch.peak,
                          failure=ri.reason), seated_depth(arm, X_target, ctx.spec)[0])


@dataclass
class ForceStage:
    """What the probing needs of a type: its networks and noise model."""

    spec: ConnectorSpec
    net: object
    """The straight press's force network."""
    face_net: object | None
    """The face probe's network, or None (the straight one corrects every stall)."""
    face_probe: str
    noise: NoiseModel
    max_probes: int
    prior_floor: float = 0.0
    """Share of the prior spread evenly over ``floor_half`` (``ForceOptions``)."""
    floor_half: tuple[float, float, float] | None = None
    """Half-widths (m, m, rad) the prior's floor spans."""

    @property
    def gate(self) -> str:
        """How a reading is found implausible (``GridBelief.fuse_gaussian``):
        by the belief's mass about it where the prior has a floor."""
        return "mass" if self.prior_floor > 0 else "moments"

    @property
    def half(self) -> tuple[float, float, float]:
        """The capture box's half-widths (m, m, rad)."""
        return (*self.noise.capture, self.noise.capture_yaw)


@dataclass
class Probing:
    """Where the presses left the belief."""

    g: np.ndarray
    """The offset whose capture box holds the most (m, m, rad)."""
    p_capture: float
    went_in: ProbeReading | None = None
    """The press that went in, if one did (the plug is then in the opening)."""
    failure: str | None = None
    """``force_limit``: the one failure that ends the stage."""
    peak: float = 0.0
    presses: int = 0


def probe(arm, X_W0: np.ndarray, b: GridBelief, stage: ForceStage, force_limit: float, rec: dict,
          at_least: int = 0) -> Probing:
    """Presses where the belief's best capture box lies until it holds
    ``P_SURE`` (after ``at_least`` presses: an insertion that stalled
    where the belief was sure is not repeated before a press has said
    more) or ``stage.max_probes`` presses are spent, each fused into ``b``
    (the stall, then the network's correction, gated); ``rec``'s
    ``readings``, ``belief`` and ``force_steps`` lists get each press."""
    spec, half = stage.spec, stage.half
    out = Probing(*b.best_target(half))
    for k in range(stage.max_probes):
        g, pc = out.g, out.p_capture = b.best_target(half)
        if pc >= P_SURE and k >= at_least:
            break
        rd = press_probe(arm, X_W0, g[0], g[1], g[2], spec.insertion_depth, force_limit)
        out.peak, out.presses = max(out.peak, rd.peak_force), out.presses + 1
        step = dict(offset=[g[0] * 1e3, g[1] * 1e3, float(np.degrees(g[2]))], depth_mm=rd.depth * 1e3,
                    seated=rd.went_in, wrench_s=rd.wrench_s.tolist(), failure=rd.failure, t_contact_s=rd.t_contact,
                    p_capture=round(pc, 4), X_WT=probe_pose(X_W0, *g, 0.0).tolist())
        rec["force_steps"].append(step)
        if rd.failure == "force_limit" or rd.went_in:
            out.failure, out.went_in = (rd.failure, None) if rd.failure else (None, rd)
            return out
        if rd.failure is not None:
            rec["readings"].append(dict(kind="press", accepted=False, reason=rd.failure, z=None, d2=None))
            continue
        rec["readings"] += _stall_readings(b, g, rd.depth, spec, half, "press", rd)
        if rd.depth > DEEP_STALL * spec.insertion_depth:
            # Most of the way in: the soft insertion pushes on through a
            # larger lag and re-seats; pulling out to correct would lose it.
            rec["deep_stall_mm"] = rd.depth * 1e3
            break
        c, info = stall_correction(arm, X_W0, g, rd, spec, force_limit, stage.net, stage.face_net, stage.face_probe)
        out.peak = max(out.peak, info.pop("peak_force"))
        step.update(info)
        if info["failure"] == "force_limit":
            out.failure = "force_limit"
            return out
        if info["failure"] is not None or not np.all(np.isfinite(c)):
            rec["readings"].append(dict(kind="network", accepted=False, reason=info["failure"] or "non_finite",
                                        z=None, d2=None))
            continue
        z = g + np.array([c[0] * 1e-3, c[1] * 1e-3, np.radians(c[2])])
        sig = stage.noise.face_net if info["probe"] != "straight" else stage.noise.net
        idx = (2,) if info["lateral_held"] else (0, 1, 2)
        rec["readings"].append(b.fuse_gaussian("network", idx, z[list(idx)], np.asarray(sig)[list(idx)],
                                               stage.noise.net_outlier, gate=stage.gate).to_record())
        rec["belief"].append(dict(stage=f"press_{len(rec['force_steps'])}", **b.summary(half)))
    out.g, out.p_capture = b.best_target(half)
    return out


def belief_insert(ctx: EpisodeContext, est, stage: ForceStage) -> PolicyOutcome:
    """The force stage as one belief over the socket (:mod:`vfi.belief`),
    in the wrist pose's frame: its prior the wrist pose's measured error,
    then the approach's look (gated: a look the wrist pose makes implausible
    is rejected and the coarse pose kept), then what each contact says.

    Where the belief's best capture box holds at least ``P_SURE`` (the
    95 % region inside the capture range) the plug is inserted straight
    away; first at the simpler policies' own target (vision-approach's, or
    the wrist pose where no look measured) when the belief is sure there, or
    (without a look) is sure nowhere and gives it at least ``P_TRY``: the stage adds nothing
    where vision already put the plug in range. An insertion that stalls, and every
    press, is a measurement (:func:`probe`); then the compliant insertion at
    the belief's best box. A probe that fails (no convergence, saturation,
    a non-finite output) adds nothing and the episode goes on; only the
    force limit ends it. ``extra`` records the belief after every stage and
    each reading, accepted or rejected, with its reason (docs/belief.md)."""
    arm, spec, noise, half = ctx.arm, ctx.spec, stage.noise, stage.half
    t0 = arm.t
    X_W0 = est.X_Ws_coarse if est.X_Ws_coarse is not None else est.X_Ws
    b = GridBelief.gaussian(noise.wrist, noise.wrist_mean, tail=PRIOR_TAIL, floor=stage.prior_floor,
                            floor_half=stage.floor_half)
    rec = dict(belief=[dict(stage="wrist", **b.summary(half))], readings=[], force_steps=[], last_insertion=False)
    g_va = None
    # The approach's own target (where vision-approach inserts) in the wrist pose's frame.
    D = np.linalg.inv(X_W0) @ est.X_Ws
    if est.X_Ws_look is not None:
        # The last look as a reading of the offset, in the wrist pose's frame.
        X_W0 = X_W0 @ make_pose(p=np.array([0.0, 0.0, D[2, 3]]))
        z = (np.linalg.inv(X_W0) @ est.X_Ws_look)[:2, 3] - np.asarray(noise.look_bias)
        rd = b.fuse_gaussian("look", (0, 1), z, noise.look, noise.look_outlier, gate=stage.gate)
        rec["readings"].append(dict(rd.to_record(), at=[round(float(v) * 1e3, 4) for v in D[:2, 3]]))
        rec["belief"].append(dict(stage="look", **b.summary(half)))
        if rd.accepted:
            g_va = np.array([D[0, 3], D[1, 3], np.arctan2(D[1, 0], D[0, 0])])
    elif est.source == "approach":
        rec["readings"].append(dict(kind="look", accepted=False, reason="no_edge_at_last_look", z=None, d2=None))
    else:
        # No offset measured: the simpler policies insert at the wrist pose
        # (turned by the fixed cameras' yaw where they read it).
        g_va = np.array([0.0, 0.0, np.arctan2(D[1, 0], D[0, 0])])
    if est.yaw_look is not None:
        rd = b.fuse_gaussian("look_yaw", (2,), [est.yaw_look[0]], [est.yaw_look[1]], gate=stage.gate)
        rec["readings"].append(rd.to_record())
        rec["belief"].append(dict(stage="look_yaw", **b.summary(half)))
    peak, attempts = 0.0, 0
    g, pc = b.best_target(half)

    def done(out: PolicyOutcome) -> PolicyOutcome:
        out.X_Ws_est = offset_pose(X_W0, g)
        out.t_insert_s, out.attempts = arm.t - t0, attempts + out.attempts
        out.peak_force_n = max(peak, out.peak_force_n)
        out.extra = dict(rec, **out.extra)
        return out

    p_va = None if g_va is None else b.mass_at(g_va, half)
    no_look = est.X_Ws_look is None
    if p_va is not None and (p_va >= P_SURE or (no_look and p_va >= P_TRY and pc < P_SURE)):
        # Insert first where the simpler policy inserts (vision-approach's
        # target) when the belief is sure there; without a look, at the
        # wrist pose (where vision-only inserts) also when the belief is
        # sure nowhere and gives it a chance: this stage then seats every
        # plug those seat, and a stall there is a reading.
        g, pc = g_va, p_va
    if pc >= P_SURE or g is g_va:
        X_t = est.X_Ws if g is g_va else offset_pose(X_W0, g)
        out = insert_at(ctx, X_t)
        depth, seated = seated_depth(arm, X_t, spec)
        rec["first_insertion"] = dict(p_capture=round(pc, 4), depth_mm=depth * 1e3, seated=seated)
        if seated or out.failure == "force_limit":
            return done(out)
        attempts, peak = out.attempts, out.peak_force_n
        rec["readings"] += _stall_readings(b, g, depth, spec, half, "insert_stall")
        rec["belief"].append(dict(stage="insert_stall", **b.summary(half)))
    r = move_linear(arm, pre_insertion_pose(offset_pose(X_W0, g), 0.03))
    if not r.ok:
        return done(PolicyOutcome(X_W0, failure=r.reason, attempts=0))
    pr = probe(arm, X_W0, b, stage, ctx.force_limit, rec, at_least=int("first_insertion" in rec))
    g, attempts, peak = pr.g, attempts + pr.presses, max(peak, pr.peak)
    if pr.failure is not None:
        return done(PolicyOutcome(X_W0, failure=pr.failure, attempts=0))
    if pr.went_in is not None:
        X_t = offset_pose(X_W0, g)
        watch = ForceWatch(pr.went_in.tare, ctx.force_limit)
        z_now = (np.linalg.inv(X_t) @ arm.tool_pose())[2, 3]
        ri = insert_compliant(arm, X_t, z_now, spec.insertion_depth, INSERT_SPEED, watch, max_repress=MAX_REPRESS)
        return done(PolicyOutcome(X_t, peak_force_n=watch.peak, failure=ri.reason, attempts=ri.attempts - 1))
    rec["last_insertion"] = pr.p_capture < P_SURE
    out, depth = insert_from_hover(ctx, offset_pose(X_W0, g), PROBE_HOVER_DZ)
    if out.failure is None and depth < spec.insertion_depth - SEAT_TOL:
        out.failure = "not_seated_after_probes"
    rec["final_insertion"] = dict(p_capture=round(pr.p_capture, 4), depth_mm=depth * 1e3)
    return done(out)


def _stall_readings(b: GridBelief, g: np.ndarray, depth: float, spec: ConnectorSpec, half, kind: str,
                    rd=None) -> list[dict]:
    """What a press or insertion that stopped short of the seat at offset
    ``g`` and ``depth`` says, fused into ``b``: past the chamfer, the truth
    lies within the capture range of the tool laterally; and it is not
    inside the capture box (what is left is the yaw, or for a type with a
    tongue or latch, a lateral error the body's clearance passes and the
    feature does not). A press whose moment about the axis says a yaw jam
    (``YAW_JAM_MZ``: two opposite corners in the chamfer) says which way
    the plug is turned, and nothing of the lateral."""
    out = []
    if depth > spec.chamfer:
        # Within the capture range of where the tool was, not the clearance:
        # the chamfer steers a compliant plug in from up to that far off.
        out.append(b.fuse_inside(g, spec.capture_range).to_record())
    if rd is not None and abs(rd.wrench_s[5]) >= YAW_JAM_MZ:
        return out + [b.fuse_side(2, g[2], float(np.sign(rd.wrench_s[5])), JAM_SIDE_P, "yaw_jam").to_record()]
    return out + [b.fuse_stall(g, half, kind).to_record()]


@dataclass(frozen=True)
class ForceOptions:
    """The force policies' options (``--policy-option KEY=VALUE``)."""

    max_probes: int = 2
    """Probing presses at most after the first insertion or press (0 to 8;
    the two-camera paper corrects in two steps)."""
    fixed_yaw: bool = True
    """Fuse the fixed cameras' yaw reading into the belief (and start from
    vision-approach's turned target); false: their offset only."""
    face_probe: str | None = FACE_PROBE
    """The probe design a press that stalled on the face is followed by
    (``vfi.control.probe.PROBE_DESIGNS``), or none: the straight press's
    network reads every stall."""
    prior_floor: float = 0.1
    """Share (0 to 0.5) of the belief's prior spread evenly over
    +-prior_floor_mm and +-prior_floor_deg: errors of the wrist pose the
    default cell never showed (a knocked wrist camera, a plug off in the
    hand), so that a look far from the wrist pose is weighed, not gated out.
    0: the measured prior alone. Chosen on development seeds (docs/belief.md,
    "Limits"): default cell 161000-161019 the same 99 of 100 as 0; plug off in
    the hand and wrist camera knocked, 163000-163009, 31 of 40 against 13."""
    prior_floor_mm: float = 3.5
    """Lateral half-width of the prior's floor (mm, in (0, 5]): a wrist camera
    knocked by 1 mm / 0.5 deg put the looks up to 3.1 mm off the wrist pose
    (development seeds 156000-156009)."""
    prior_floor_deg: float = 3.0
    """Yaw half-width of the prior's floor (degrees, in (0, 10])."""

    @property
    def floor_half(self) -> tuple[float, float, float]:
        """The prior floor's half-widths (m, m, rad)."""
        return (self.prior_floor_mm * 1e-3, self.prior_floor_mm * 1e-3, float(np.radians(self.prior_floor_deg)))

    def __post_init__(self):
        if not 0 <= self.max_probes <= 8:
            raise InputError(f"--policy-option max_probes={self.max_probes}: must be an integer in [0, 8]")
        for key, lo, hi, closed in (("prior_floor", 0.0, 0.5, True), ("prior_floor_mm", 0.0, 5.0, False),
                                    ("prior_floor_deg", 0.0, 10.0, False)):
            v = getattr(self, key)
            if not (lo <= v <= hi if closed else lo < v <= hi):
                raise InputError(f"--policy-option {key}={v}: must be a number in {'[' if closed else '('}{lo:g}, {hi:g}]")
        if self.face_probe is not None and self.face_probe not in PROBE_DESIGNS:
            raise InputError(f"--policy-option face_probe={self.face_probe}: must be one of "
                             f"{', '.join(PROBE_DESIGNS)} or none")


class _ForcePolicy(Policy):
    uses_truth = False
    checkpoints = CHECKPOINTS
    Options = ForceOptions

    def __init__(self, options: ForceOptions | None = None):
        self.options = options or ForceOptions()
        self.coarse = VisionOnlyPolicy()
        self._nets: dict = {}

    @classmethod
    def from_options(cls, options: ForceOptions) -> _ForcePolicy:
        return cls(options)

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
        path = _face_checkpoint(socket, self.options.face_probe)
        return None if path is None else self._load(path)

    @classmethod
    def extra_checkpoints(cls, socket: str, options: ForceOptions) -> tuple[str, ...]:
        face = _face_checkpoint(socket, options.face_probe)
        return (force_checkpoint(socket),) + (() if face in (None, force_checkpoint(socket)) else (face,))

    def force_stage(self, ctx: EpisodeContext, est: steps.Estimate) -> PolicyOutcome:
        name = ctx.spec.name
        o = self.options
        stage = ForceStage(ctx.spec, self.net(name), self.face_net(name), o.face_probe or "straight",
                           noise_model(name), o.max_probes, o.prior_floor, o.floor_half)
        return steps.force_stage(ctx, est, stage)


def _face_checkpoint(socket: str, face_probe: str | None) -> str | None:
    """The face probe's network file for ``socket``, None where there is none."""
    if face_probe is None:
        return None
    path = force_checkpoint(socket, face_probe)
    return path if os.path.isfile(path) else None


class VisionForcePolicy(_ForcePolicy):
    """Coarse pose, approach correction, force-network corrections, insertion."""

    name = "vision-force"
    calib_files = (WRIST_FILE, STEREO_FILE)
    needs_approach_cameras = True

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self.coarse)
        if est.X_Ws is None:
            return steps.stopped(est)
        est = steps.approach(ctx, est, yaw=self.options.fixed_yaw)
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
