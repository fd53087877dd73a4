"""The steps a policy is made of, one call each, so that a policy's ``run``
reads as its recipe:

- :func:`coarse_pose`: Zhang et al.'s wrist RGB-D look (detector, 6-D pose,
  the second look at a flagged yaw); ``policies.vision``.
- :func:`approach`: the two-camera paper's approach correction from the
  fixed cameras; ``policies.approach``.
- :func:`insert`: pre-insertion pose, tare, compliant insertion (Zhang et
  al., III-C); ``policies.bounds``.
- :func:`force_stage`: the two-camera paper's force stage, presses and
  network corrections, then the insertion; ``policies.force``.
- :func:`spiral`: the classic spiral search under a light press, then the
  insertion; ``policies.force``.

The perception steps hand on an :class:`Estimate`; the insertion steps end
the episode with a ``PolicyOutcome``, to which :func:`finish` adds what
perception took and recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from policies.base import EpisodeContext, PolicyOutcome
from vfi.control.motion import pre_insertion_pose
from vfi.geometry import make_pose, rot_z
from vfi.paths import APPROACH_DZ


@dataclass(frozen=True)
class Estimate:
    """Where the perception steps put the target socket."""

    X_Ws: np.ndarray | None
    """The socket pose the next step starts from; None: perception failed."""
    t_detect_s: float
    """Wall-clock time of perception so far (s)."""
    failure: str | None = None
    """Why perception found no pose."""
    source: str = "coarse"
    """Which step measured ``X_Ws``: ``coarse`` or ``approach``."""
    X_Ws_coarse: np.ndarray | None = None
    """The wrist camera's pose: the frame the force stage's belief lives in."""
    X_Ws_look: np.ndarray | None = None
    """Where the approach's last look measured the socket (the hover moved by
    its E, which the paper's rule leaves uncorrected inside the chamfer);
    None without a look that measured."""
    yaw_look: tuple[float, float] | None = None
    """The fixed cameras' reading of the socket's yaw against the coarse
    pose and its standard error (rad; `vfi.perception.approach_yaw`), where
    a look read it and the wrist pose found it plausible; ``X_Ws`` is then
    turned by its fusion with the wrist pose's yaw."""
    extra: dict = field(default_factory=dict)
    """What the steps recorded."""


def coarse_pose(ctx: EpisodeContext, locator) -> Estimate:
    """The wrist camera's look: ``locator.locate(ctx)`` (a
    ``policies.vision.VisionOnlyPolicy``, which holds the loaded models)."""
    X_Ws, t_detect, failure, extra = locator.locate(ctx)
    return Estimate(X_Ws, t_detect, failure, extra=extra, X_Ws_coarse=X_Ws)


YAW_GATE_P = 1e-3
"""A fixed-camera yaw reading whose squared distance to the wrist pose's
yaw (in their combined sigmas) lies beyond the chi-square quantile of this
tail is rejected."""


def fused_yaw(psi: float, sigma: float, sigma_wrist: float) -> tuple[float, float, float]:
    """The fixed cameras' yaw reading ``psi`` (rad, against the coarse
    pose, whose own error has the measured sigma ``sigma_wrist``) fused
    with the coarse pose's yaw by their variances: (turn to apply, its
    sigma, the reading's squared Mahalanobis distance)."""
    w = sigma_wrist**2 / (sigma_wrist**2 + sigma**2)
    return psi * w, float(np.sqrt(w) * sigma), psi**2 / (sigma_wrist**2 + sigma**2)


def _look_yaw(ctx: EpisodeContext, estimates: list) -> tuple[tuple[float, float] | None, float, dict]:
    """The last look's fixed-camera yaw, gated against the wrist pose's
    measured yaw spread: (reading (rad, rad) or None, turn to apply (rad),
    what the record says of it)."""
    from scipy.stats import chi2

    from policies.noise import noise_model

    yaws = [e.yaw for e in estimates if e.yaw is not None]
    if not yaws or yaws[-1].yaw_deg is None:
        return None, 0.0, dict(approach_yaw=None, approach_yaw_reason=yaws[-1].failure if yaws else "no_look")
    y = yaws[-1]
    psi, sig = np.radians(y.yaw_deg), np.radians(y.sigma_deg)
    turn, sig_f, d2 = fused_yaw(psi, sig, noise_model(ctx.spec.name).wrist[2])
    rec = dict(approach_yaw=dict(z_deg=round(y.yaw_deg, 4), sigma_deg=round(y.sigma_deg, 4), rims=y.rims,
                                 d2=round(float(d2), 3)))
    if d2 > chi2.ppf(1 - YAW_GATE_P, 1):
        rec["approach_yaw_reason"] = "implausible_to_the_wrist_pose"
        return None, 0.0, rec
    rec["approach_yaw"]["turn_deg"] = round(float(np.degrees(turn)), 4)
    return (float(psi), float(sig)), float(turn), rec


