"""The cell as a server: the runner's side of the cell protocol.

A policy runs in the policy host (:mod:`vfi.client`), a fresh interpreter
this module starts, once per runner process (a trial, a campaign worker),
before that process builds an environment, and closes when it exits. For
each episode the runner sends :class:`~vfi.protocol.Load` (the host makes a
fresh policy), then :class:`~vfi.protocol.EpisodeStart`, and carries out the
policy's commands on the cell's arm (``tasks.interface.CellArm``) until the
policy's :class:`~vfi.protocol.Done`. Only protocol messages cross: the
environment, the arm and the truth stay in this process.
"""

from __future__ import annotations

import atexit
import json
import os
import socket
import subprocess
import sys
from collections.abc import Callable
from multiprocessing.connection import Connection

from vfi.control.motion import run_guarded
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
    ProtocolError,
    SetStiffness,
    Step,
    Stepped,
    SteppedMany,
    Steps,
)

_BOOT = "import json, sys; sys.path[:] = json.loads(sys.argv[2]); from vfi.client import main; main(sys.argv[1:2])"
"""The host's first line: this process's module path (so that it imports the
same vfi and the same user modules), then the client; nothing of the
working directory's is imported before the path is set."""


class PolicyError(RuntimeError):
    """The policy raised in its process (the message holds its traceback)."""


def arm_state(arm) -> ArmState:
    return ArmState(t=arm.t, q=arm.joint_positions(), X_WT=arm.tool_pose(), R_WF=arm.tool_R_WF())


class PolicyHost:
    """One policy host process and its link."""

    def __init__(self):
        ours, theirs = socket.socketpair()
        self.proc = subprocess.Popen([sys.executable, "-c", _BOOT, str(theirs.fileno()), json.dumps(sys.path)],
                                     pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        theirs.close()
        self.link = Link(Connection(ours.detach()))

    def _ended(self) -> RuntimeError:
        return RuntimeError(f"the policy process {self.proc.pid} ended (exit status {self.proc.wait()})")

    def _send(self, msg) -> None:
        try:
            self.link.send(msg)
        except (BrokenPipeError, ConnectionError):
            raise self._ended() from None

    def _recv(self):
        try:
            return self.link.recv()
        except (EOFError, ConnectionError):
            raise self._ended() from None

    def run(self, policy: str, options: dict, arm, start: Callable[[bool], EpisodeStart]) -> tuple[Done, bool]:
        """One episode of ``policy`` made with ``options`` (its ``Options``'
        fields, checked by the runner) on ``arm``: ``start(uses_truth)``
        makes the episode's first message once the host has loaded the
        class. Returns the policy's :class:`Done` and whether the class uses truth."""
        self._send(Load(policy, list(sys.path), dict(options)))
        loaded = self._recv()
        if isinstance(loaded, Failed):
            raise PolicyError(f"the policy host could not make --policy {policy}:\n{loaded.error}")
        if not isinstance(loaded, Loaded):
            raise ProtocolError(f"Load answered by {type(loaded).__name__}")
        self._send(start(loaded.uses_truth))
        while True:
            msg = self._recv()
            if isinstance(msg, Step):
                ft = arm.step(msg.X_WD, msg.gripper)
                self._send(Stepped(ft=ft, state=arm_state(arm)))
            elif isinstance(msg, Steps):
                fts = [arm.step(X, msg.gripper) for X in msg.X_WDs]
                self._send(SteppedMany(ft=fts, state=arm_state(arm)))
            elif isinstance(msg, Guarded):
                run = run_guarded(arm, list(msg.X_WDs), msg.guard)
                self._send(GuardStopped(run=run, state=arm_state(arm)))
            elif isinstance(msg, Observe):
                self._send(arm.observe(tuple(msg.cameras)))
            elif isinstance(msg, SetStiffness):
                arm.set_stiffness(msg.K, msg.R_Wk)
                self._send(Ack())
            elif isinstance(msg, Done):
                return msg, loaded.uses_truth
            elif isinstance(msg, Failed):
                raise PolicyError(f"--policy {policy} raised in its process:\n{msg.error}")
            else:
                raise ProtocolError(f"the policy sent {type(msg).__name__}, which is no command")

    def close(self) -> None:
        """Close the link (the host exits on it) and reap the process."""
        self.link.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


_HOST: PolicyHost | None = None
_HOST_PID: int | None = None


def policy_host() -> PolicyHost:
    """This process's policy host, started on first use (call it before
    building an environment: the host's imports then overlap the build)."""
    global _HOST, _HOST_PID
    if _HOST is None or _HOST_PID != os.getpid() or _HOST.proc.poll() is not None:
        _HOST, _HOST_PID = PolicyHost(), os.getpid()
        atexit.register(_HOST.close)
    return _HOST
