"""Panda kinematics and dynamics with pinocchio.

Loads the same URDF the simulator uses (ManiSkill's ``panda_v2``); pinocchio's
link poses, gravity and mass matrix match SAPIEN's to 1e-6 m / 1e-5
(docs/cell.md). The model can carry a payload (the grasped plug) so gravity
compensation does not leave a static error comparable to the clearance.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

ARM_DOF = 7
_LOWER = np.tril_indices(ARM_DOF, -1)
"""Index of the mass matrix's strict lower triangle."""
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
"""Franka Emika Panda joint torque limits (N m), data sheet."""
HOME_Q = np.array([0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785 - np.pi / 2])
"""Home arm configuration: hand pointing down, x_H along world y."""


def panda_urdf_path() -> str:
    """The Panda's description file as ManiSkill ships it (the robot's data
    sheet: located, not imported, so the model holds no simulator code)."""
    spec = importlib.util.find_spec("mani_skill")
    return os.path.join(os.path.dirname(spec.origin), "assets/robots/panda/panda_v2.urdf")


@dataclass
class RobotState:
    """Kinematic/dynamic quantities of one configuration, arm part only."""

    X_WT: np.ndarray
    """Pose of the tool frame T in the world."""
    J: np.ndarray
    """6x7 geometric Jacobian of T, world-aligned axes, [v; w]."""
    M: np.ndarray
    """7x7 joint-space inertia."""
    h: np.ndarray
    """7 non-linear effects C(q, dq) dq + g(q)."""


class PandaModel:
    """Pinocchio model of the Panda with a configurable tool frame and payload."""

    def __init__(self, X_WB: np.ndarray | None = None, urdf_path: str | None = None):
        """``urdf_path``: another Panda description (ManiSkill's ``panda_v3``
        with a wrist camera's mass below the hand); None: ``panda_v2``."""
        self.model = pin.buildModelFromUrdf(urdf_path or panda_urdf_path())
        self.data = self.model.createData()
        self.hand_frame = self.model.getFrameId("panda_hand")
        self.X_WB = np.eye(4) if X_WB is None else X_WB
        self._hand_joint = self.model.frames[self.hand_frame].parentJoint
        self._hand_placement = self.model.frames[self.hand_frame].placement.copy()
        self._base_inertia = self.model.inertias[self._hand_joint].copy()
        self.tool_frame = self.model.addFrame(
            pin.Frame("tool", self._hand_joint, self.hand_frame, self._hand_placement, pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()

    def set_tool(self, X_HT: np.ndarray) -> None:
        """Place the controlled tool frame T relative to the hand frame H."""
        self.model.frames[self.tool_frame].placement = self._hand_placement * pin.SE3(X_HT[:3, :3], X_HT[:3, 3])

    def set_payload(self, mass: float, p_Hcom: np.ndarray) -> None:
        """Rigid payload attached to the hand (point mass at ``p_Hcom`` in H)."""
        inertia = self._base_inertia.copy()
        if mass > 0:
            com = self._hand_placement * pin.SE3(np.eye(3), np.asarray(p_Hcom, float))
            inertia = inertia + pin.Inertia(mass, com.translation, np.eye(3) * 1e-6).se3Action(pin.SE3.Identity())
        self.model.inertias[self._hand_joint] = inertia

    def frame_pose(self, q: np.ndarray, frame: str) -> np.ndarray:
        """World pose of a named frame at configuration q (forward kinematics)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.X_WB @ self.data.oMf[self.model.getFrameId(frame)].homogeneous

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.X_WB @ self.data.oMf[self.tool_frame].homogeneous

    def state(self, q: np.ndarray, dq: np.ndarray) -> RobotState:
        """Everything the impedance law needs, in one pass."""
        pin.computeAllTerms(self.model, self.data, q, dq)
        J = pin.getFrameJacobian(self.model, self.data, self.tool_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        R = self.X_WB[:3, :3]
        J = np.vstack([R @ J[:3, :ARM_DOF], R @ J[3:, :ARM_DOF]])
        # pinocchio fills the upper triangle of M: mirror it (index copies,
        # not np.triu's two temporaries; this runs at the simulation rate).
        M = self.data.M[:ARM_DOF, :ARM_DOF].copy()
        M[_LOWER] = M[_LOWER[::-1]]
        X_WT = self.X_WB @ self.data.oMf[self.tool_frame].homogeneous
        return RobotState(X_WT=X_WT, J=J, M=M, h=self.data.nle[:ARM_DOF].copy())
