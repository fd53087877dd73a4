"""Wrist-camera calibration: intrinsics from chessboard views, hand-eye X_HC.

Zhang et al. (eq. 5) chains forward kinematics, the hand-eye transform and the
camera-frame pose; this module measures the two camera terms the way an
integrator does. The robot shows the camera a chessboard (``vfi.hardware.
CALIB_BOARD``) from many poses; OpenCV finds the corners, calibrates K and
distortion (Zhang), estimates each board pose with solvePnP and solves
AX = XB for X_HC with ``cv2.calibrateHandEye``. The gripper poses X_WH come
from the recorded joint positions by forward kinematics (pinocchio), never
from the simulator. Sees images, joint positions and nominal data only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from vfi.calib_io import CalibrationError, load_json, save_json
from vfi.geometry import inv, make_pose, project, rot_z, rotvec_to_R
from vfi.hardware import CALIB_BOARD, WRIST_H, WRIST_K_NOMINAL, WRIST_W, X_HC_CAD, Chessboard

SCHEMA = "vfi.wrist_calibration"
INTRINSICS_SCHEMA = "vfi.wrist_intrinsics"
HAND_FRAME = "panda_hand"
"""The frame H of X_HC (``vfi.hardware.X_HC_CAD``): the Panda hand link."""
DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
DEFAULT_CALIBRATION_PATH = os.path.join(DATA_DIR, "wrist.json")
"""Shipped calibration of the default cell (``vfi calibrate intrinsics`` then
``vfi calibrate hand-eye`` with ``--out calibration/data``)."""

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
REFINED = "+refined"
"""Suffix of ``method`` when K, distortion and X_HC were refined jointly."""
DEFAULT_HAND_EYE_METHOD = "park"
"""Park & Martin (Lie-group least squares over all motion pairs); see README."""
INTRINSICS_FLAGS = cv2.CALIB_FIX_K3
"""Four-parameter distortion (k1, k2, p1, p2): a D435 colour lens has little
distortion, and a free k3 only trades against the focal length."""


# ------------------------------------------------------------------ files
def _check_K(path: str, K: np.ndarray, image_size: tuple[int, int]) -> None:
    w, h = image_size
    ok = (K[0, 0] > 0 and K[1, 1] > 0 and K[0, 1] == 0 and np.allclose(K[2], [0, 0, 1]) and w > 0 and h > 0
          and 0 < K[0, 2] < w and 0 < K[1, 2] < h)
    if not ok:
        raise CalibrationError(f"{path!r}: K={K.tolist()} is not a camera matrix for a {w}x{h} image")


def _check_pose(path: str, X: np.ndarray) -> None:
    R = X[:3, :3]
    if not (np.allclose(X[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise CalibrationError(f"{path!r}: X_HC is not a rigid transform: {X.tolist()}")


@dataclass(frozen=True)
class Intrinsics:
    K: np.ndarray
    """3x3 camera matrix (OpenCV convention)."""
    dist: np.ndarray
    """Distortion (k1, k2, p1, p2, k3)."""
    image_size: tuple[int, int]
    """(width, height) in pixels."""
    rms: float
    """Reprojection RMS error of the calibration (px)."""
    n_views: int

    def save(self, path: str, provenance: dict | None = None) -> str:
        return save_json(path, INTRINSICS_SCHEMA, dict(
            K=[float(v) for v in self.K.ravel()], dist=[float(v) for v in self.dist], image_size=list(self.image_size),
            rms_px=float(self.rms), n_views=int(self.n_views)), provenance=provenance)

    @staticmethod
    def load(path: str) -> Intrinsics:
        d = load_json(path, INTRINSICS_SCHEMA, dict(K=(float, 9), dist=(float, 5), image_size=(int, 2),
                                                    rms_px=(float, None), n_views=(int, None)))
        size = (int(d["image_size"][0]), int(d["image_size"][1]))
        K = np.array(d["K"], float).reshape(3, 3)
        _check_K(path, K, size)
        return Intrinsics(K, np.array(d["dist"], float), size, float(d["rms_px"]), int(d["n_views"]))


@dataclass(frozen=True)
class WristCalibration:
    """What the wrist pipeline needs of the camera: K, distortion, X_HC."""

    K: np.ndarray
    """3x3 camera matrix."""
    dist: np.ndarray
    """Distortion (k1, k2, p1, p2, k3); zeros for the nominal camera."""
    X_HC: np.ndarray
    """Camera (OpenCV axes) in the hand frame H (``panda_hand``)."""
    image_size: tuple[int, int] = (WRIST_W, WRIST_H)
    """(width, height) in pixels."""
    rms: float = 0.0
    """Reprojection RMS error of the intrinsics calibration (px); 0 when nominal."""
    method: str = "nominal"
    """Hand-eye solver (``+refined`` after joint refinement), or 'nominal'
    for the data-sheet/CAD values."""
    n_views: int = 0
    """Board views used for the hand-eye solve."""

    def save(self, path: str, provenance: dict | None = None) -> str:
        return save_json(path, SCHEMA, dict(
            K=[float(v) for v in self.K.ravel()], dist=[float(v) for v in self.dist],
            X_HC=[float(v) for v in self.X_HC.ravel()], image_size=list(self.image_size), rms_px=float(self.rms),
            method=self.method, n_views=int(self.n_views)), provenance=provenance)


def load_wrist_calibration(path: str = DEFAULT_CALIBRATION_PATH) -> WristCalibration:
    """The wrist camera's calibration file (schema-checked); CalibrationError
    when it is missing, corrupt or not a valid calibration."""
    d = load_json(path, SCHEMA, dict(K=(float, 9), dist=(float, 5), X_HC=(float, 16), image_size=(int, 2),
                                     rms_px=(float, None), method=(str, None), n_views=(int, None)))
    size = (int(d["image_size"][0]), int(d["image_size"][1]))
    K = np.array(d["K"], float).reshape(3, 3)
    X = np.array(d["X_HC"], float).reshape(4, 4)
    _check_K(path, K, size)
    _check_pose(path, X)
    if d["method"].removesuffix(REFINED) not in HAND_EYE_METHODS:
        raise CalibrationError(f"{path!r}: unknown hand-eye method {d['method']!r}")
    return WristCalibration(K, np.array(d["dist"], float), X, size, float(d["rms_px"]), d["method"], int(d["n_views"]))


def nominal_wrist_calibration() -> WristCalibration:
    """Data-sheet K and the CAD mount: the uncalibrated baseline."""
    return WristCalibration(WRIST_K_NOMINAL.copy(), np.zeros(5), X_HC_CAD.copy())


# ------------------------------------------------------------ corners, K
def find_board_corners(image: np.ndarray, board: Chessboard = CALIB_BOARD) -> np.ndarray | None:
    """Inner corners (rows * cols, 2) float32 in the board's canonical order
    (matching ``board.object_points()``), sub-pixel; None if not found."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    found, c = cv2.findChessboardCornersSB(gray, (board.cols, board.rows),
                                           flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
    if not found:
        return None
    g = c.reshape(board.rows, board.cols, 2)
    # OpenCV may return the grid mirrored or turned by 180 deg. Seen from the
    # front, x_B -> y_B turns clockwise in the image (z_B points away) ...
    a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    if a[0] * b[1] - a[1] * b[0] < 0:
        g = g[:, ::-1]
    # ... and the outer square diagonal to corner 0 is black, the last one white.
    if _outer_square_level(gray, g) > _outer_square_level(gray, g[::-1, ::-1]):
        g = g[::-1, ::-1]
    return np.ascontiguousarray(g.reshape(-1, 2), dtype=np.float32)


