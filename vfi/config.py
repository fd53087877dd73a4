"""Typed configuration of the simulated cell (the randomization knobs).

Every field can be set from the command line with ``--perturb KEY=VALUE`` and is
recorded in every result line. Units are SI unless the name says otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vfi.cameras import active_set
from vfi.errors import InputError
from vfi.geometry import make_pose, rot_z


def panel_pose_nominal(panel_xyz) -> np.ndarray:
    """Nominal pose of the panel frame in the world (the fixture drawing):
    face centre at ``panel_xyz``, panel x along world y (ports left to right
    seen from the robot), z up."""
    return make_pose(rot_z(np.pi / 2), np.asarray(panel_xyz, float))


@dataclass(frozen=True)
class NominalCell:
    """The cell as its integrator's drawings and data sheets give it: the
    fixture's nominal panel position and its placement tolerances. No hardware
    seed and no true error: this is all of the cell a policy is handed."""

    panel_xyz: tuple[float, float, float]
    """Nominal position of the panel face centre in the world (m)."""
    panel_pos_range: float
    """Fixture tolerance of the panel position along world x and y (m)."""
    panel_z_range: float
    """Fixture tolerance of the panel height (m)."""
    panel_rot_range_deg: float
    """Fixture tolerance of the panel roll, pitch and yaw (degrees)."""
    n_ports: int
    """Ports on the panel (the board drawing)."""
    approach_cameras: bool = True
    """Whether the cell has the two fixed monochrome cameras."""
    cameras: str = ""
    """Their set's identity (`vfi.cameras.CameraSet.identity`): the policy's
    data sheets of them must be the same set."""

    def X_W_panel_nominal(self) -> np.ndarray:
        """Nominal pose of the panel frame in the world (the fixture drawing)."""
        return panel_pose_nominal(self.panel_xyz)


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
    mono_mount_err: float = 0.0
    """Norm of each fixed camera's true-vs-drawing mount translation error (m;
    fixed per cell). `vfi calibrate stereo` on the cell absorbs it."""
    mono_mount_rot_err_deg: float = 0.0
    """Angle of each fixed camera's true-vs-drawing mount rotation error (degrees; fixed per cell)."""
    approach_cameras: bool = True
    """Whether the cell has the two fixed monochrome cameras (False: wrist camera only)."""
    cameras: str = field(default_factory=lambda: active_set().identity)
    """The fixed cameras' set (`vfi.cameras.CameraSet.identity`: name and
    digest of its files), chosen with ``--cameras DIR``, not ``--perturb``;
    part of the stereo calibration's identity."""
    hand_eye_drift: float = 0.0
    """Norm of a wrist-camera mount shift after calibration, a knock (m; fixed per
    cell, not in the calibration's identity: the calibration no longer sees it)."""
    hand_eye_drift_deg: float = 0.0
    """Angle of the wrist-camera mount rotation after calibration (degrees)."""
    arm_joint_offset_deg: float = 0.0
    """Largest joint zero offset of the arm's encoders, each joint uniform in
    +-this (degrees; fixed per cell): the software's kinematic model reads
    q + offset, so commanded moves land off."""
    grasp_slip: float = 0.0
    """Largest slip of the plug in the fingers at first contact (m), uniform in
    a disc in the plug's cross-section, drawn per episode; no look before
    contact sees it."""
    socket_cavity_err: float = 0.0
    """Offset of each target-type port's mating cavity (the collision opening
    the plug enters and the seat it is scored against) from its visible
    housing and opening, in the face plane (m; this magnitude, direction
    drawn per episode): a receptacle soldered off its footprint. The cameras
    see the housing; only contact finds the cavity."""
    socket_cavity_yaw_deg: float = 0.0
    """Turn of that cavity about the socket axis against its housing
    (degrees; this magnitude, sign drawn per episode)."""

    def hardware(self) -> dict:
        """The fields that make a cell's hardware what a calibration is taught
        on (the after-calibration errors are not among them)."""
        return {k: getattr(self, k) for k in CALIBRATION_IDENTITY}

    def validate(self) -> CellConfig:
        """Raise InputError, naming the key, the value and the allowed range, on
        settings no cell can have (NaN and infinities included)."""
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            lo, hi, unit = LIMITS[f.name]
            for v in val if isinstance(val, tuple) else (val,):
                if isinstance(v, float) and not math.isfinite(v):
                    raise InputError(f"--perturb {f.name}={val}: must be a finite number")
            if f.name == "cameras":
                if val != active_set().identity:
                    raise InputError(f"cell cameras {val!r}: this process uses the camera set "
                                     f"{active_set().identity!r}; choose the set with --cameras DIR")
                continue
            if f.name == "panel_xyz":
                for axis, v, a, b in zip("xyz", val, lo, hi):
                    if not a <= v <= b:
                        raise InputError(f"--perturb panel_xyz={','.join(map(str, val))}: {axis} must be within "
                                         f"[{a}, {b}] {unit} (the arm's workspace and the fixed cameras' view)")
            elif not isinstance(val, bool) and not lo <= val <= hi:
                raise InputError(f"--perturb {f.name}={val}: must be within [{lo}, {hi}] {unit}".rstrip())
        return self

    def X_W_panel_nominal(self) -> np.ndarray:
        """Nominal pose of the panel frame in the world (the fixture drawing)."""
        return panel_pose_nominal(self.panel_xyz)

    def nominal(self) -> NominalCell:
        """What the cell's drawings say: the part a policy may know."""
        return NominalCell(panel_xyz=self.panel_xyz, panel_pos_range=self.panel_pos_range,
                           panel_z_range=self.panel_z_range, panel_rot_range_deg=self.panel_rot_range_deg,
                           n_ports=self.n_ports, approach_cameras=self.approach_cameras, cameras=self.cameras)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


