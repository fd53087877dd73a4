"""Episode-level strategies, one small explicit registry (LeRobot style)."""

from __future__ import annotations

from policies.approach import VisionApproachPolicy
from policies.base import EpisodeContext, Policy, PolicyOutcome
from policies.bounds import BlindPolicy, OraclePolicy
from policies.force import SpiralPolicy, VisionForcePolicy, WristForcePolicy
from policies.vision import VisionOnlyPolicy

POLICIES: dict[str, type] = {"oracle": OraclePolicy, "blind": BlindPolicy, "vision-only": VisionOnlyPolicy,
                             "vision-approach": VisionApproachPolicy, "vision-force": VisionForcePolicy,
                             "wrist-force": WristForcePolicy, "spiral": SpiralPolicy}


def make_policy(name: str) -> Policy:
    try:
        return POLICIES[name]()
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; known policies: {', '.join(sorted(POLICIES))}") from None


__all__ = ["POLICIES", "EpisodeContext", "Policy", "PolicyOutcome", "make_policy"]
