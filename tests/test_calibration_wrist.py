import json

import cv2
import numpy as np
import pytest

from calibration.wrist import (
    DEFAULT_CALIBRATION_PATH,
    HAND_EYE_METHODS,
    Intrinsics,
    WristCalibration,
    board_spread,
    board_view_poses,
    calibrate_hand_eye,
    calibrate_intrinsics,
    find_board_corners,
    load_wrist_calibration,
    nominal_wrist_calibration,
    refine_wrist_calibration,
)
from vfi.calib_io import CalibrationError
from vfi.geometry import inv, make_pose, pose_error, project, rot_x, rot_z, rotvec_to_R
from vfi.hardware import CALIB_BOARD, WRIST_K_NOMINAL, X_HC_CAD, calib_board_pose_nominal

K_TRUE = np.array([[609.1, 0, 321.7], [0, 601.8, 238.4], [0, 0, 1]])
DIST_TRUE = np.array([0.03, -0.05, 0.0004, -0.0003, 0.0])
X_HC_TRUE = X_HC_CAD @ make_pose(rotvec_to_R(np.radians([0.3, -0.25, 0.2])), np.array([0.0006, -0.0004, 0.0005]))
X_WB = calib_board_pose_nominal()


def _synthetic(n=20, noise=0.06, seed=0):
    """Board corners seen from n robot poses (camera = hand x true mount)."""
    rng = np.random.default_rng(seed)
    X_WC = board_view_poses(X_WB, rot_z(np.pi / 2) @ rot_x(np.pi), n, seed=seed)
    X_WH = [X @ inv(X_HC_TRUE) for X in X_WC]
    corners = []
    for X in X_WC:
        X_CB = inv(X) @ X_WB
        uv = cv2.projectPoints(CALIB_BOARD.object_points(), cv2.Rodrigues(X_CB[:3, :3])[0], X_CB[:3, 3], K_TRUE,
                               DIST_TRUE)[0].reshape(-1, 2)
        corners.append((uv + rng.normal(0, noise, uv.shape)).astype(np.float32))
    return X_WH, corners


def test_view_poses_keep_the_board_in_view_within_tilt_and_distance():
    R_ref = rot_z(np.pi / 2) @ rot_x(np.pi)
    poses = board_view_poses(X_WB, R_ref, 25, seed=3)
    n_W = -X_WB[:3, 2]
    c_W = (X_WB @ np.r_[CALIB_BOARD.center_B(), 1])[:3]
    for X in poses:
        uv = project(WRIST_K_NOMINAL, inv(X) @ X_WB, CALIB_BOARD.object_points())
        assert np.all((uv > 0) & (uv < [640, 480]))
        assert np.degrees(np.arccos(-X[:3, 2] @ n_W)) < 33.0
        assert 0.24 < np.linalg.norm(X[:3, 3] - c_W) < 0.47
    tilts = [np.degrees(np.arccos(-X[:3, 2] @ n_W)) for X in poses]
    assert max(tilts) > 20.0


def test_intrinsics_hand_eye_and_refinement_recover_synthetic_truth():
    X_WH, corners = _synthetic()
    intr = calibrate_intrinsics(corners, (640, 480))
    assert intr.rms < 0.12 and intr.n_views == 20
    assert np.allclose(np.diag(intr.K)[:2], np.diag(K_TRUE)[:2], rtol=1.5e-3)
    assert np.allclose(intr.K[:2, 2], K_TRUE[:2, 2], atol=1.0)
    from calibration.wrist import board_pose

    X_CB = [board_pose(c, intr.K, intr.dist) for c in corners]
    for m in HAND_EYE_METHODS:
        X = calibrate_hand_eye(X_WH, X_CB, m)
        e_p, e_r = pose_error(X, X_HC_TRUE)
        assert e_p < 1e-3 and np.degrees(e_r) < 0.1, m
        assert board_spread(X_WH, X_CB, X)[0] < 1e-3
    # A wrong mount scatters the (static) board in the world.
    assert board_spread(X_WH, X_CB, X_HC_CAD)[0] > 2 * board_spread(X_WH, X_CB, X)[0]
    r = refine_wrist_calibration(corners, X_WH, intr.K, intr.dist, calibrate_hand_eye(X_WH, X_CB))
    e_p, e_r = pose_error(r.X_HC, X_HC_TRUE)
    # Translation is pinned by the robot's motion; the rotation trades against
    # the principal point (0.3 px ~ 0.03 deg) as in any calibration.
    assert e_p < 1e-4 and np.degrees(e_r) < 0.08
    assert np.allclose(np.diag(r.K)[:2], np.diag(K_TRUE)[:2], atol=0.2) and np.allclose(r.K[:2, 2], K_TRUE[:2, 2], atol=0.8)
    assert r.rms < 0.09
    assert pose_error(r.X_WB, X_WB)[0] < 2e-4


