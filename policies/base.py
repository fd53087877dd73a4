"""The policy interface: what an episode-level strategy sees and returns.

A policy gets an :class:`EpisodeContext` (the narrow arm, the nominal cell, the
board drawing, the calibration the runner read) and never the simulator's truth:
nothing reachable from it by attribute is a simulator object or a truth-named
member (``tests/test_boundary.py`` walks it). The one sanctioned exception is
``oracle_X_Ws``, filled in by the runner only for the ``oracle`` policy and
marked as such in the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vfi.cell_calibration import CellCalibration
from vfi.config import NominalCell
from vfi.connectors import ConnectorSpec
from vfi.paths import DEFAULT_FORCE_LIMIT, STEREO_FILE, WRIST_FILE

CALIB_FILES = (WRIST_FILE, STEREO_FILE)
"""The calibration files a policy may declare (those with a loader the runner checks them with)."""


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
    calibration: CellCalibration = field(default_factory=CellCalibration.nominal)
    """The calibration files the policy declares (:attr:`Policy.calib_files`),
    checked (provenance, cell, schema) and read by the runner before the run;
    the data-sheet values for ``--calib-dir none``. A policy reads no file."""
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


class Policy:
    """What a policy is: ``run(ctx)``, and what it needs, declared on its class
    for the runner to check before anything is built. The declarations are
    checked when a subclass is made (a TypeError naming the class and the
    declaration); a user's class that does not derive from this one is
    given it when it is loaded (``policies.policy_class``)."""

    name: str = ""
    """The policy's name in messages (the records name it as given)."""
    uses_truth: bool = False
    """Told the true target pose by the runner (the oracle); its records say so."""
    calib_files: tuple[str, ...] = ()
    """Calibration files it needs (of :data:`CALIB_FILES`): the runner checks
    and reads them, and the policy gets their content as
    ``ctx.calibration`` (:class:`~vfi.cell_calibration.CellCalibration`)."""
    checkpoints: tuple[str, ...] = ()
    """Model files it loads for every socket type."""
    needs_approach_cameras: bool = False
    """It needs the cell's two fixed cameras."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        check_declarations(cls)

    def extra_checkpoints(self, socket: str) -> tuple[str, ...]:
        """Model files it loads for ``socket`` beyond :attr:`checkpoints`."""
        return ()

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        raise NotImplementedError(f"{type(self).__name__} has no run(ctx)")


def check_declarations(cls: type) -> None:
    """A TypeError naming ``cls`` and the declaration that is not of its kind."""
    def bad(attr: str, want: str):
        return TypeError(f"policy class {cls.__module__}.{cls.__qualname__}: {attr} must be {want}, "
                         f"not {getattr(cls, attr)!r}")

    if not isinstance(cls.name, str):
        raise bad("name", "a string")
    for attr in ("uses_truth", "needs_approach_cameras"):
        if not isinstance(getattr(cls, attr), bool):
            raise bad(attr, "True or False")
    for attr in ("calib_files", "checkpoints"):
        v = getattr(cls, attr)
        if not isinstance(v, tuple) or not all(isinstance(x, str) for x in v):
            raise bad(attr, "a tuple of strings")
    unknown = [f for f in cls.calib_files if f not in CALIB_FILES]
    if unknown:
        raise bad("calib_files", f"a tuple of {' or '.join(CALIB_FILES)}")
