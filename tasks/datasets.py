"""Detector data set from the cell: wrist RGB renders with per-socket boxes.

The stand-in for Zhang et al.'s hand labelling (III-A). Each socket's box is the
projection (true camera pose and intrinsics) of its shell outline on the face,
``builders.shell_ring``: the rectangle a person would draw around the opening
and shell. Segmentation decides visibility: the fraction of that outline's
pixels that show the panel (entity ids, channel 1 of SAPIEN's
``Segmentation`` picture) inside the image.

Why projection rather than per-shape segmentation boxes: the per-render-shape
ids (channel 0) do separate the ports, but a port's visuals are not its
outline: its full-height back slab shows at the panel's side faces, and the
face boxes around the opening are merged with the panel material (the shell
ring has no visual of its own), so segmentation bounding boxes came out 2-3x
too tall. Truth is read only here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from tasks import make_env
from tasks.builders import shell_ring
from tasks.panel_insert import PanelInsertEnv
from vfi.connectors import CONNECTORS, MM
from vfi.control.robot_model import HOME_Q, PandaModel
from vfi.geometry import inv, make_pose, project, rot_x, rotvec_to_R
from vfi.hardware import DETECT_HEIGHT, WRIST_H, WRIST_W, X_HC_CAD
from vfi.perception.detector_data import DATASET_SCHEMA, save_labels

MIN_VISIBLE = 0.25
"""A socket with less of its outline visible (in the image, unoccluded) is
not labelled."""
TRUNCATED_BELOW = 0.6
"""A labelled socket with less of its outline visible is flagged
``truncated`` (cut by the border or occluded; ignored when scoring)."""


@dataclass(frozen=True)
class ViewJitter:
    """Wrist-camera viewpoint spread around the detection pose."""

    dx_range: tuple[float, float] = (-0.075, 0.035)
    """Camera offset from above the nominal panel centre along the hand's x
    axis (m): covers both 'hand above the centre' (-0.065) and 'camera above
    the centre' (0)."""
    dy: float = 0.04
    """Camera offset along the hand's y axis, uniform in [-dy, dy] (m)."""
    height_range: tuple[float, float] = (0.24, 0.37)
    """Camera height above the nominal panel face (m)."""
    tilt_deg: float = 10.0
    """Tilt of the optical axis from straight down, about a random horizontal axis."""
    roll_deg: float = 15.0
    """Rotation about the optical axis, uniform in [-r, r]."""


def detection_hand_pose(cell, dx: float = 0.0, dy: float = 0.0, height: float = DETECT_HEIGHT,
                        R_tilt: np.ndarray | None = None) -> np.ndarray:
    """X_WH putting the (CAD) wrist camera ``height`` above the nominal panel
    face, offset (dx, dy) along the hand's x/y axes, looking down."""
    R_WH = rot_x(np.pi) @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # z_H down, x_H along world y
    R_WH = R_WH if R_tilt is None else R_tilt @ R_WH
    p_c = np.asarray(cell.panel_xyz, float) + np.array([0, 0, height]) + R_WH[:, 0] * dx + R_WH[:, 1] * dy
    X_WC = make_pose(R_WH, p_c)
    return X_WC @ inv(X_HC_CAD)


def ik_hand(model: PandaModel, X_WH: np.ndarray, q0: np.ndarray = HOME_Q, iters: int = 200) -> np.ndarray:
    """Damped least-squares IK of the hand frame (tool = hand)."""
    q = np.r_[np.asarray(q0, float), 0.004, 0.004]
    for _ in range(iters):
        st = model.state(q, np.zeros_like(q))
        X = st.X_WT
        e_p = X_WH[:3, 3] - X[:3, 3]
        R_err = X_WH[:3, :3] @ X[:3, :3].T
        w = np.array([R_err[2, 1] - R_err[1, 2], R_err[0, 2] - R_err[2, 0], R_err[1, 0] - R_err[0, 1]]) / 2
        e = np.r_[e_p, w]
        if np.linalg.norm(e_p) < 1e-6 and np.linalg.norm(w) < 1e-6:
            break
        J = st.J
        q[:7] += J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
    return q[:7]