CALIBRATION_IDENTITY = ("hardware_seed", "camera_mount_err", "camera_mount_rot_err_deg", "intrinsics_err",
                        "mono_mount_err", "mono_mount_rot_err_deg", "approach_cameras", "cameras")
"""CellConfig fields a calibration file records and is checked against."""
FIXED_CAMERA_IDENTITY = ("mono_mount_err", "mono_mount_rot_err_deg", "approach_cameras", "cameras")
"""Those of them only the fixed cameras' calibration (stereo.json) depends on:
a wrist or F/T calibration holds in a cell whose fixed cameras differ or are gone."""

LIMITS: dict[str, tuple] = {
    "n_ports": (3, 8, "ports"),
    "panel_pos_range": (0.0, 0.08, "m (the fixed cameras' coverage)"),
    "panel_z_range": (0.0, 0.03, "m"),
    "panel_rot_range_deg": (0.0, 20.0, "degrees"),
    "grasp_pos_err": (0.0, 0.003, "m (more is not a grasp)"),
    "grasp_rot_err_deg": (0.0, 5.0, "degrees"),
    "depth_noise_scale": (0.0, 10.0, ""),
    "image_noise_scale": (0.0, 10.0, ""),
    "ft_noise_scale": (0.0, 10.0, ""),
    "camera_mount_err": (0.0, 0.005, "m"),
    "camera_mount_rot_err_deg": (0.0, 5.0, "degrees"),
    "intrinsics_err": (0.0, 0.05, "(relative)"),
    "n_distractors": (0, 20, "objects"),
    "randomize_lighting": (False, True, ""),
    "hardware_seed": (0, 2**31 - 1, ""),
    "panel_xyz": ((0.45, -0.15, 0.0), (0.65, 0.15, 0.15), "m"),
    "mono_mount_err": (0.0, 0.02, "m"),
    "mono_mount_rot_err_deg": (0.0, 3.0, "degrees"),
    "approach_cameras": (False, True, ""),
    "cameras": (None, None, "(--cameras DIR)"),
    "hand_eye_drift": (0.0, 0.005, "m"),
    "hand_eye_drift_deg": (0.0, 3.0, "degrees"),
    "arm_joint_offset_deg": (0.0, 0.5, "degrees"),
    "grasp_slip": (0.0, 0.002, "m"),
    "socket_cavity_err": (0.0, 0.0005, "m"),
    "socket_cavity_yaw_deg": (0.0, 2.0, "degrees"),
}
"""Allowed range of every CellConfig field: (low, high, unit)."""


def check_range(option: str, value, lo, hi) -> None:
    """A command-line option within [lo, hi] (and finite), or an InputError naming it."""
    if not (math.isfinite(value) and lo <= value <= hi):
        raise InputError(f"{option} {value}: must be within [{lo}, {hi}]")


def parse_perturb(items: list[str], base: CellConfig | None = None) -> CellConfig:
    """Apply ``KEY=VALUE`` strings to a CellConfig; an InputError naming the item if one is bad."""
    cfg = base or CellConfig()
    fields = {f.name: f for f in dataclasses.fields(CellConfig)}
    changes = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--perturb {item!r}: expected KEY=VALUE")
        key, val = item.split("=", 1)
        key = key.strip()
        if key not in fields:
            raise InputError(f"--perturb {key!r}: unknown key; known: {', '.join(sorted(fields))}")
        if key == "cameras":
            raise InputError("--perturb cameras: the fixed cameras are chosen with --cameras DIR (docs/cell.md)")
        if key in changes:
            raise InputError(f"--perturb {key}: given more than once")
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
            raise InputError(f"--perturb {key}={val!r}: cannot parse as {type(default).__name__}") from None
    return dataclasses.replace(cfg, **changes).validate()
