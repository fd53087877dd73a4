"""Seed 002 approach-phase measurement (vfi.perception.approach)."""

import numpy as np
import pytest

from vfi.config import CellConfig
from vfi.connectors import get_spec
from vfi.geometry import make_pose, rot_z
from vfi.hardware import MONO_H, MONO_W, mono_camera_poses, mono_K
from vfi.perception.approach import MonoCamera, approach_estimate, nominal_G, tilt_from_angles

CAMS = [MonoCamera(mono_K(), X) for X in mono_camera_poses(CellConfig().panel_xyz)]
X_WS = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.08]))
X_WT = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.09]))


def test_tilt_from_image_angles_round_trip():
    # A plug axis tilted about world x and y, seen by both nominal cameras.
    for tilt in ([np.radians(2.0), 0.0], [0.0, np.radians(-3.0)], [np.radians(1.5), np.radians(2.5)]):
        axis = np.array([np.sin(tilt[1]), -np.sin(tilt[0]), 1.0])
        axis /= np.linalg.norm(axis)
        angles = []
        for cam in CAMS:
            p0 = np.array([0.55, 0.0, 0.09])
            uv = cam.project(np.array([p0, p0 + 0.01 * axis]))
            up = cam.project(np.array([p0, p0 + 0.01 * np.array([0, 0, 1.0])]))
            d, dv = uv[1] - uv[0], up[1] - up[0]
            # Line.angle_deg convention: atan(du/dv), against the vertical's.
            angles.append(np.degrees(np.arctan(d[0] / d[1]) - np.arctan(dv[0] / dv[1])))
        assert tilt_from_angles(np.array(angles), CAMS) == pytest.approx(tilt, abs=np.radians(0.1))


def test_nominal_calibration_is_two_perpendicular_axes():
    G = nominal_G(CAMS, X_WT)
    # ~0.31 mm/px; each camera sees one world axis (azimuths 90 and 180 deg).
    assert 1 / np.linalg.norm(G[0]) == pytest.approx(3.1e-4, rel=0.05)
    assert abs(G[0, 1]) < 0.05 * abs(G[0, 0]) and abs(G[1, 0]) < 0.05 * abs(G[1, 1])


@pytest.mark.parametrize("img", [np.full((MONO_H, MONO_W), 128, np.uint8), np.full((MONO_H, MONO_W), 255, np.uint8)])
def test_blank_or_saturated_frames_give_a_reason_and_no_correction(img):
    est = approach_estimate([[img, img]], CAMS, X_WT, X_WS, get_spec("hdmi"))
    assert est.E_W is None and not est.correct and est.confidence == 0.0
    assert est.failure.startswith("no edge: camera 1") and ("blank" in est.failure or "saturated" in est.failure)


@pytest.mark.sim
def test_rj45_offset_measured_from_both_cameras():
    import gymnasium as gym

    import tasks  # noqa: F401
    from tasks.interface import CellArm
    from vfi.control.motion import move_linear, pre_insertion_pose

    cell = CellConfig()
    env = gym.make("VfiPanelInsert-v1", socket_type="rj45", cell=cell, obs_mode="none", reward_mode="sparse").unwrapped
    env.reset(seed=3, options=dict(panel_pose=dict(dxyz=(0.01, -0.02, 0), abg_deg=(0, 0, 0))))
    arm = CellArm(env)
    X_Ws = env.target_socket_pose  # the coarse pose stand-in: the step must find the plug's offset itself
    X_goal = make_pose(p=np.array([0.0006, -0.0004, 0.0])) @ pre_insertion_pose(X_Ws, 0.01)
    assert move_linear(arm, X_goal).ok
    frames = env.render_cameras(("mono1", "mono2"))
    est = approach_estimate([[frames["mono1"].image, frames["mono2"].image]], CAMS, arm.tool_pose(), X_Ws, env.connector)
    assert est.failure is None
    E_true = (env.plug_pose()[:3, 3] - X_Ws[:3, 3])[:2]
    assert np.abs(est.E_W - E_true).max() < 0.25e-3
    assert est.correct  # 0.7 mm exceeds the 0.4 mm chamfer: seed 002 corrects before contact
    env.close()