def test_solvers_need_enough_views():
    X_WH, corners = _synthetic(3)
    with pytest.raises(ValueError, match="at least 4"):
        calibrate_intrinsics(corners, (640, 480))
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_hand_eye(X_WH[:2], X_WH[:2])
    with pytest.raises(ValueError, match="unknown hand-eye method"):
        calibrate_hand_eye(X_WH, X_WH, "magic")


def _board_image(X_CB: np.ndarray, K: np.ndarray, ppm: float = 8000.0) -> np.ndarray:
    """Grey image of the board (black outer square at corner 0) seen from X_CB."""
    b = CALIB_BOARD
    o = b.square + b.margin  # texture origin: outer plate corner, in B
    W, H = int((b.cols + 1) * b.square * ppm + 2 * b.margin * ppm), int((b.rows + 1) * b.square * ppm + 2 * b.margin * ppm)
    tex = np.full((H, W), 215, np.uint8)
    for i in range(b.cols + 1):
        for j in range(b.rows + 1):
            if (i + j) % 2 == 0:
                x0, y0 = ((i - 1) * b.square + o) * ppm, ((j - 1) * b.square + o) * ppm
                tex[int(round(y0)):int(round(y0 + b.square * ppm)), int(round(x0)):int(round(x0 + b.square * ppm))] = 10
    # texture pixel (x, y) -> B point ((x + 0.5) / ppm - o, ...) -> image
    S = np.array([[1 / ppm, 0, 0.5 / ppm - o], [0, 1 / ppm, 0.5 / ppm - o], [0, 0, 1]])
    Hm = K @ np.column_stack([X_CB[:3, 0], X_CB[:3, 1], X_CB[:3, 3]]) @ S
    img = cv2.warpPerspective(tex, Hm, (640, 480), flags=cv2.INTER_AREA, borderValue=120)
    return cv2.GaussianBlur(img, (3, 3), 0.6)


@pytest.mark.parametrize("roll_deg", [0, 90, 180, 270])
def test_corners_come_back_in_canonical_order_at_any_roll(roll_deg):
    c = CALIB_BOARD.center_B()
    X_CB = make_pose(rot_z(np.radians(roll_deg)) @ rot_x(np.radians(15)), np.array([0, 0, 0.33])) @ make_pose(p=-c)
    uv = find_board_corners(_board_image(X_CB, WRIST_K_NOMINAL))
    assert uv is not None
    expect = project(WRIST_K_NOMINAL, X_CB, CALIB_BOARD.object_points())
    assert np.abs(uv - expect).max() < 0.5


def test_no_board_gives_none():
    assert find_board_corners(np.full((480, 640, 3), 128, np.uint8)) is None


