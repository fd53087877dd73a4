"""Nominal hardware of the cell: the data sheets and drawings a real team has.

Policies, perception and calibration may use these values (they are what the
integrator knows before calibrating); the simulator's true values, with their
per-cell errors, live in ``tasks/`` and differ from these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.cameras import active_set
from vfi.connectors import MM, ConnectorSpec
from vfi.geometry import make_pose, rot_x

WRIST_W, WRIST_H = 640, 480
WRIST_K_NOMINAL = np.array([[605.0, 0, 320.0], [0, 605.0, 240.0], [0, 0, 1]])
"""RealSense D435 colour stream at 640x480 (69 x 42 deg), aligned depth."""
DETECT_HEIGHT = 0.30
"""Wrist-camera height above the nominal panel face at the detection pose (m),
where Zhang et al.'s detector looks and its training images are taken."""
X_HC_CAD = make_pose(np.eye(3), np.array([-0.065, 0.0, 0.045]))
"""CAD mount of the wrist camera in the hand frame H (OpenCV axes: x_C = x_H,
y_C = y_H, optical axis along the approach axis z_H)."""


@dataclass(frozen=True)
class Chessboard:
    """A printed chessboard calibration target (its drawing).

    Board frame B: origin at inner corner 0, x_B along a row of inner corners,
    y_B across rows, z_B into the board (OpenCV's object-point convention).
    The outer square diagonal to corner 0 is black; the one at the last corner
    is white (cols and rows of inner corners differ in parity), which fixes the
    board's 180 degree ambiguity."""

    cols: int = 9
    """Inner corners per row."""
    rows: int = 6
    """Rows of inner corners."""
    square: float = 0.015
    """Square side (m)."""
    margin: float = 0.012
    """White border around the squares (m)."""

    def object_points(self) -> np.ndarray:
        """Inner corners in B, row by row, (rows * cols, 3) float32."""
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack([c.ravel(), r.ravel(), np.zeros(c.size)]).astype(np.float32) * self.square

    def center_B(self) -> np.ndarray:
        return np.array([(self.cols - 1) / 2, (self.rows - 1) / 2, 0.0]) * self.square


CALIB_BOARD = Chessboard()


CALIB_BOARD_CENTER_W = np.array([0.52, 0.0, 0.0025])
"""Where the integrator lays the board for wrist calibration (m): flat on the
table in front of the robot, nearer than the panel so that views from 0.45 m
with 30 degree tilts stay inside the arm's reach."""


def calib_board_pose_nominal() -> np.ndarray:
    """Nominal X_WB: face up, centred at CALIB_BOARD_CENTER_W, x_B along world x."""
    R = rot_x(np.pi)
    return make_pose(R, CALIB_BOARD_CENTER_W - R @ CALIB_BOARD.center_B())


HAND_TCP_Z = 0.1034
"""Panda hand flange-to-fingertip-centre distance along z_H (m)."""


def mono_K(i: int) -> np.ndarray:
    """Nominal intrinsics of fixed camera ``i`` (0, 1) of the camera set in use
    (`vfi.cameras`), in OpenCV's pixel convention."""
    return active_set().cameras[i].K()


def mono_camera_poses(panel_xyz) -> list[np.ndarray]:
    """World poses (OpenCV axes) of the two fixed monochrome cameras on the
    fixture drawing (`vfi.cameras.FixedCameraSpec.X_WC`)."""
    return active_set().poses(panel_xyz)


def plug_length_mm(spec: ConnectorSpec) -> float:
    """Length of the plug's metal/plastic body in front of the overmold."""
    return spec.insertion_depth_mm + 3.0


def plug_com_from_tip(spec: ConnectorSpec) -> float:
    """Plug centre of mass on its axis, from the tip (m): the overmold centre."""
    return (plug_length_mm(spec) + spec.overmold_mm[2] / 2) * MM


def nominal_grasp(spec: ConnectorSpec) -> np.ndarray:
    """X_HP of the nominal grasp of a plug type: plug frame P (origin at the
    tip) in the hand frame H, the overmold centre at the TCP, plug axis along
    the approach axis, x_P = x_H."""
    return make_pose(rot_x(np.pi), np.array([0.0, 0.0, HAND_TCP_Z + plug_com_from_tip(spec)]))
