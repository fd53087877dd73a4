"""The two policies that bound every result: oracle (true pose) and blind
(nominal pose). Both move to the pre-insertion pose (0, 0, dz) in the socket
frame and insert compliantly with no search (Zhang et al., III-C)."""

from __future__ import annotations

import numpy as np

from policies.base import EpisodeContext, Policy, PolicyOutcome
from vfi.control.motion import ForceWatch, insert_compliant, move_linear, pre_insertion_pose, tare

PRE_INSERTION_DZ = 0.01
"""Delta z_0 of Zhang et al.'s pre-insertion pose (m)."""
INSERT_SPEED = 0.01
"""Insertion speed along the socket axis (m/s)."""
MAX_REPRESS = 2
"""Re-seats allowed when the plug stalls short of depth (same pose, no search)."""


def insert_at(ctx: EpisodeContext, X_Ws: np.ndarray) -> PolicyOutcome:
    """Pre-insertion pose, tare, compliant insertion; shared by policies."""
    arm = ctx.arm
    t0 = arm.t
    watch = ForceWatch(np.zeros(6), ctx.force_limit)
    r = move_linear(arm, pre_insertion_pose(X_Ws, PRE_INSERTION_DZ + 0.03))
    if r.ok:
        watch = ForceWatch(tare(arm), ctx.force_limit)
        r = move_linear(arm, pre_insertion_pose(X_Ws, PRE_INSERTION_DZ), speed=0.05, watch=watch)
    if r.ok:
        r = insert_compliant(arm, X_Ws, PRE_INSERTION_DZ, ctx.spec.insertion_depth, INSERT_SPEED, watch,
                             max_repress=MAX_REPRESS)
    return PolicyOutcome(X_Ws, t_insert_s=arm.t - t0, attempts=r.attempts, peak_force_n=watch.peak, failure=r.reason)


class OraclePolicy(Policy):
    """Upper bound: inserts at the true socket pose (sanctioned truth)."""

    name = "oracle"
    uses_truth = True

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        if ctx.oracle_X_Ws is None:
            raise ValueError("the oracle policy needs the runner's true socket pose")
        return insert_at(ctx, ctx.oracle_X_Ws)


class BlindPolicy(Policy):
    """Lower bound: inserts at the nominal pose of the target-type port
    (leftmost of that type on the drawing)."""

    name = "blind"
    uses_truth = False

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        i = ctx.port_types.index(ctx.spec.name)
        return insert_at(ctx, ctx.cell.X_W_panel_nominal() @ ctx.X_panel_s_cad[i])