def _outer_square_level(gray: np.ndarray, g: np.ndarray) -> float:
    p = g[0, 0] - 0.5 * (g[0, 1] - g[0, 0]) - 0.5 * (g[1, 0] - g[0, 0])
    u, v = int(round(p[0])), int(round(p[1]))
    h, w = gray.shape
    patch = gray[max(v - 2, 0):min(v + 3, h), max(u - 2, 0):min(u + 3, w)]
    return float(patch.mean()) if patch.size else 128.0


def calibrate_intrinsics(corners: list[np.ndarray], image_size: tuple[int, int], board: Chessboard = CALIB_BOARD,
                         flags: int = INTRINSICS_FLAGS) -> Intrinsics:
    """Zhang's calibration (cv2.calibrateCamera) from per-view corners."""
    if len(corners) < 4:
        raise ValueError(f"need at least 4 board views for intrinsics (got {len(corners)})")
    obj = [board.object_points()] * len(corners)
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, [np.asarray(c, np.float32).reshape(-1, 1, 2) for c in corners],
                                             tuple(image_size), None, None, flags=flags)
    return Intrinsics(K, dist.ravel()[:5], tuple(int(v) for v in image_size), float(rms), len(corners))


def board_pose(corners: np.ndarray, K: np.ndarray, dist: np.ndarray, board: Chessboard = CALIB_BOARD) -> np.ndarray:
    """X_CB: the board in the camera, by solvePnP (iterative LM)."""
    ok, rvec, tvec = cv2.solvePnP(board.object_points(), np.asarray(corners, np.float32).reshape(-1, 1, 2), K, dist,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("solvePnP failed on the board corners")
    return make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())


