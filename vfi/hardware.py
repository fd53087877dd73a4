"""Nominal hardware of the cell: the data sheets and drawings a real team has.

Policies, perception and calibration may use these values (they are what the
integrator knows before calibrating); the simulator's true values, with their
per-cell errors, live in ``tasks/`` and differ from these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.connectors import MM, ConnectorSpec
from vfi.geometry import look_at, make_pose, rot_x

WRIST_W, WRIST_H = 640, 480
WRIST_K_NOMINAL = np.array([[605.0, 0, 320.0], [0, 605.0, 240.0], [0, 0, 1]])
"""RealSense D435 colour stream at 640x480 (69 x 42 deg), aligned depth."""
DETECT_HEIGHT = 0.30
"""Wrist-camera height above the nominal panel face at the detection pose (m),
where Zhang et al.'s detector looks and its training images are taken."""
X_HC_CAD = make_pose(np.eye(3), np.array([-0.065, 0.0, 0.045]))
"""CAD mount of the wrist camera in the hand frame H (OpenCV axes: x_C = x_H,
y_C = y_H, optical axis along the approach axis z_H)."""

MONO_W, MONO_H = 756, 567
MONO_F_NOMINAL = 3150.0
"""CCIR 756x567 with a ~13.7 deg lens at 1 m: about 0.32 mm per pixel."""
MONO_DISTANCE = 1.0
MONO_VIEW_AZIMUTHS_DEG = (90.0, 180.0)
"""Viewing directions in the horizontal plane: camera 1 looks along +y from the
robot's right, camera 2 along -x from the far side of the panel; perpendicular
axes, both outside the arm's workspace."""
MONO_TILTS_DEG = (30.0, 20.0)
"""Depression of each optical axis below the horizontal. Camera 2 looks along
the hand's long axis; at 30 deg the near end of the hand hides the plug, at
20 deg the plug and the opening are both in view (the two-camera paper, section 3)."""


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


def mono_K(f: float = MONO_F_NOMINAL) -> np.ndarray:
    """Nominal intrinsics of a monochrome camera in OpenCV's pixel convention
    (pixel centres at integers, as the edge positions measured in its images
    are): the optical axis meets the sensor's centre, ((W - 1) / 2, (H - 1) / 2)."""
    return np.array([[f, 0, (MONO_W - 1) / 2], [0, f, (MONO_H - 1) / 2], [0, 0, 1]])


def mono_camera_poses(panel_xyz) -> list[np.ndarray]:
    """World poses (OpenCV axes) of the two fixed monochrome cameras, aimed
    12 mm above the nominal panel face centre (the fixture drawing)."""
    target = np.asarray(panel_xyz, float) + np.array([0.0, 0.0, 0.012])
    poses = []
    for az, tilt in zip(MONO_VIEW_AZIMUTHS_DEG, MONO_TILTS_DEG):
        a, t = np.radians(az), np.radians(tilt)
        back = np.array([-np.cos(a) * np.cos(t), -np.sin(a) * np.cos(t), np.sin(t)])
        poses.append(look_at(target + MONO_DISTANCE * back, target))
    return poses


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
