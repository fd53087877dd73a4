"""Typed configuration of the simulated cell (the randomization knobs).

Every field can be set from the command line with ``--perturb KEY=VALUE`` and is
recorded in every result line. Units are SI unless the name says otherwise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from vfi.geometry import make_pose, rot_z


@dataclass(frozen=True)
class CellConfig:
    """Randomization and hardware of the insertion cell."""

    n_ports: int = 5
    """Number of ports on the panel (at least 3 types always appear)."""
    panel_pos_range: float = 0.03
    """Panel position offset drawn uniformly in [-r, r] along world x and y (m)."""
    panel_z_range: float = 0.005
    """Panel height offset drawn uniformly in [-r, r] (m)."""
    panel_rot_range_deg: float = 10.0
    """Panel roll, pitch, yaw each drawn uniformly in [-r, r] (degrees)."""
    grasp_pos_err: float = 0.00015
    """In-hand plug position error, uniform in a disc of this radius in the
    plug's cross-section plane (m)."""
    grasp_rot_err_deg: float = 0.3
    """In-hand plug tilt error, uniform up to this angle (degrees)."""
    depth_noise_scale: float = 1.0
    """Multiplier on the wrist depth camera's noise model."""
    image_noise_scale: float = 1.0
    """Multiplier on colour/mono camera noise."""
    ft_noise_scale: float = 1.0
    """Multiplier on the F/T sensor's noise, bias and drift."""
    camera_mount_err: float = 0.0008
    """Norm of the wrist camera's true-vs-CAD mount translation error (m)."""
    camera_mount_rot_err_deg: float = 0.4
    """Angle of the wrist camera's true-vs-CAD mount rotation error (degrees)."""
    intrinsics_err: float = 0.006
    """Relative error of the true focal lengths vs the data-sheet values."""
    n_distractors: int = 6
    """Clutter objects on the table."""
    randomize_lighting: bool = True
    """Random light directions, colours and intensities per episode."""
    hardware_seed: int = 7
    """Seed of the cell's fixed hardware errors (camera mount, intrinsics,
    F/T bias); the same robot across episodes."""
    panel_xyz: tuple[float, float, float] = field(default=(0.55, 0.0, 0.08))
    """Nominal position of the panel face centre in the world (m)."""

    def validate(self) -> CellConfig:
        """Raise ValueError on settings no cell can have."""
        if self.n_ports < 3 or self.n_ports > 8:
            raise ValueError(f"n_ports={self.n_ports}: the panel holds 3 to 8 ports")
        if not 0 <= self.panel_pos_range <= 0.08:
            raise ValueError(f"panel_pos_range={self.panel_pos_range} m: must be within [0, 0.08] (camera coverage)")
        if not 0 <= self.panel_z_range <= 0.03:
            raise ValueError(f"panel_z_range={self.panel_z_range} m: must be within [0, 0.03]")
        if not 0 <= self.panel_rot_range_deg <= 20:
            raise ValueError(f"panel_rot_range_deg={self.panel_rot_range_deg}: must be within [0, 20] degrees")
        for name in ("grasp_pos_err", "grasp_rot_err_deg", "depth_noise_scale", "image_noise_scale",
                     "ft_noise_scale", "camera_mount_err", "camera_mount_rot_err_deg", "intrinsics_err"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 0")
        if self.grasp_pos_err > 0.003:
            raise ValueError(f"grasp_pos_err={self.grasp_pos_err} m: more than 3 mm is not a grasp")
        if not 0 <= self.n_distractors <= 20:
            raise ValueError(f"n_distractors={self.n_distractors}: must be within [0, 20]")
        return self

    def X_W_panel_nominal(self) -> np.ndarray:
        """Nominal pose of the panel frame in the world (the fixture drawing):
        face centre at ``panel_xyz``, panel x along world y (ports left to
        right seen from the robot), z up."""
        return make_pose(rot_z(np.pi / 2), np.asarray(self.panel_xyz, float))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def parse_perturb(items: list[str], base: CellConfig | None = None) -> CellConfig:
    """Apply ``KEY=VALUE`` strings to a CellConfig, with clear errors."""
    cfg = base or CellConfig()
    fields = {f.name: f for f in dataclasses.fields(CellConfig)}
    changes = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--perturb {item!r}: expected KEY=VALUE")
        key, val = item.split("=", 1)
        key = key.strip()
        if key not in fields:
            raise ValueError(f"--perturb {key!r}: unknown key; known: {', '.join(sorted(fields))}")
        default = getattr(CellConfig(), key)
        try:
            if isinstance(default, bool):
                if val.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                changes[key] = val.lower() in ("true", "1")
            elif isinstance(default, int):
                changes[key] = int(val)
            elif isinstance(default, float):
                changes[key] = float(val)
            elif isinstance(default, tuple):
                parts = tuple(float(v) for v in val.split(","))
                if len(parts) != len(default):
                    raise ValueError
                changes[key] = parts
        except ValueError:
            raise ValueError(f"--perturb {key}={val!r}: cannot parse as {type(default).__name__}") from None
    return dataclasses.replace(cfg, **changes).validate()
