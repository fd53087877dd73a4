"""The cell as a policy sees it: an :class:`vfi.control.motion.Arm` plus
observations. Nothing here hands out simulator truth."""

from __future__ import annotations

import numpy as np

from tasks.panel_insert import CONTROL_FREQ, FLANGE_LINK, PanelInsertEnv
from vfi.control.controller import CartesianImpedanceController
from vfi.hardware import nominal_grasp, plug_com_from_tip
from vfi.observation import Observation

GRIPPER_CMD = 0.004


class CellArm:
    """Impedance-controlled arm with the plug tip (nominal grasp) as tool."""

    dt = 1.0 / CONTROL_FREQ

    def __init__(self, env: PanelInsertEnv):
        self._env = env  # private: policies hold a CellArm and must not reach the simulator
        self.ctrl: CartesianImpedanceController = env.agent.controller.controllers["arm"]
        spec = env.connector
        self.X_HT = nominal_grasp(spec)
        self.ctrl.set_tool(self.X_HT)
        # Payload from the data sheet: plug mass at the overmold centre.
        p_Pcom = np.array([0.0, 0.0, plug_com_from_tip(spec)])
        self.ctrl.set_payload(spec.plug_mass_kg, (self.X_HT @ np.r_[p_Pcom, 1.0])[:3])
        self.ctrl.hold_current()
        self.steps = 0
        self.on_step = None
        """Optional callback after every control step (video capture)."""

    def step(self, X_WD: np.ndarray) -> np.ndarray:
        a = np.concatenate([CartesianImpedanceController.action_from_pose(X_WD), [GRIPPER_CMD]])
        self._env.step(a)
        self.steps += 1
        if self.on_step is not None:
            self.on_step()
        return self._env.drain_ft()

    def tool_pose(self) -> np.ndarray:
        return self.ctrl.tool_pose()

    def tool_R_WF(self) -> np.ndarray:
        q = self._env.agent.robot._objs[0].get_qpos()
        return self.ctrl.model.frame_pose(q, FLANGE_LINK)[:3, :3]

    def set_stiffness(self, K, R_Wk=None):
        self.ctrl.set_stiffness(K, R_Wk)

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def observe(self, cameras=()) -> Observation:
        return self._env.observe(cameras)


