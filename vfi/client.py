"""The policy's side of the cell: the arm a policy drives over the cell
protocol (:mod:`vfi.protocol`), and the policy host, the process policies run in.

The host is a fresh interpreter (``python -m vfi.client FD``) started by the
runner (:mod:`vfi.eval.cell`) before it builds any environment; it imports
no simulator and no ``tasks`` module, and all it ever receives are protocol
messages on its one connection. It lives as long as the runner's process
(a trial, a campaign worker) and makes a fresh policy object for every
episode; it exits when the runner's end of the connection closes.
"""

from __future__ import annotations

import sys
import traceback

import numpy as np

from vfi.control.motion import Guard, GuardRun
from vfi.observation import Observation
from vfi.protocol import (
    Ack,
    ArmState,
    Done,
    EpisodeStart,
    Failed,
    Guarded,
    GuardStopped,
    Link,
    Load,
    Loaded,
    Observe,
    SetStiffness,
    Step,
    Stepped,
    SteppedMany,
    Steps,
)


class ClientArm:
    """The :class:`vfi.control.motion.Arm` of a policy process: every command
    one round trip to the cell. The tool pose, the F/T frame and the clock are
    those the cell sent with its last reply (the arm does not move between
    control periods), so reading them costs no round trip."""

    def __init__(self, link: Link, dt: float, state: ArmState):
        self._link = link
        self.dt = dt
        self._state = state

    def step(self, X_WD: np.ndarray, gripper: float | None = None) -> np.ndarray:
        """Command the tool target for one control period; returns the raw F/T
        samples taken during it, (n, 6), in the sensor frame."""
        r = self._link.ask(Step(np.asarray(X_WD, float), gripper), Stepped)
        self._state = r.state
        return r.ft

    def step_many(self, X_WDs: list[np.ndarray], gripper: float | None = None) -> list[np.ndarray]:
        """:meth:`step` through each of ``X_WDs`` in turn, in one round trip;
        each period's F/T samples."""
        if len(X_WDs) == 0:
            return []
        r = self._link.ask(Steps(np.asarray(X_WDs, float), gripper), SteppedMany)
        self._state = r.state
        return r.ft

    def guarded(self, X_WDs: list[np.ndarray], guard: Guard) -> GuardRun:
        """A guarded trajectory (:func:`vfi.control.motion.guarded`) in one
        round trip: the cell's controller checks ``guard`` after every period."""
        r = self._link.ask(Guarded(np.asarray(X_WDs, float), guard), GuardStopped)
        self._state = r.state
        return r.run

    def tool_pose(self) -> np.ndarray:
        """Tool pose from the joint encoders and the kinematic model."""
        return self._state.X_WT.copy()

    def tool_R_WF(self) -> np.ndarray:
        """Rotation of the F/T sensor frame in the world (kinematic model)."""
        return self._state.R_WF.copy()

    def joint_positions(self) -> np.ndarray:
        """The encoders' joint positions (9)."""
        return self._state.q.copy()

    def set_stiffness(self, K, R_Wk=None) -> None:
        """Diagonal impedance stiffness (6) in frame k (default world)."""
        self._link.ask(SetStiffness(np.asarray(K, float), None if R_Wk is None else np.asarray(R_Wk, float)), Ack)

    @property
    def t(self) -> float:
        """Time since the episode's arm was made (simulated s)."""
        return self._state.t

    def observe(self, cameras=()) -> Observation:
        """Joint state, F/T reading and the named cameras' frames."""
        return self._link.ask(Observe(list(cameras)), Observation)


def episode_context(link: Link, start: EpisodeStart):
    """The policy's :class:`~policies.base.EpisodeContext`, made from what the cell sent."""
    from policies.base import EpisodeContext
    from vfi.config import NominalCell
    from vfi.connectors import spec_from_data

    cell = dict(start.cell, panel_xyz=tuple(start.cell["panel_xyz"]))
    return EpisodeContext(arm=ClientArm(link, start.dt, start.state), spec=spec_from_data(start.connector, "EpisodeStart.connector"),
                          cell=NominalCell(**cell), X_panel_s_cad=list(start.X_panel_s_cad),
                          port_types=list(start.port_types), calibration=start.calibration,
                          force_limit=start.force_limit, oracle_X_Ws=start.oracle_X_Ws)


def _episode(link: Link, policy, start: EpisodeStart) -> Done:
    out = policy.run(episode_context(link, start))
    return Done(X_Ws_est=out.X_Ws_est, t_detect_s=out.t_detect_s, t_insert_s=out.t_insert_s, attempts=out.attempts,
                peak_force_n=out.peak_force_n, failure=out.failure, extra=out.extra)


def serve(link: Link) -> None:
    """The host's loop: for each :class:`Load`, a fresh policy, then its
    episode (:class:`EpisodeStart` to :class:`Done`, or :class:`Failed` with
    the traceback if the policy raised); until the runner closes the link."""
    from policies import policy_class

    while True:
        try:
            msg = link.recv()
        except EOFError:
            return
        if not isinstance(msg, Load):
            link.send(Failed(f"policy host: expected Load, got {type(msg).__name__}"))
            continue
        sys.path.extend(p for p in msg.path if p not in sys.path)
        try:
            cls = policy_class(msg.policy)
            policy = cls.from_options(cls.Options(**msg.options))
        except Exception:
            link.send(Failed(traceback.format_exc()))
            continue
        link.send(Loaded(name=cls.name or msg.policy, uses_truth=cls.uses_truth))
        try:
            start = link.recv()
        except EOFError:
            return
        try:
            link.send(_episode(link, policy, start))
        except Exception:
            link.send(Failed(traceback.format_exc()))


def main(argv: list[str] | None = None) -> None:
    import signal
    from multiprocessing.connection import Connection

    import torch

    fd = int((sys.argv[1:] if argv is None else argv)[0])
    # Ctrl-C reaches the whole process group: the runner handles it, and this
    # process ends when the runner's end of the link closes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One torch thread, as in every process an episode runs in: the thread
    # count changes the detector's float sums and, through RANSAC, a pose.
    torch.set_num_threads(1)
    serve(Link(Connection(fd)))


if __name__ == "__main__":
    main()
