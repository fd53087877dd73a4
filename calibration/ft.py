"""F/T sensor bias and payload (mass, centre of mass) from static poses.

Static model, in the sensor frame F, with g_F = R_WF^T g_W:
    f = b_f + m g_F                       (4 unknowns, linear)
    tau = b_tau + c x (m g_F)             (6 unknowns given m, linear)
Solved by least squares over poses that span the orientations (the usual
payload identification; the robot's kinematics gives R_WF). Sees F/T readings
and joint-encoder kinematics only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.calib_io import load_json, save_json

SCHEMA = "vfi.ft_calibration"
G_W = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class FTCalibration:
    bias: np.ndarray
    """Sensor offset [f; tau] (N, N m)."""
    mass: float
    """Payload below the sensor (kg)."""
    com_F: np.ndarray
    """Payload centre of mass in F (m)."""
    residual_force_rms: float
    residual_torque_rms: float
    n_poses: int

    def compensate(self, reading: np.ndarray, R_WF: np.ndarray) -> np.ndarray:
        """External wrench on the tool: reading minus bias and payload gravity."""
        gF = self.mass * (R_WF.T @ G_W)
        return np.asarray(reading, float) - self.bias - np.concatenate([gF, np.cross(self.com_F, gF)])

    def save(self, path: str, provenance: dict | None = None) -> str:
        return save_json(path, SCHEMA, dict(
            bias=[float(v) for v in self.bias], mass_kg=float(self.mass),
            com_F_m=[float(v) for v in self.com_F], residual_force_rms_n=self.residual_force_rms,
            residual_torque_rms_nm=self.residual_torque_rms, n_poses=self.n_poses), provenance=provenance)

    @staticmethod
    def load(path: str) -> FTCalibration:
        d = load_json(path, SCHEMA, dict(bias=(float, 6), mass_kg=(float, None), com_F_m=(float, 3),
                                         residual_force_rms_n=(float, None), residual_torque_rms_nm=(float, None),
                                         n_poses=(int, None)))
        return FTCalibration(np.array(d["bias"]), float(d["mass_kg"]), np.array(d["com_F_m"]),
                             float(d["residual_force_rms_n"]), float(d["residual_torque_rms_nm"]), int(d["n_poses"]))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def fit_ft_payload(R_WF: list[np.ndarray], readings: np.ndarray) -> FTCalibration:
    """Least-squares bias/payload fit from (orientation, mean reading) pairs."""
    R_WF = [np.asarray(R) for R in R_WF]
    W = np.asarray(readings, float)
    if len(R_WF) != len(W) or len(W) < 4:
        raise ValueError(f"need at least 4 static poses with one reading each (got {len(R_WF)}, {len(W)})")
    gF = np.array([R.T @ G_W for R in R_WF])
    A = np.vstack([np.hstack([np.eye(3), g[:, None]]) for g in gF])
    sol, *_ = np.linalg.lstsq(A, W[:, :3].reshape(-1), rcond=None)
    b_f, m = sol[:3], float(sol[3])
    # tau = b_tau + c x (m g) = b_tau - [m g]x c
    B = np.vstack([np.hstack([np.eye(3), -_skew(m * g)]) for g in gF])
    sol2, *_ = np.linalg.lstsq(B, W[:, 3:].reshape(-1), rcond=None)
    b_t, c = sol2[:3], sol2[3:]
    rf = W[:, :3].reshape(-1) - A @ sol
    rt = W[:, 3:].reshape(-1) - B @ sol2
    return FTCalibration(np.concatenate([b_f, b_t]), m, c, float(np.sqrt(np.mean(rf**2))),
                         float(np.sqrt(np.mean(rt**2))), len(W))


def calibration_poses(X_center: np.ndarray, n: int, max_tilt_deg: float = 35.0, seed: int = 0) -> list[np.ndarray]:
    """Tool orientations about a fixed point spanning tilts and turns."""
    from vfi.geometry import euler_xyz_to_R, make_pose

    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        a, b = rng.uniform(-max_tilt_deg, max_tilt_deg, 2)
        g = -90.0 + 180.0 * i / max(n - 1, 1)
        R = X_center[:3, :3] @ euler_xyz_to_R(np.radians(a), np.radians(b), np.radians(g))
        poses.append(make_pose(R, X_center[:3, 3]))
    return poses


def run_ft_calibration(arm, n_poses: int = 12, hold_steps: int = 25, seed: int = 0) -> FTCalibration:
    """Move the tool through static poses above the work area, average the
    readings at each (after settling), and fit bias and payload."""
    from vfi.control.motion import move_linear

    X0 = arm.tool_pose()
    X_center = X0.copy()
    X_center[2, 3] += 0.05
    Rs, means = [], []
    for X in calibration_poses(X_center, n_poses, seed=seed):
        move_linear(arm, X, speed=0.2, ang_speed=1.5)
        for _ in range(10):
            arm.step(X)
        readings = np.vstack([arm.step(X) for _ in range(hold_steps)])
        Rs.append(arm.tool_R_WF())
        means.append(readings.mean(axis=0))
    move_linear(arm, X0)
    return fit_ft_payload(Rs, np.array(means))
