import numpy as np
import pytest

from vfi import geometry as g


def test_quaternion_round_trip_and_rotvec():
    rng = np.random.default_rng(0)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(w)
        R = g.rotvec_to_R(w)
        assert np.allclose(g.quat_wxyz_to_R(g.R_to_quat_wxyz(R)), R, atol=1e-9)
        assert np.allclose(g.R_to_rotvec(R), w, atol=1e-7)


def test_euler_round_trip():
    abg = np.radians([7.0, -4.0, 9.0])
    assert np.allclose(g.R_to_euler_xyz(g.euler_xyz_to_R(*abg)), abg)


def test_pose_error_eq8():
    X = g.make_pose(g.rot_z(np.radians(3.0)), [0.001, 0.002, 0.0])
    eps_pos, eps_ori = g.pose_error(X, np.eye(4))
    assert eps_pos == pytest.approx(np.sqrt(5) * 1e-3)
    assert np.degrees(eps_ori) == pytest.approx(3.0)


def test_camera_convention_conversion():
    # A SAPIEN camera at the origin looking along +x (its forward axis): the
    # OpenCV optical axis must be +x in the world, image x right = world -y.
    X_cv = g.sapien_cam_to_cv(np.eye(4))
    assert np.allclose(X_cv[:3, 2], [1, 0, 0])
    assert np.allclose(X_cv[:3, 0], [0, -1, 0])
    assert np.allclose(X_cv[:3, 1], [0, 0, -1])
    assert np.allclose(g.cv_cam_to_sapien(X_cv), np.eye(4))


def test_project_backproject_inverse():
    K = np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]])
    X_WC = g.look_at(np.array([0.0, 0, 1.0]), np.array([0.05, 0.02, 0.0]))
    p = np.array([[0.03, -0.01, 0.02], [0.0, 0.0, 0.0]])
    uv = g.project(K, g.inv(X_WC), p)
    z = g.transform_points(g.inv(X_WC), p)[:, 2]
    assert np.allclose(g.transform_points(X_WC, g.backproject(K, uv, z)), p)
