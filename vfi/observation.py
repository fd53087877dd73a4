"""What a policy may see: sensor data and nominal data-sheet values only.

Built by ``tasks/`` from the simulator; carries no ground truth (no socket
poses, no true extrinsics, no true intrinsics).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraFrame:
    """One camera image with its nominal (data-sheet) intrinsics."""

    image: np.ndarray
    """RGB uint8 (H, W, 3) or monochrome uint8 (H, W)."""
    K: np.ndarray
    """Nominal 3x3 intrinsics (OpenCV convention)."""
    depth: np.ndarray | None = None
    """Depth in metres aligned with ``image`` (0 = invalid), wrist camera only."""
    origin: tuple[int, int] = (0, 0)
    """The image's top-left pixel (u, v) on the sensor, whose intrinsics
    ``K`` are: a fixed camera's region-of-interest readout is a window."""


@dataclass(frozen=True)
class Observation:
    t: float
    """Simulated time since the episode start (s)."""
    q: np.ndarray
    """Joint positions (9: seven arm joints, two fingers) (rad, m)."""
    dq: np.ndarray
    """Joint velocities."""
    ft: np.ndarray
    """Raw wrist F/T reading [f; tau] in the sensor frame F (N, N m)."""
    cameras: dict[str, CameraFrame] = field(default_factory=dict)
    """Rendered cameras by name: ``wrist``, ``mono1``, ``mono2``."""