def socket_outlines(env: PanelInsertEnv) -> list[np.ndarray]:
    """Each port's shell outline projected into the wrist image (4x2 pixels),
    true camera pose and intrinsics: the housing, as drawn and seen."""
    X_CW = inv(env.true_camera_pose("wrist"))
    K = env.true_intrinsics("wrist")
    out = []
    for t, X_Ws in zip(env.layout.types, env.housing_poses()):
        r = shell_ring(CONNECTORS[t])
        c = np.array([[r.cx + sx * r.w / 2, r.cy + sy * r.h / 2, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) * MM
        out.append(project(K, X_CW, (X_Ws @ np.c_[c, np.ones(4)].T)[:3].T))
    return out


def label_frame(env: PanelInsertEnv, entity_ids: np.ndarray) -> list[dict]:
    """Per-port labels of the last wrist render (``entity_ids``: channel 1 of
    its segmentation picture)."""
    panel_px = entity_ids == env.panel._objs[0].per_scene_id
    H, W = panel_px.shape
    labels = []
    for i, (t, uv) in enumerate(zip(env.layout.types, socket_outlines(env))):
        area = float(cv2.contourArea(uv.astype(np.float32)))
        mask = np.zeros((H, W), np.uint8)
        cv2.fillConvexPoly(mask, np.round(uv * 16).astype(np.int32), 1, shift=4)
        visible = float((panel_px & (mask > 0)).sum()) / max(area, 1.0)
        if visible < MIN_VISIBLE:
            continue
        lo = np.clip(uv.min(0), 0, [W, H])
        hi = np.clip(uv.max(0), 0, [W, H])
        labels.append(dict(box=[round(float(v), 1) for v in (*lo, *hi)], type=t, port=i,
                           visible=round(min(visible, 1.0), 3), truncated=bool(visible < TRUNCATED_BELOW)))
    return labels


def render_view(env: PanelInsertEnv, model: PandaModel, seed: int, X_WH: np.ndarray) -> tuple[np.ndarray, list[dict]]:
    """Reset episode ``seed`` with the hand at X_WH (IK, no motion) and render
    the wrist image (with the cell's noise) and its socket labels."""
    q = ik_hand(model, X_WH)
    env.reset(seed=seed, options=dict(qpos=np.r_[q, 0.004, 0.004]))
    frame = env.render_cameras(("wrist",))["wrist"]
    cam = env.scene.sensors["wrist"].camera._render_cameras[0]
    return frame.image, label_frame(env, cam.get_picture("Segmentation")[..., 1])


def render_dataset(out: str, n: int, seed: int, jitter: ViewJitter = ViewJitter(), cell=None,
                   splits: tuple[float, float] = (0.72, 0.18), progress=None) -> dict:
    """Render ``n`` labelled wrist images with episode seeds ``seed .. seed+n-1``
    (target type cycling through the library) into ``out``; write labels.json.
    The first ``round(0.72 n)`` are train, the next ``round(0.18 n)`` val, the
    rest test (Zhang et al.: 72/18/10 of 100)."""

    import tasks  # noqa: F401
    from vfi.config import CellConfig

    cell = cell or CellConfig()
    os.makedirs(out, exist_ok=True)
    types = list(CONNECTORS)
    envs = {t: make_env(t, cell) for t in types}
    model = PandaModel()
    n_train, n_val = round(splits[0] * n), round(splits[1] * n)
    images = []
    it = range(n) if progress is None else progress(range(n))
    for i in it:
        s = seed + i
        env = envs[types[s % len(types)]].unwrapped
        rng = np.random.default_rng([s, 77])
        axis = rng.normal(size=3)
        axis[2] = 0.0
        R_tilt = rotvec_to_R(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, jitter.tilt_deg)))
        roll = rng.uniform(-jitter.roll_deg, jitter.roll_deg)
        dx, dy = rng.uniform(*jitter.dx_range), rng.uniform(-jitter.dy, jitter.dy)
        height = rng.uniform(*jitter.height_range)
        X_WH = detection_hand_pose(cell, dx, dy, height, R_tilt)
        X_WH = X_WH @ X_HC_CAD @ make_pose(rotvec_to_R(np.array([0, 0, np.radians(roll)]))) @ inv(X_HC_CAD)
        rgb, sockets = render_view(env, model, s, X_WH)
        name = f"{i:05d}.png"
        cv2.imwrite(os.path.join(out, name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        split = "train" if i < n_train else "val" if i < n_train + n_val else "test"
        images.append(dict(file=name, split=split, episode_seed=int(s), target=env.connector.name,
                           view=dict(dx=round(float(dx), 4), dy=round(float(dy), 4), height=round(float(height), 4),
                                     roll_deg=round(float(roll), 2)),
                           sockets=sockets))
    for e in envs.values():
        e.close()
    meta = dict(types=types, image_size=[WRIST_W, WRIST_H], seed=seed, n=n,
                labelling="projected shell outline (true camera); visibility from segmentation entity ids",
                jitter=jitter.__dict__, cell=cell.to_dict())
    path = save_labels(out, meta, images)
    return dict(schema=DATASET_SCHEMA, labels=path, n=n, n_train=n_train, n_val=n_val, n_test=n - n_train - n_val,
                sockets=sum(len(im["sockets"]) for im in images),
                truncated=sum(s["truncated"] for im in images for s in im["sockets"]))