# --------------------------------------------------------------- hand-eye
def calibrate_hand_eye(X_WH: list[np.ndarray], X_CB: list[np.ndarray], method: str = DEFAULT_HAND_EYE_METHOD) -> np.ndarray:
    """X_HC from gripper poses (FK) and board poses (solvePnP), AX = XB."""
    if method not in HAND_EYE_METHODS:
        raise ValueError(f"unknown hand-eye method {method!r}; known: {', '.join(HAND_EYE_METHODS)}")
    if len(X_WH) != len(X_CB) or len(X_WH) < 3:
        raise ValueError(f"need at least 3 paired gripper/board poses (got {len(X_WH)}, {len(X_CB)})")
    R, t = cv2.calibrateHandEye([X[:3, :3] for X in X_WH], [X[:3, 3] for X in X_WH],
                                [X[:3, :3] for X in X_CB], [X[:3, 3] for X in X_CB], method=HAND_EYE_METHODS[method])
    return make_pose(R, t.ravel())


def board_spread(X_WH: list[np.ndarray], X_CB: list[np.ndarray], X_HC: np.ndarray) -> tuple[float, float]:
    """Truth-free residual of a hand-eye solution: RMS scatter of the board's
    world pose X_WH X_HC X_CB over the views, (m, rad). The board does not
    move, so a correct X_HC makes it small."""
    X_WB = [Xh @ X_HC @ Xc for Xh, Xc in zip(X_WH, X_CB)]
    X_mean = mean_pose(X_WB)
    ang = [np.arccos(np.clip((np.trace(X_mean[:3, :3].T @ X[:3, :3]) - 1) / 2, -1, 1)) for X in X_WB]
    d = np.array([X[:3, 3] - X_mean[:3, 3] for X in X_WB])
    return float(np.sqrt(np.mean(np.sum(d**2, 1)))), float(np.sqrt(np.mean(np.square(ang))))


def mean_pose(Xs: list[np.ndarray]) -> np.ndarray:
    """Chordal mean of poses: mean position, rotation projected onto SO(3)."""
    U, _, Vt = np.linalg.svd(sum(X[:3, :3] for X in Xs))
    return make_pose(U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt, np.mean([X[:3, 3] for X in Xs], axis=0))


@dataclass(frozen=True)
class Refined:
    K: np.ndarray
    dist: np.ndarray
    X_HC: np.ndarray
    X_WB: np.ndarray
    """The board's world pose (a by-product)."""
    rms: float
    """Reprojection RMS over all views (px)."""


def refine_wrist_calibration(corners: list[np.ndarray], X_WH: list[np.ndarray], K: np.ndarray, dist: np.ndarray,
                             X_HC: np.ndarray, board: Chessboard = CALIB_BOARD) -> Refined:
    """Joint reprojection refinement of K, distortion (k1, k2, p1, p2), X_HC
    and the board's world pose X_WB over all views, gripper poses fixed at
    their forward kinematics (scipy least squares from the closed-form
    solutions). The robot's metric motion pins the focal length against the
    board distance, which single-camera calibration leaves loose."""
    from scipy.optimize import least_squares

    obj = board.object_points().astype(float)
    uv = np.concatenate([np.asarray(c, float).reshape(-1, 2) for c in corners])
    X_WB0 = mean_pose([Xh @ X_HC @ board_pose(c, K, dist, board) for Xh, c in zip(X_WH, corners)])

    def unpack(x):
        Kx = np.array([[x[0], 0, x[2]], [0, x[1], x[3]], [0, 0, 1]])
        return (Kx, np.r_[x[4:8], 0.0], make_pose(cv2.Rodrigues(x[8:11])[0], x[11:14]),
                make_pose(cv2.Rodrigues(x[14:17])[0], x[17:20]))

    def residual(x):
        Kx, dx, X_hc, X_wb = unpack(x)
        out = []
        for Xh in X_WH:
            X_CB = inv(X_hc) @ inv(Xh) @ X_wb
            out.append(cv2.projectPoints(obj, cv2.Rodrigues(X_CB[:3, :3])[0], X_CB[:3, 3], Kx, dx)[0].reshape(-1, 2))
        return (np.concatenate(out) - uv).ravel()

    x0 = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.asarray(dist, float)[:4], cv2.Rodrigues(X_HC[:3, :3])[0].ravel(),
               X_HC[:3, 3], cv2.Rodrigues(X_WB0[:3, :3])[0].ravel(), X_WB0[:3, 3]]
    sol = least_squares(residual, x0, x_scale="jac", method="lm")
    Kx, dx, X_hc, X_wb = unpack(sol.x)
    return Refined(Kx, dx, X_hc, X_wb, float(np.sqrt(np.mean(np.sum(sol.fun.reshape(-1, 2) ** 2, axis=1)))))


