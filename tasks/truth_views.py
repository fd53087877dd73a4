"""Truth-side helpers for perception data and references (tasks only):
socket boxes projected with the true camera pose and intrinsics (the
reference that isolates the pose stages from the detector) and the 4x-focal
wrist render that is the super-resolution network's target."""

from __future__ import annotations

import numpy as np

from tasks.datasets import socket_outlines
from vfi.geometry import inv


def true_socket_boxes(env) -> list[tuple[str, tuple[float, float, float, float]]]:
    """(type, (u0, v0, u1, v1)) of every port, left to right: the bounding box
    of the projected shell outline, the detector's own label (centred on the
    socket origin)."""
    return [(t, (*uv.min(0), *uv.max(0))) for t, uv in zip(env.layout.types, socket_outlines(env))]


def render_wrist_x4(env, u0: int, v0: int) -> np.ndarray:
    """Noise-free RGB render of the wrist view window [u0, u0 + W/4) x
    [v0, v0 + H/4) of the normal image at 4x resolution: the same camera with
    4x focal lengths and the principal point moved to the window, so that
    4x4 high-res pixels cover one normal pixel. SAPIEN's principal point is
    in pixel-edge coordinates (pixel i spans [i, i + 1]): the window's edge
    u0 maps to 0 and the scaling is exact, with no (s - 1) / 2 term; that
    term belongs to OpenCV's centre convention and shifted the targets by
    3/8 px."""
    cam = env.scene.sensors["wrist"].camera._render_cameras[0]
    fx, fy, cx, cy = cam.fx, cam.fy, cam.cx, cam.cy
    try:
        cam.set_focal_lengths(4 * fx, 4 * fy)
        cam.set_principal_point(4 * (cx - u0), 4 * (cy - v0))
        env.scene.update_render()
        cam.take_picture()
        return (np.clip(cam.get_picture("Color")[..., :3], 0, 1) * 255).astype(np.uint8)
    finally:
        cam.set_focal_lengths(fx, fy)
        cam.set_principal_point(cx, cy)


def superres_pairs(env, seeds, rng: np.random.Generator, heights=(0.25, 0.35)) -> tuple[list, list]:
    """(low-res, high-res) training pairs for the ESPCN: per episode seed the
    arm goes to a jittered detection pose above the nominal panel, the normal
    wrist render (with the sensor's noise) is cropped to a W/4 x H/4 window
    around a random port and the 4x-focal render of that window is the target."""
    from tasks.interface import CellArm
    from vfi.control.motion import camera_above_pose, move_linear
    from vfi.hardware import WRIST_H, WRIST_W, X_HC_CAD

    lo, hi = [], []
    w, h = WRIST_W // 4, WRIST_H // 4
    for s in seeds:
        env.reset(seed=int(s))
        arm = CellArm(env)
        X_WH = arm.tool_pose() @ inv(arm.X_HT)
        target = np.asarray(env.cell.panel_xyz) + np.r_[rng.uniform(-0.02, 0.02, 2), 0.0]
        move_linear(arm, camera_above_pose(target, rng.uniform(*heights), X_WH[:3, :3], X_HC_CAD, arm.X_HT))
        img = env.render_cameras(("wrist",))["wrist"].image
        boxes = true_socket_boxes(env)
        u0_, v0_, u1_, v1_ = boxes[int(rng.integers(len(boxes)))][1]
        u0 = int(np.clip((u0_ + u1_) / 2 - w / 2 + rng.uniform(-w / 4, w / 4), 0, WRIST_W - w))
        v0 = int(np.clip((v0_ + v1_) / 2 - h / 2 + rng.uniform(-h / 4, h / 4), 0, WRIST_H - h))
        lo.append(img[v0:v0 + h, u0:u0 + w].copy())
        hi.append(render_wrist_x4(env, u0, v0))
    return lo, hi
