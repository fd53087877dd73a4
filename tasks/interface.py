"""The narrow arm the cell serves: step, tool pose, stiffness, observe, time.

A :class:`CellArm` holds no simulator object. It carries an integer handle;
the environment and its ManiSkill controller sit in this module's private
table. Trials and campaigns never hand it to a policy: the runner
(``vfi.eval.cell``) carries out a policy's commands on it, and the policy,
in a process of its own, drives a ``vfi.client.ClientArm`` over the cell
protocol. The component evaluations (``vfi eval pose``, ``vfi eval
approach``, ``vfi bench``, calibration) drive it directly.
"""

from __future__ import annotations

import itertools
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tasks.controller import CartesianImpedanceController
from tasks.panel_insert import CONTROL_FREQ, FLANGE_LINK, PanelInsertEnv
from vfi.hardware import nominal_grasp, plug_com_from_tip
from vfi.observation import Observation

GRIPPER_CMD = 0.004


@dataclass
class _Link:
    env: PanelInsertEnv
    ctrl: CartesianImpedanceController
    on_step: Callable[[int], None] | None = None


_LINKS: dict[int, _Link] = {}
_HANDLES = itertools.count()


class CellArm:
    """Impedance-controlled arm with the plug tip (nominal grasp) as tool.

    ``X_HT`` is the nominal grasp (the gripper drawing), ``steps`` the control
    steps taken since the arm was made, ``dt`` the control period."""

    __slots__ = ("_handle", "X_HT", "steps", "__weakref__")
    dt = 1.0 / CONTROL_FREQ

    def __init__(self, env: PanelInsertEnv):
        ctrl = env.agent.controller.controllers["arm"]
        self._handle = next(_HANDLES)
        _LINKS[self._handle] = _Link(env, ctrl)
        weakref.finalize(self, _LINKS.pop, self._handle, None)
        spec = env.connector
        self.X_HT = nominal_grasp(spec)
        ctrl.set_tool(self.X_HT)
        # Payload from the data sheet: plug mass at the overmold centre.
        p_Pcom = np.array([0.0, 0.0, plug_com_from_tip(spec)])
        ctrl.set_payload(spec.plug_mass_kg, (self.X_HT @ np.r_[p_Pcom, 1.0])[:3])
        ctrl.hold_current()
        self.steps = 0

    def step(self, X_WD: np.ndarray, gripper: float | None = None) -> np.ndarray:
        """Command the tool target for one control period (and the fingers'
        opening, None: hold the grasp); returns the raw F/T readings taken
        during it, (n, 6), in the sensor frame."""
        link = _LINKS[self._handle]
        a = np.concatenate([CartesianImpedanceController.action_from_pose(X_WD), [GRIPPER_CMD if gripper is None else gripper]])
        link.env.control_period(a)
        self.steps += 1
        if link.on_step is not None:
            link.on_step(self.steps)
        return link.env.drain_ft()

    def tool_pose(self) -> np.ndarray:
        """Tool pose from the joint encoders and the software's kinematic model."""
        return _LINKS[self._handle].ctrl.tool_pose()

    def joint_positions(self) -> np.ndarray:
        """The encoders' joint positions (9: seven arm joints, two fingers)."""
        return _LINKS[self._handle].ctrl.joint_positions()

    def tool_R_WF(self) -> np.ndarray:
        """Rotation of the F/T sensor frame in the world (kinematic model)."""
        link = _LINKS[self._handle]
        return link.ctrl.model.frame_pose(link.ctrl.joint_positions(), FLANGE_LINK)[:3, :3]

    def set_stiffness(self, K, R_Wk=None) -> None:
        """Diagonal impedance stiffness (6) in frame k (default world)."""
        _LINKS[self._handle].ctrl.set_stiffness(K, R_Wk)

    @property
    def t(self) -> float:
        """Time since the arm was made (simulated s)."""
        return self.steps * self.dt

    def observe(self, cameras=()) -> Observation:
        """Joint state, F/T reading and the named cameras' frames."""
        return _LINKS[self._handle].env.observe(cameras)


def on_arm_step(arm: CellArm, hook: Callable[[int], None] | None) -> None:
    """Call ``hook(steps)`` after every control step of ``arm`` (the runner's
    video capture); kept on the task side so a policy never holds it."""
    _LINKS[arm._handle].on_step = hook