def test_files_round_trip_and_bad_files_raise(tmp_path):
    X_WH, corners = _synthetic(8)
    intr = calibrate_intrinsics(corners, (640, 480))
    p = intr.save(str(tmp_path / "intr.json"))
    assert np.allclose(Intrinsics.load(p).K, intr.K)
    cal = WristCalibration(intr.K, intr.dist, X_HC_TRUE, (640, 480), intr.rms, "park+refined", 8)
    p = cal.save(str(tmp_path / "wrist.json"))
    back = load_wrist_calibration(p)
    assert np.allclose(back.K, cal.K) and np.allclose(back.X_HC, X_HC_TRUE) and back.method == "park+refined"
    with pytest.raises(CalibrationError, match="does not exist"):
        load_wrist_calibration(str(tmp_path / "missing.json"))
    (tmp_path / "bad.json").write_text('{"schema": "vfi.wrist_calibration", "K": [1, 2')
    with pytest.raises(CalibrationError, match="corrupt"):
        load_wrist_calibration(str(tmp_path / "bad.json"))
    with pytest.raises(CalibrationError, match="not a vfi.wrist_calibration"):
        load_wrist_calibration(str(tmp_path / "intr.json"))
    good = json.loads(open(p).read())
    for key, value, msg in (("X_HC", [0.0] * 15, "X_HC"), ("K", [-600, 0, 320, 0, 600, 240, 0, 0, 1], "camera matrix"),
                            ("X_HC", list(np.eye(4).ravel() * 2), "rigid"), ("method", "magic", "unknown hand-eye"),
                            ("dist", [0, 0, float("nan"), 0, 0], "dist"), ("n_views", "8", "n_views")):
        d = dict(good, **{key: value})
        (tmp_path / "m.json").write_text(json.dumps(d))
        with pytest.raises(CalibrationError, match=msg):
            load_wrist_calibration(str(tmp_path / "m.json"))
    d = dict(good)
    del d["X_HC"]
    (tmp_path / "m.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="missing field 'X_HC'"):
        load_wrist_calibration(str(tmp_path / "m.json"))


def test_nominal_and_shipped_calibration():
    nom = nominal_wrist_calibration()
    assert np.array_equal(nom.K, WRIST_K_NOMINAL) and np.array_equal(nom.X_HC, X_HC_CAD) and not nom.dist.any()
    cal = load_wrist_calibration(DEFAULT_CALIBRATION_PATH)
    e_p, e_r = pose_error(cal.X_HC, X_HC_CAD)
    # The cell's mount differs from CAD by ~1 mm / 0.4 deg; the shipped file must be near, not equal.
    assert 1e-5 < e_p < 3e-3 and np.degrees(e_r) < 1.0
    assert np.allclose(np.diag(cal.K)[:2], 605.0, rtol=0.01) and cal.n_views >= 12


@pytest.mark.sim
def test_calibration_in_the_cell_meets_acceptance():
    """Reduced collection (12 views): fx, fy within 0.5 %, X_HC within
    1 mm / 0.2 deg of the cell's truth."""
    from tasks import make_env
    from tasks.interface import CellArm

    env = u = make_env("hdmi")
    env.reset(seed=5, options=dict(calib_board=True))
    arm = CellArm(u)
    from calibration.wrist import board_pose, collect_board_views
    from vfi.control.robot_model import PandaModel

    views = collect_board_views(arm, PandaModel(), calib_board_pose_nominal(), 12, seed=5)
    corners = [find_board_corners(v.image) for v in views]
    keep = [i for i, c in enumerate(corners) if c is not None]
    assert len(keep) >= 10
    found, X_WH = [corners[i] for i in keep], [views[i].X_WH for i in keep]
    intr = calibrate_intrinsics(found, (640, 480))
    X0 = calibrate_hand_eye(X_WH, [board_pose(c, intr.K, intr.dist) for c in found])
    r = refine_wrist_calibration(found, X_WH, intr.K, intr.dist, X0)
    K_true = u.true_intrinsics_opencv("wrist")
    for K in (intr.K, r.K):
        assert np.allclose(np.diag(K)[:2], np.diag(K_true)[:2], rtol=5e-3)
    e_p, e_r = pose_error(r.X_HC, u.true_X_HC())
    assert e_p < 1e-3 and np.degrees(e_r) < 0.2
    assert pose_error(r.X_WB, u.true_board_pose())[0] < 2e-3
    # The default scene has no board and keeps its panel and clutter.
    env.reset(seed=5)
    assert not u.calib_board and len(u.distractors) == u.cell.n_distractors
    with pytest.raises(ValueError, match="calib_board"):
        env.reset(seed=5, options=dict(calib_board="yes"))
    env.close()
