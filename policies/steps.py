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
    extra: dict = field(default_factory=dict)
    """What the steps recorded."""


def coarse_pose(ctx: EpisodeContext, locator) -> Estimate:
    """The wrist camera's look: ``locator.locate(ctx)`` (a
    ``policies.vision.VisionOnlyPolicy``, which holds the loaded models)."""
    X_Ws, t_detect, failure, extra = locator.locate(ctx)
    return Estimate(X_Ws, t_detect, failure, extra=extra, X_Ws_coarse=X_Ws)


def approach(ctx: EpisodeContext, est: Estimate, acquisitions: int = 3, max_iters: int = 3) -> Estimate:
    """The approach correction from ``est``: the target moves to where the
    looks measured the socket; a failed look corrects nothing (never a
    guess) and leaves ``est``'s pose; the record says which. No look is
    taken where the calibration's zero for the type scattered more than the
    type's capture range (`TaughtZero.scatter_mm`): a correction cannot be
    surer than the zero it is measured from (USB-C: docs/approach.md, "What limits it")."""
    from policies.approach import approach_step, corrected_target, fixed_cameras

    cams, G, zero = fixed_cameras(ctx)
    scatter = None if zero is None or G is None else zero.scatter_mm(G)
    if scatter is not None and scatter > 1e3 * min(ctx.spec.capture_range):
        extra = dict(est.extra, approach_failure=f"zero_scatter_{scatter:.2f}mm", approach_looks=0, approach_E_mm=[],
                     approach_X_WT=None)
        return replace(est, extra=extra)
    res = approach_step(ctx, est.X_Ws, cams, G, zero, acquisitions, max_iters)
    E = [e.E_W for e in res.estimates if e.E_W is not None]
    extra = dict(est.extra, approach_failure=res.failure, approach_looks=len(res.estimates),
                 approach_E_mm=[[float(v) * 1e3 for v in e] for e in E],
                 approach_X_WT=res.X_WT_final.tolist() if res.measured else None)
    if not res.measured:
        if res.failure is None:
            extra["approach_failure"] = "no_look_measured"
        return replace(est, t_detect_s=est.t_detect_s + res.wall_s, extra=extra)
    last = res.estimates[-1]
    X_look = None if last.E_W is None else corrected_target(
        res.X_Ws_corrected, pre_insertion_pose(res.X_Ws_corrected, APPROACH_DZ), res.X_WT_final, last.E_W)
    return replace(est, X_Ws=res.X_Ws_corrected, t_detect_s=est.t_detect_s + res.wall_s, source="approach",
                   extra=extra, X_Ws_look=X_look)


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
