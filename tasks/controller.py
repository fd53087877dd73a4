"""The Cartesian impedance law wrapped as a ManiSkill controller.

Thin: at the first simulation substep of each control period it evaluates the
law's configuration-dependent terms with pinocchio
(:func:`vfi.control.impedance.impedance_terms`); every substep reads q, dq from
the articulation, closes the loop with those terms held
(:func:`vfi.control.impedance.held_impedance_torque`) and writes joint torques
(drives of the arm joints have zero stiffness and damping). The loop runs at
the simulation rate (500 Hz): the law is stable at 500 Hz and 1 kHz, marginal
at 250 Hz (docs/cell.md). CPU simulation only (one environment).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from gymnasium import spaces
from mani_skill.agents.controllers.base_controller import BaseController, ControllerConfig

from vfi.control.impedance import ImpedanceTerms, held_impedance_torque, impedance_terms, pose_error_twist, stiffness_sqrt
from vfi.control.robot_model import ARM_DOF, HOME_Q, TAU_MAX, PandaModel
from vfi.geometry import R_to_rotvec, make_pose, rotvec_to_R


class CartesianImpedanceController(BaseController):
    """Action: target pose of the tool frame in the world, [p (m); rotvec (rad)]."""

    config: CartesianImpedanceControllerConfig
    sets_target_qpos = False
    sets_target_qvel = False

    def _initialize_action_space(self):
        lo = np.array([-2, -2, -1, -4, -4, -4], np.float32)
        self.single_action_space = spaces.Box(lo, -lo, dtype=np.float32)
        self.model = PandaModel()
        self.K = np.asarray(self.config.stiffness, float).copy()
        self.zeta = self.config.damping_ratio
        self.q_null = np.asarray(self.config.q_null, float)
        self.q_offset = np.zeros(len(self.config.joint_names) + 2)
        self.X_WD: np.ndarray | None = None
        self.v_d = np.zeros(6)
        self._X_from = None
        self._k = 0
        self._terms: ImpedanceTerms | None = None
        self._px = self.articulation._objs[0]

    @property
    def K(self) -> np.ndarray:
        """Stiffness, diagonal (6) or 6x6 in world axes; its square root for the
        damping is computed when it is set, not at every simulation step."""
        return self._K

    @K.setter
    def K(self, K: np.ndarray) -> None:
        self._K = np.diag(K) if np.ndim(K) == 1 else np.asarray(K)
        self._K_sqrt = stiffness_sqrt(K)
        self._terms = None

    def set_drive_property(self):
        for joint in self.joints:
            joint.set_drive_properties(0.0, 0.0, force_limit=1e3, mode="force")
            joint.set_friction(0.0)

    # -- runtime settings used by the motion primitives --------------------
    def set_tool(self, X_HT: np.ndarray) -> None:
        """Controlled point/frame relative to the hand (e.g. the plug tip)."""
        self.model.set_tool(X_HT)
        self._terms = None

    def set_payload(self, mass: float, p_Hcom: np.ndarray) -> None:
        self.model.set_payload(mass, p_Hcom)
        self._terms = None

    def set_stiffness(self, K: np.ndarray, R_Wk: np.ndarray | None = None) -> None:
        """Diagonal stiffness K (6) given in frame k (default world axes)."""
        K = np.diag(np.asarray(K, float))
        if R_Wk is not None:
            A = np.zeros((6, 6))
            A[:3, :3] = A[3:, 3:] = R_Wk
            K = A @ K @ A.T
        self.K = K

    def tool_pose(self) -> np.ndarray:
        return self.model.tool_pose(self.joint_positions())

    def joint_positions(self) -> np.ndarray:
        """The encoders' reading: the true joint angles plus the cell's joint
        zero offsets (``CellConfig.arm_joint_offset_deg``), what the software's
        kinematic model is fed."""
        return self._px.get_qpos() + self.q_offset

    def reset(self):
        self.X_WD = None
        self.v_d = np.zeros(6)
        self._X_from = None
        self._k = 0
        self._terms = None

    def set_action(self, action):
        a = np.asarray(action, float).reshape(-1)[:6]
        X_new = make_pose(rotvec_to_R(a[3:]), a[:3])
        # The target moves continuously from the last one to the new one over
        # the control period, with its feed-forward twist: damping then acts on
        # the velocity error only, so a steady move neither lags nor, through
        # the inertia-coupled damping matrix, pushes sideways.
        self._X_from = X_new if self.X_WD is None else self.X_WD
        self._twist = pose_error_twist(self._X_from, X_new)
        self.v_d = self._twist * self.control_freq
        self._X_to = X_new
        self._k = 0

    def hold_current(self) -> np.ndarray:
        """Target the current tool pose (no jump at switch-on); returns it."""
        self.X_WD = self.tool_pose()
        self.v_d = np.zeros(6)
        self._X_from = None
        return self.X_WD

    def before_simulation_step(self):
        q = self.joint_positions()
        dq = self._px.get_qvel()
        if self.X_WD is None:
            self.X_WD = self.model.tool_pose(q)
        if self._X_from is not None:
            self._k = min(self._k + 1, self._sim_steps)
        # The model's terms once per control period (its first substep):
        # they move with the configuration, which a period barely changes.
        if self._terms is None or self._k <= 1:
            st = self.model.state(q, dq)
            self._terms = impedance_terms(st.J, st.M, st.h, q[:ARM_DOF], self._K_sqrt, self.zeta)
            X_from = self.X_WD if self._X_from is None else self._X_from
            self._e_from = pose_error_twist(st.X_WT, X_from)
        # The target's error moves along the period's twist (rotation vectors
        # added: first order, the twist being a period's small step).
        e_0 = self._e_from if self._X_from is None else self._e_from + (self._k / self._sim_steps) * self._twist
        if self._X_from is not None and self._k == self._sim_steps:
            self.X_WD = self._X_to
        tau = held_impedance_torque(self._terms, e_0, q[:ARM_DOF], dq[:ARM_DOF], self._K, self.q_null,
                                    k_null=self.config.k_null, tau_max=TAU_MAX, v_d=self.v_d)
        qf = np.zeros(len(q))
        qf[:ARM_DOF] = tau
        self._px.set_qf(qf)

    @staticmethod
    def action_from_pose(X_WD: np.ndarray) -> np.ndarray:
        return np.concatenate([X_WD[:3, 3], R_to_rotvec(X_WD[:3, :3])])


@dataclass
class CartesianImpedanceControllerConfig(ControllerConfig):
    stiffness: tuple = (2000.0, 2000.0, 2000.0, 60.0, 60.0, 60.0)
    """Diagonal stiffness [N/m x3, N m/rad x3] in world axes."""
    damping_ratio: float = 1.0
    """zeta of the inertia-scaled damping."""
    q_null: tuple = tuple(HOME_Q)
    """Null-space posture (rad): the home configuration, so the posture term
    never saturates a wrist joint (a clipped null-space torque leaks into the
    task space)."""
    k_null: float = 10.0
    """Null-space stiffness (N m/rad)."""
    joint_names: list = field(default_factory=lambda: [f"panda_joint{i}" for i in range(1, 8)])
    controller_cls = CartesianImpedanceController
