"""SE(3) helpers, camera-frame conversion and pose errors.

Monogram notation (Drake): ``X_AB`` is the pose of frame B in frame A as a 4x4
homogeneous matrix, ``R_AB`` its rotation, ``p_AB`` its translation, ``p_Aq`` a
point q expressed in A. All functions are pure and take/return numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

# OpenCV camera axes (x right, y down, z forward) expressed in SAPIEN's camera
# axes (x forward, y left, z up). The one place the two conventions meet.
R_SAPIENCAM_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


_EYE4 = np.eye(4)
_EYE3 = np.eye(3)


def make_pose(R: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """4x4 homogeneous transform from a rotation and a translation."""
    X = _EYE4.copy()  # np.eye is slow enough to show in the simulation step
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = p
    return X


def inv(X: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous transform (X_AB -> X_BA)."""
    R = X[:3, :3]
    return make_pose(R.T, -R.T @ X[:3, 3])


def transform_points(X_AB: np.ndarray, p_Bq: np.ndarray) -> np.ndarray:
    """Express points (N,3) given in B in frame A."""
    return p_Bq @ X_AB[:3, :3].T + X_AB[:3, 3]


def quat_wxyz_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix from a unit quaternion (w, x, y, z) as SAPIEN stores it."""
    # Python floats: the same IEEE arithmetic as numpy scalars at a fraction
    # of their cost (this runs several times per simulation step).
    w, x, y, z = (np.asarray(q, dtype=float) / np.linalg.norm(q)).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    # Python floats, as in quat_wxyz_to_R (sqrt is correctly rounded in both).
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(R, dtype=float)[:3, :3].tolist()
    t = m00 + m11 + m22
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    q = np.array(q)
    return q if q[0] >= 0 else -q


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_xyz_to_R(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Roll alpha about x, pitch beta about y, yaw gamma about z (Zhang et al.'s
    alpha, beta, gamma), composed as R = Rz(gamma) Ry(beta) Rx(alpha)."""
    return rot_z(gamma) @ rot_y(beta) @ rot_x(alpha)


def R_to_euler_xyz(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_to_R` (alpha, beta, gamma), |beta| < 90 deg."""
    beta = np.arcsin(-np.clip(R[2, 0], -1.0, 1.0))
    alpha = np.arctan2(R[2, 1], R[2, 2])
    gamma = np.arctan2(R[1, 0], R[0, 0])
    return np.array([alpha, beta, gamma])


def rotvec_to_R(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    kx, ky, kz = (np.asarray(w) / th).tolist()
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return _EYE3 + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def R_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Log map SO(3) -> rotation vector, accurate near 0 and near pi."""
    q = R_to_quat_wxyz(R)
    v = q[1:]
    s = np.linalg.norm(v)
    if s < 1e-12:
        return 2.0 * v
    return 2.0 * np.arctan2(s, q[0]) * v / s


def pose_error(X_est: np.ndarray, X_true: np.ndarray) -> tuple[float, float]:
    """Zhang et al. eq. 8: (eps_pos [m], eps_ori [rad]).

    eps_pos is the Euclidean distance of the positions (8a); eps_ori the angle of
    the relative rotation R_est^T R_true (8b: arccos((tr - 1) / 2)).
    """
    eps_pos = float(np.linalg.norm(X_est[:3, 3] - X_true[:3, 3]))
    c = (np.trace(X_est[:3, :3].T @ X_true[:3, :3]) - 1.0) / 2.0
    eps_ori = float(np.arccos(np.clip(c, -1.0, 1.0)))
    return eps_pos, eps_ori


def sapien_cam_to_cv(X_W_sapiencam: np.ndarray) -> np.ndarray:
    """World pose of a camera in OpenCV axes from its pose in SAPIEN axes."""
    return X_W_sapiencam @ make_pose(R_SAPIENCAM_CV)


def cv_cam_to_sapien(X_W_cv: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sapien_cam_to_cv`."""
    return X_W_cv @ make_pose(R_SAPIENCAM_CV.T)


def project(K: np.ndarray, X_CW: np.ndarray, p_Wq: np.ndarray) -> np.ndarray:
    """Pinhole projection of world points (N,3) to pixels (N,2), OpenCV axes;
    ``X_CW`` is the world->camera extrinsic (pose of W in C)."""
    p_Cq = transform_points(X_CW, np.atleast_2d(p_Wq))
    uv = p_Cq @ K.T
    return uv[:, :2] / uv[:, 2:3]


def backproject(K: np.ndarray, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Zhang et al. eq. 2: p_C = z K^-1 [u, v, 1]^T for pixels (N,2) at depths (N,)."""
    uv1 = np.column_stack([np.atleast_2d(uv), np.ones(len(np.atleast_2d(uv)))])
    return (uv1 @ np.linalg.inv(K).T) * np.asarray(z, dtype=float).reshape(-1, 1)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """World pose of an OpenCV camera at ``eye`` whose optical axis (+z) points
    at ``target``; image 'up' (-y) is as close to ``up`` (default +z) as possible."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else up
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0, 0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), eye)