# ------------------------------------------------------------ collection
def board_view_poses(X_WB: np.ndarray, R_WC_ref: np.ndarray, n: int, seed: int = 0, board: Chessboard = CALIB_BOARD,
                     K: np.ndarray = WRIST_K_NOMINAL, image_size: tuple[int, int] = (WRIST_W, WRIST_H),
                     distance: tuple[float, float] = (0.25, 0.45), max_tilt_deg: float = 30.0,
                     max_roll_deg: float = 40.0, max_aim_offset: float = 0.07, margin_px: float = 5.0) -> list[np.ndarray]:
    """Camera poses X_WC viewing the (nominal) board: tilted up to
    ``max_tilt_deg`` from its normal in every direction, rolled about the
    optical axis from ``R_WC_ref``, at ``distance``, aimed off-centre so the
    board visits the whole image; each keeps the whole plate inside the
    image by ``margin_px`` with the nominal K."""
    rng = np.random.default_rng(seed)
    c, s = board.center_B(), board.square
    e = s + board.margin  # the plate's edge beyond the inner corners
    outline = np.array([[-e, -e, 0], [(board.cols - 1) * s + e, -e, 0], [-e, (board.rows - 1) * s + e, 0],
                        [(board.cols - 1) * s + e, (board.rows - 1) * s + e, 0]])
    n_B = np.array([0.0, 0.0, -1.0])  # towards the viewer
    poses: list[np.ndarray] = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        tilt = np.radians(max_tilt_deg) * np.sqrt(rng.uniform(0.1, 1.0))
        az = rng.uniform(0, 2 * np.pi)
        d_B = np.cos(tilt) * n_B + np.sin(tilt) * np.array([np.cos(az), np.sin(az), 0.0])
        aim_B = c + np.r_[rng.uniform(-max_aim_offset, max_aim_offset, 2), 0.0]
        eye_W = (X_WB @ np.r_[aim_B + rng.uniform(*distance) * d_B, 1.0])[:3]
        z = (X_WB @ np.r_[aim_B, 1.0])[:3] - eye_W
        z /= np.linalg.norm(z)
        # Minimal rotation of the reference optical axis onto z, then a roll.
        axis = np.cross(R_WC_ref[:, 2], z)
        ang = np.arctan2(np.linalg.norm(axis), R_WC_ref[:, 2] @ z)
        R_tilt = rotvec_to_R(axis / max(np.linalg.norm(axis), 1e-12) * ang)
        X_WC = make_pose(R_tilt @ R_WC_ref @ rot_z(np.radians(rng.uniform(-max_roll_deg, max_roll_deg))), eye_W)
        uv = project(K, inv(X_WC) @ X_WB, outline)
        if np.all((uv > margin_px) & (uv < np.array(image_size) - margin_px)):
            poses.append(X_WC)
    if len(poses) < n:
        raise ValueError(f"only {len(poses)} of {n} board views fit the image; relax distance/tilt/aim")
    return poses


@dataclass
class BoardView:
    image: np.ndarray
    """Wrist image (RGB uint8)."""
    q: np.ndarray
    """Joint positions at the image (rad)."""
    X_WH: np.ndarray
    """Hand pose from forward kinematics of q."""


def collect_board_views(arm, model, X_WB_nominal: np.ndarray, n: int, seed: int = 0, camera: str = "wrist",
                        settle_steps: int = 10, progress: Callable[[], None] | None = None, **view_kw) -> list[BoardView]:
    """Drive the wrist camera to ``n`` board views (``board_view_poses`` about
    the board's nominal pose, camera mount from CAD) and record image and
    joint positions at each. ``arm`` is a :class:`vfi.control.motion.Arm`
    with ``observe(cameras)``; ``model`` a PandaModel for forward kinematics."""
    from vfi.control.motion import move_linear

    q0 = arm.observe().q
    X_HT = inv(model.frame_pose(q0, HAND_FRAME)) @ arm.tool_pose()
    R_WC_ref = (model.frame_pose(q0, HAND_FRAME) @ X_HC_CAD)[:3, :3]
    views = []
    for X_WC in board_view_poses(X_WB_nominal, R_WC_ref, n, seed, **view_kw):
        X_WT = X_WC @ inv(X_HC_CAD) @ X_HT
        move_linear(arm, X_WT, speed=0.3, ang_speed=1.5, pos_tol=5e-4, ang_tol=np.radians(0.3), max_settle_steps=30)
        for _ in range(settle_steps):
            arm.step(X_WT)
        obs = arm.observe((camera,))
        views.append(BoardView(obs.cameras[camera].image, obs.q.copy(), model.frame_pose(obs.q, HAND_FRAME)))
        if progress is not None:
            progress()
    return views