def approach(ctx: EpisodeContext, est: Estimate, acquisitions: int = 3, max_iters: int = 3,
             yaw: bool = True) -> Estimate:
    """The approach correction from ``est``: the target moves to where the
    looks measured the socket; a failed look corrects nothing (never a
    guess) and leaves ``est``'s pose; the record says which. Where the
    calibration's zero for the type scattered more than the type's capture
    range (`TaughtZero.scatter_mm`) the offset is not corrected (a
    correction cannot be surer than the zero it is measured from; USB-C
    with the ``ccir`` cameras: docs/approach.md, "What limits it"): one look
    is taken for the yaw alone. With ``yaw``, the target turns by the last
    look's fixed-camera yaw fused with the wrist pose's (`fused_yaw`, gated)."""
    from policies.approach import approach_step, corrected_target, fixed_cameras

    cams, G, zero = fixed_cameras(ctx)
    scatter = None if zero is None or G is None else zero.scatter_mm(G)
    if scatter is not None and scatter > 1e3 * min(ctx.spec.capture_range):
        extra = dict(est.extra, approach_failure=f"zero_scatter_{scatter:.2f}mm", approach_looks=0, approach_E_mm=[],
                     approach_X_WT=None)
        if not yaw:
            return replace(est, extra=extra)
        res = approach_step(ctx, est.X_Ws, cams, G, zero, acquisitions, 0)
        reading, turn, yrec = _look_yaw(ctx, res.estimates)
        extra.update(yrec, approach_looks=len(res.estimates))
        X = est.X_Ws @ make_pose(rot_z(turn))
        return replace(est, X_Ws=X, yaw_look=reading, t_detect_s=est.t_detect_s + res.wall_s, extra=extra)
    res = approach_step(ctx, est.X_Ws, cams, G, zero, acquisitions, max_iters)
    E = [e.E_W for e in res.estimates if e.E_W is not None]
    extra = dict(est.extra, approach_failure=res.failure, approach_looks=len(res.estimates),
                 approach_E_mm=[[float(v) * 1e3 for v in e] for e in E],
                 approach_X_WT=res.X_WT_final.tolist() if res.measured else None)
    if not res.measured:
        if res.failure is None:
            extra["approach_failure"] = "no_look_measured"
        return replace(est, t_detect_s=est.t_detect_s + res.wall_s, extra=extra)
    reading, turn = None, 0.0
    if yaw:
        reading, turn, yrec = _look_yaw(ctx, res.estimates)
        extra.update(yrec)
    last = res.estimates[-1]
    X_look = None if last.E_W is None else corrected_target(
        res.X_Ws_corrected, pre_insertion_pose(res.X_Ws_corrected, APPROACH_DZ), res.X_WT_final, last.E_W)
    return replace(est, X_Ws=res.X_Ws_corrected @ make_pose(rot_z(turn)), t_detect_s=est.t_detect_s + res.wall_s,
                   source="approach", extra=extra, X_Ws_look=X_look, yaw_look=reading)


def insert(ctx: EpisodeContext, est: Estimate) -> PolicyOutcome:
    """The compliant insertion at ``est``'s pose, no search."""
    from policies.bounds import insert_at

    return insert_at(ctx, est.X_Ws)


def force_stage(ctx: EpisodeContext, est: Estimate, stage) -> PolicyOutcome:
    """The belief over the socket from the wrist pose and the approach's
    look, then the insertion where it is sure, presses and probes where it
    is not (``policies.force.belief_insert`` with a ``ForceStage``)."""
    from policies.force import belief_insert

    return belief_insert(ctx, est, stage)


def spiral(ctx: EpisodeContext, est: Estimate) -> PolicyOutcome:
    """The spiral search from ``est``'s pose, then the insertion where the
    plug dropped in (``policies.force.spiral_insert``)."""
    from policies.force import spiral_insert

    out = spiral_insert(ctx, est.X_Ws)
    out.extra = dict(spiral_start=est.source, **out.extra)
    return out


def stopped(est: Estimate) -> PolicyOutcome:
    """The episode's end where perception found no pose."""
    return PolicyOutcome(None, t_detect_s=est.t_detect_s, failure=est.failure, extra=est.extra)


def finish(out: PolicyOutcome, est: Estimate) -> PolicyOutcome:
    """``out`` with perception's time and record."""
    out.t_detect_s = est.t_detect_s
    out.extra = dict(est.extra, **out.extra)
    return out
