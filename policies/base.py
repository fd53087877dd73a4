"""The policy interface: what an episode-level strategy sees and returns.

A policy gets an :class:`EpisodeContext` (the narrow arm, the nominal cell, the
board drawing, the calibration directory) and never the simulator's truth:
nothing reachable from it by attribute is a simulator object or a truth-named
member (``tests/test_boundary.py`` walks it). The one sanctioned exception is
``oracle_X_Ws``, filled in by the runner only for the ``oracle`` policy and
marked as such in the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vfi.config import NominalCell
from vfi.connectors import ConnectorSpec
from vfi.paths import DEFAULT_FORCE_LIMIT


@dataclass
class EpisodeContext:
    arm: object
    """A :class:`vfi.control.motion.Arm` with ``observe()`` and ``t`` (the
    cell's ``tasks.interface.CellArm``, or a test double)."""
    spec: ConnectorSpec
    """Nominal data of the plug/socket type."""
    cell: NominalCell
    """The cell as its drawings give it (nominal panel pose, fixture tolerances)."""
    X_panel_s_cad: list[np.ndarray]
    """CAD pose of every port in the panel frame (the board drawing)."""
    port_types: list[str]
    """CAD port types, left to right (the board drawing)."""
    calib_dir: str | None = None
    """Directory of the calibration files the runner checked (provenance, cell,
    schema) before the episode; None asks for the data-sheet ablation."""
    force_limit: float = DEFAULT_FORCE_LIMIT
    """Wrench bound that stops a motion (N)."""
    oracle_X_Ws: np.ndarray | None = None
    """True target socket pose: set for the oracle policy only."""


@dataclass
class PolicyOutcome:
    X_Ws_est: np.ndarray | None
    """The socket pose the policy inserted at (its estimate)."""
    t_detect_s: float = 0.0
    """Wall-clock time of perception (s)."""
    t_insert_s: float = 0.0
    """Simulated time from having the pose to the end of insertion (s)."""
    attempts: int = 1
    peak_force_n: float = 0.0
    failure: str | None = None
    """Why the policy stopped early, or None."""
    extra: dict = field(default_factory=dict)


class Policy(Protocol):
    name: str

    def run(self, ctx: EpisodeContext) -> PolicyOutcome: ...
