"""ManiSkill task: insert a grasped connector plug into a port of a panel.

The ground truth of the project: only this package reads simulator state that
a real cell would not measure.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import sapien
import sapien.physx as physx
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import DefaultMaterialsConfig, SceneConfig, SimConfig

from tasks.builders import (
    panel_layout,
    panel_prims,
    plug_prims,
    port_poses_in_panel,
)
from tasks.robot import HOME_QPOS, IMPEDANCE_MODE, ROBOT_COLLISION_BIT, PandaVfi  # noqa: F401  (registers the agent)
from tasks.wrist_ft import FLANGE_LINK, FT_LINK, SensorJoint, sensor_joint, wrench_on_sensor
from vfi.cameras import active_set
from vfi.config import CellConfig
from vfi.connectors import CONNECTORS, MM, get_spec
from vfi.geometry import (
    R_to_quat_wxyz,
    cv_cam_to_sapien,
    euler_xyz_to_R,
    inv,
    look_at,
    make_pose,
    quat_wxyz_to_R,
    rot_z,
    rotvec_to_R,
    sapien_cam_to_cv,
    transform_points,
)
from vfi.hardware import (
    CALIB_BOARD,
    WRIST_H,
    WRIST_K_NOMINAL,
    WRIST_W,
    X_HC_CAD,
    calib_board_pose_nominal,
    mono_camera_poses,
    nominal_grasp,
    plug_com_from_tip,
)
from vfi.observation import CameraFrame, Observation
from vfi.sensors import DepthNoiseModel, FTSensorModel, ImageNoiseModel, TaredWrench, to_mono

PHYSX_TOLERANCE_LENGTH = 1e-4
"""PhysX's tolerance length (m) in the cell. It scales contact margins: the
default (0.1 m) gives ~0.5 mm margins, ten times the HDMI clearance, and plugs
stop on a ghost rim (docs/cell.md)."""

_engine: physx.PhysxEngine | None = None
_leases = 0


def _lease_engine() -> Callable[[], None]:
    """Hold a PhysX engine with the cell's tolerance length while a cell
    lives; returns its release (idempotent). PhysX has one engine per
    process, made with the first scene and kept while any scene or holder
    lives: the cell makes it before its first scene, and lets it go with its
    last cell, so that a stock task made afterwards gets PhysX's defaults
    (docs/maniskill.md). Not made at import: importing vfi changes no other
    task's physics. SAPIEN caches the collision meshes it cooked, with the
    engine's tolerances (a later scene reuses them): the cache is emptied
    when the cell's engine is made and when it goes."""
    global _engine, _leases
    if _leases == 0:
        physx.clear_cache()
        _engine = physx.PhysxEngine(PHYSX_TOLERANCE_LENGTH, 0.2)
    _leases += 1
    held = [True]

    def release() -> None:
        global _engine, _leases
        if held[0]:
            held[0] = False
            _leases -= 1
            if _leases == 0:
                physx.clear_cache()
                _engine = None

    return release


MAX_LINEAR_VELOCITY = 10.0
"""m/s. PhysX derives a body's default velocity cap from the tolerance length
(100 x 1e-4 = 0.01 m/s here, measured): without raising it the arm crawls as
if heavily damped."""

SIM_FREQ = 500
"""Hz. The impedance law is stable at 500 Hz (marginal at 250 Hz)."""
CONTROL_FREQ = 50
CONTACT_OFFSET = 1e-4
"""Per-shape contact offset (m): 10 mm brought lead-in jams back, 0.02 mm
detected contacts too late (docs/cell.md)."""

OPENCV_TO_RENDERER_K = np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]])
"""Renderer K minus OpenCV K: SAPIEN's pixel i spans [i, i + 1] (its principal
point is in pixel-edge coordinates; tests/test_sim.py), OpenCV's is centred on i."""
MONO_CAMERAS = ("mono1", "mono2", "mono1_full", "mono2_full")
"""The fixed cameras' readouts: ``monoN`` reads the window around the tool
(`vfi.cameras.FixedCameraSpec.window_px`, supersampled: a CCD pixel
integrates light over its area, SAPIEN's rasteriser samples pixel centres,
so an edge would move in whole-pixel steps without it), the frame's
``origin`` its top-left pixel on the sensor; ``monoN_full`` the whole sensor,
binned to at most `PREVIEW_MAX_PX` across (illustrations)."""
PREVIEW_MAX_PX = 1100
"""Widest whole-sensor readout (px): a larger sensor is read binned."""
MONO_STROBE_TINT = (1.0, 1.0, 1.15 / 1.2)
"""Colour of the fixed cameras' lamps (times each camera's ``strobe``)."""
DENSE_REWARD_SCALE = 0.1
"""Distance (m) of the dense reward's tanh: its shaping term is 1 - tanh(d /
scale), d the plug tip's distance to the nearest target seat."""


def _rgb8(cam) -> np.ndarray:
    return (np.clip(cam.get_picture("Color")[..., :3], 0, 1) * 255).astype(np.uint8)


def _pose(X: np.ndarray) -> sapien.Pose:
    return sapien.Pose(p=X[:3, 3].astype(np.float32), q=R_to_quat_wxyz(X[:3, :3]).astype(np.float32))


def _raw_pose(X: np.ndarray) -> np.ndarray:
    """[p; q wxyz] of a 4x4, float32 (ManiSkill's raw pose)."""
    return np.r_[X[:3, 3], R_to_quat_wxyz(X[:3, :3])].astype(np.float32)


def _mat(p: Any) -> np.ndarray:
    """4x4 from a sapien.Pose or a (batched) ManiSkill Pose."""
    if isinstance(p, Pose):
        pp, q = p.p[0].cpu().numpy(), p.q[0].cpu().numpy()
    else:
        pp, q = np.asarray(p.p), np.asarray(p.q)
    return make_pose(quat_wxyz_to_R(q), pp)


def _hardware(cell: CellConfig) -> dict:
    """The cell's fixed hardware errors, drawn once from ``hardware_seed``."""
    rng = np.random.default_rng([cell.hardware_seed, 99])

    def small_rot(deg):
        axis = rng.normal(size=3)
        return rotvec_to_R(axis / np.linalg.norm(axis) * np.radians(deg))

    d = rng.normal(size=3)
    X_HC = X_HC_CAD @ make_pose(small_rot(cell.camera_mount_rot_err_deg), d / np.linalg.norm(d) * cell.camera_mount_err)
    e = cell.intrinsics_err
    Kw = WRIST_K_NOMINAL.copy()
    Kw[0, 0] *= 1 + rng.uniform(-e, e)
    Kw[1, 1] *= 1 + rng.uniform(-e, e)
    Kw[0, 2] += rng.uniform(-2, 2)
    Kw[1, 2] += rng.uniform(-2, 2)
    Km = [c.K(c.focal_px * (1 + rng.uniform(-e, e))) + OPENCV_TO_RENDERER_K for c in active_set().cameras]
    # The errors added later each draw from a stream of their own, so a cell
    # without them is drawn exactly as before.
    X_mono = [X @ _mount_error(np.random.default_rng([cell.hardware_seed, 98, i]), cell.mono_mount_err,
                               cell.mono_mount_rot_err_deg) for i, X in enumerate(mono_camera_poses(cell.panel_xyz))]
    X_HC_drifted = X_HC @ _mount_error(np.random.default_rng([cell.hardware_seed, 97]), cell.hand_eye_drift,
                                       cell.hand_eye_drift_deg)
    a = np.radians(cell.arm_joint_offset_deg)
    q_offset = np.random.default_rng([cell.hardware_seed, 96]).uniform(-a, a, 7)
    return dict(X_HC=X_HC_drifted, X_HC_at_calibration=X_HC, K_wrist=Kw, K_mono=Km, X_mono=X_mono,
                q_offset=q_offset, ft_seed=int(rng.integers(2**31)))


def _binning(c) -> int:
    """Pixels binned per side in camera ``c``'s whole-sensor readout."""
    return max(1, -(-c.width_px // PREVIEW_MAX_PX))


def _mount_error(rng: np.random.Generator, dist: float, deg: float) -> np.ndarray:
    """A rigid error of translation norm ``dist`` and rotation angle ``deg``,
    directions uniform (identity when both are zero)."""
    d, axis = rng.normal(size=3), rng.normal(size=3)
    return make_pose(rotvec_to_R(axis / np.linalg.norm(axis) * np.radians(deg)), d / np.linalg.norm(d) * dist)


@register_env("VfiPanelInsert-v1", max_episode_steps=1_000_000)
class PanelInsertEnv(BaseEnv):
    """
    **Task Description:**
    A Panda holds the plug of one connector type (``socket_type``) above a panel
    of 5 (``n_ports``) ports of at least three types, like the back of a small
    PC, and must seat the plug in a port of that type. Sensors: a wrist RGB-D
    camera (D435-like), two fixed monochrome cameras with perpendicular tilted
    axes, a wrist 6-axis F/T sensor between flange and hand.

    **Randomizations:**
    - port arrangement (types, order) per episode, the target type appearing once
      or twice, every type in the library at least once;
    - panel position within +-``panel_pos_range`` (x, y) and +-``panel_z_range``,
      roll/pitch/yaw within +-``panel_rot_range_deg`` each; reset option
      ``panel_pose=dict(dxyz=(..), abg_deg=(..))`` sets it exactly;
    - reset option ``calib_board=True``: the wrist-calibration scene, a
      chessboard (``vfi.hardware.CALIB_BOARD``) flat on the table, laid by
      hand (a few mm and degrees off its nominal pose); panel and clutter
      removed. Off (the default), no draw changes;
    - in-hand plug pose error (``grasp_pos_err``, ``grasp_rot_err_deg``);
      reset option ``grasp_error=dict(dxy=(..), rotvec=(..))`` sets it;
    - clutter objects, table colour, lighting;
    - sensor noise (depth, image, F/T) per episode; the camera mount error,
      intrinsics error and F/T bias are fixed per cell (``hardware_seed``);
    - conditions vision cannot fix (off by default): the fixed cameras' mount
      errors (``mono_mount_err``, ``mono_mount_rot_err_deg``), a wrist-camera
      knock after calibration (``hand_eye_drift``, ``hand_eye_drift_deg``),
      the encoders' joint zero offsets (``arm_joint_offset_deg``), all fixed
      per cell; the plug slipping in the fingers at first contact
      (``grasp_slip``, per episode); the target-type ports' mating cavities
      off their visible housings (``socket_cavity_err``,
      ``socket_cavity_yaw_deg``, per episode); a cell without the fixed
      cameras (``approach_cameras=False``).

    **Success Conditions:**
    - the plug tip is within ``seat_tolerance`` of the full insertion depth of a
      port of the target type (the back stop makes deeper impossible) and
      laterally within that opening's clearance.
    """

    SUPPORTED_ROBOTS = ["panda_vfi"]
    SUPPORTED_OBS_MODES = ("state", "state_dict", "none", "rgb")
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: PandaVfi

    def __init__(self, *args, socket_type: str = "hdmi", cell: CellConfig | None = None,
                 robot_uids="panda_vfi", control_mode: str = IMPEDANCE_MODE, **kwargs):
        for name, modes in (("reward_mode", self.SUPPORTED_REWARD_MODES), ("obs_mode", self.SUPPORTED_OBS_MODES)):
            if kwargs.get(name) not in (None, *modes):
                raise NotImplementedError(f"{name}={kwargs[name]!r}: {self.__class__.__name__} supports {', '.join(modes)}")
        self.connector = get_spec(socket_type)
        self.cell = (cell or CellConfig()).validate()
        self.cameras = active_set()
        self.hw = _hardware(self.cell)
        self._X_W_panel = np.eye(4)
        # A cell dropped without close() lets the engine go when collected.
        self._release_engine = _lease_engine()
        weakref.finalize(self, self._release_engine)
        super().__init__(*args, robot_uids=robot_uids, reconfiguration_freq=1, sim_backend="physx_cpu",
                         render_backend="cpu", control_mode=control_mode, **kwargs)

    def close(self):
        super().close()
        self._release_engine()

    # ------------------------------------------------------------------ config
    @property
    def _default_sim_config(self):
        return SimConfig(
            sim_freq=SIM_FREQ,
            control_freq=CONTROL_FREQ,
            scene_config=SceneConfig(
                contact_offset=CONTACT_OFFSET,
                rest_offset=0.0,
                solver_position_iterations=20,
                solver_velocity_iterations=1,
                enable_tgs=False,
                enable_pcm=True,
                bounce_threshold=0.2,
                sleep_threshold=1e-9,
            ),
            default_materials_config=DefaultMaterialsConfig(static_friction=0.2, dynamic_friction=0.15),
        )

    @property
    def _default_sensor_configs(self):
        hand = self.agent.robot.links_map["panda_hand"]
        wrist = CameraConfig(
            "wrist", pose=_pose(cv_cam_to_sapien(self.hw["X_HC"])), width=WRIST_W, height=WRIST_H,
            intrinsic=self.hw["K_wrist"], near=0.05, far=3.0, mount=hand, shader_pack="default",
        )
        monos, windows = [], []
        for i, (X, K, c) in enumerate(zip(self.hw["X_mono"], self.hw["K_mono"], self.cameras.cameras)):
            b = _binning(c)
            Kb = np.diag([1 / b, 1 / b, 1.0]) @ K
            monos.append(CameraConfig(f"mono{i + 1}", pose=_pose(cv_cam_to_sapien(X)), width=c.width_px // b,
                                      height=c.height_px // b, intrinsic=Kb, near=0.3, far=3.0, shader_pack="default"))
            # Same pose; its intrinsics are moved onto the tool window before
            # each exposure (_render_mono).
            n = c.window_px * c.supersample
            windows.append(CameraConfig(f"mono{i + 1}_window", pose=_pose(cv_cam_to_sapien(X)), width=n, height=n,
                                        intrinsic=K, near=0.3, far=3.0, shader_pack="default"))
        return [wrist, *monos, *windows]

    @property
    def _default_human_render_camera_configs(self):
        X = look_at(np.array([0.38, -0.28, 0.30]), np.asarray(self.cell.panel_xyz) + np.array([0.0, 0.0, 0.04]))
        # "insertion" is aimed at the target socket each episode (_aim_insertion_view).
        return [CameraConfig("overview", pose=_pose(cv_cam_to_sapien(X)), width=640, height=480,
                             fov=np.radians(45), near=0.05, far=5.0, shader_pack="default"),
                CameraConfig("insertion", pose=sapien.Pose(), width=640, height=480, fov=np.radians(24), near=0.02,
                             far=2.0, shader_pack="default")]

    def _aim_insertion_view(self) -> None:
        """Point the "insertion" camera at the target socket from beside it,
        level with its face: the view in which the plug going in is visible
        (the overview camera sees the hand, not the opening)."""
        X_Ws = self.target_socket_pose
        eye = X_Ws[:3, :3] @ np.array([0.0, -0.2, 0.06]) + X_Ws[:3, 3]
        X = look_at(eye, X_Ws[:3, :3] @ np.array([0.0, 0.0, 0.012]) + X_Ws[:3, 3], up=X_Ws[:3, 2])
        self.scene.human_render_cameras["insertion"].camera._render_cameras[0].set_local_pose(_pose(cv_cam_to_sapien(X)))

    # ------------------------------------------------------------------ hooks
    def _rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng([int(self._episode_seed[0]), stream])

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())

    def _load_lighting(self, options: dict):
        rng = self._rng(3)
        # Strobes first and off, so the other lights draw the same numbers.
        self.mono_strobes = [self.scene.add_point_light(list(X[:3, 3]), [0.0, 0.0, 0.0])
                             for X in self.hw["X_mono"]]
        if not self.cell.randomize_lighting:
            self.ambient = [0.35, 0.35, 0.35]
            self.scene.add_directional_light([0.3, 0.4, -1.0], [0.9, 0.9, 0.9], shadow=False)
        else:
            self.ambient = list(rng.uniform(0.2, 0.45) * rng.uniform(0.9, 1.1, 3))
            for _ in range(2):
                d = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), -1.0])
                self.scene.add_directional_light(list(d), list(rng.uniform(0.4, 0.9) * rng.uniform(0.9, 1.1, 3)), shadow=False)
        self.scene.set_ambient_light(self.ambient)
        self.room_lights = [(c, np.array(c.color)) for e in self.scene.sub_scenes[0].entities
                            if e.name == "directional_light" for c in e.components]

    def _load_scene(self, options: dict):
        rng = self._rng(1)
        self.calib_board = options.get("calib_board", False)
        if not isinstance(self.calib_board, bool):
            raise ValueError(f"reset option calib_board={self.calib_board!r}: expected True or False")
        # Table: one box (its top is the world z=0 plane); colour per episode.
        b = self.scene.create_actor_builder()
        col = list(rng.uniform(0.15, 0.8, 3)) + [1.0]
        b.initial_pose = sapien.Pose()
        b.add_box_collision(sapien.Pose([0.4, 0, -0.02]), [0.8, 0.8, 0.02])
        b.add_box_visual(sapien.Pose([0.4, 0, -0.02]), [0.8, 0.8, 0.02],
                         material=sapien.render.RenderMaterial(base_color=col, roughness=rng.uniform(0.3, 0.9)))
        self.table = b.build_static(name="table")
        # Port arrangement: every type once, the rest drawn; target type 1-2 times.
        types = list(CONNECTORS)
        n_target = 1 + int(rng.random() < 0.5) if self.cell.n_ports > len(types) else 1
        others = [t for t in types if t != self.connector.name]
        arr = [self.connector.name] * n_target + others
        while len(arr) < self.cell.n_ports:
            arr.append(others[int(rng.integers(len(others)))])
        rng.shuffle(arr)
        self.layout = panel_layout(arr, CONNECTORS)
        self.cavities = self._draw_cavities()
        b = self.scene.create_actor_builder()
        # A moved cavity's collision boxes are a body of their own. The drawn
        # boxes of its port stay in the panel's body, kept out of every
        # contact: the panel's mass properties, and with them the float
        # rounding of its pose after each step, stay the drawn cell's (with
        # them moved out, the rendered panel moved by 5e-7 m and the socket
        # estimates changed), so the cameras see the same pixels.
        cavity_prims, ghosts = [], []
        for p in panel_prims(self.layout, CONNECTORS, self.cavities):
            pose = _pose(p.X)
            if not p.visual:
                cavity_prims.append(p)
                continue
            if not p.collide:
                ghosts.append(len(b.collision_records))
            b.add_box_collision(pose, list(p.half))
            b.add_box_visual(pose, list(p.half), material=sapien.render.RenderMaterial(base_color=list(p.rgba), roughness=0.5))
        # Housing below the face (the PC body), visual only.
        w, h, thick = (v * MM for v in self.layout.size_mm)
        b.add_box_visual(sapien.Pose([0, 0, -thick - 0.03]), [w / 2, h / 2 + 0.01, 0.03],
                         material=sapien.render.RenderMaterial(base_color=[0.15, 0.15, 0.17, 1], roughness=0.6))
        b.initial_pose = sapien.Pose(p=list(self.cell.panel_xyz))
        self.panel = b.build_kinematic(name="panel")
        shapes = self.panel._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent).collision_shapes
        for i in ghosts:
            shapes[i].set_collision_groups([0, 0, 0, 0])
        self.target_index = arr.index(self.connector.name)
        # Distractors around (not on) the panel, outside the insertion corridor.
        self.distractors = []
        for i in range(0 if self.calib_board else self.cell.n_distractors):
            bb = self.scene.create_actor_builder()
            half = rng.uniform(0.01, 0.035, 3)
            c = list(rng.uniform(0.05, 0.95, 3)) + [1.0]
            bb.add_box_collision(half_size=half)
            bb.add_box_visual(half_size=half, material=sapien.render.RenderMaterial(base_color=c))
            ang = rng.uniform(0, 2 * np.pi)
            r = rng.uniform(0.14, 0.26)
            px0 = np.asarray(self.cell.panel_xyz)
            bb.initial_pose = sapien.Pose([px0[0] + r * np.cos(ang), px0[1] + r * np.sin(ang), half[2]],
                                          R_to_quat_wxyz(rot_z(rng.uniform(0, np.pi))))
            self.distractors.append(bb.build_static(name=f"distractor{i}"))
        # The plug: a free rigid body held by a stiff 6-DoF drive to the hand.
        # Why a drive: it transmits contact forces and moments to the hand (the
        # F/T sensor feels them), has a grasp-like compliance centred at the
        # plug tip (docs/cell.md: the compliance centre belongs at the tip),
        # and sets the in-hand error exactly; finger-friction grasps slipped
        # 6-8 mm under insertion loads and made results depend on finger
        # contact chatter rather than on the connector.
        b = self.scene.create_actor_builder()
        for p in plug_prims(self.connector):
            b.add_box_collision(_pose(p.X), list(p.half))
            b.add_box_visual(_pose(p.X), list(p.half), material=sapien.render.RenderMaterial(base_color=list(p.rgba), roughness=0.4))
        b.set_mass_and_inertia(self.connector.plug_mass_kg, sapien.Pose([0, 0, plug_com_from_tip(self.connector)]),
                               [2e-6, 2e-6, 1e-6])
        b.initial_pose = sapien.Pose([0.4, 0, 0.3])
        self.plug = b.build(name="plug")
        if self.calib_board:
            self._build_calib_board()
        self.plug.set_collision_group_bit(group=2, bit_idx=ROBOT_COLLISION_BIT, bit=1)
        bodies = [lk._objs[0] for lk in self.agent.robot.links]
        bodies.append(self.plug._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent))
        for body in bodies:
            body.set_max_linear_velocity(MAX_LINEAR_VELOCITY)
        hand = self.agent.robot.links_map["panda_hand"]
        self.grip_drive = self.scene.create_drive(hand, _pose(self.X_HP_nominal), self.plug, sapien.Pose())
        dpx = self.grip_drive._objs[0]
        for axis in ("x", "y", "z"):
            getattr(dpx, f"set_drive_property_{axis}")(GRIP_STIFFNESS[0], GRIP_DAMPING[0], 1e4, "force")
        dpx.set_drive_property_slerp(GRIP_STIFFNESS[1], GRIP_DAMPING[1], 1e3, "force")
        dpx.set_drive_target(sapien.Pose())
        # Built last, so every other entity keeps the drawn cell's id.
        self.cavity_body = None
        if cavity_prims:
            b = self.scene.create_actor_builder()
            for p in cavity_prims:
                b.add_box_collision(_pose(p.X), list(p.half))
            b.initial_pose = sapien.Pose(p=list(self.cell.panel_xyz))
            self.cavity_body = b.build_kinematic(name="cavity")

    def _draw_cavities(self) -> dict[int, np.ndarray]:
        """X_s_cavity of every port of the target type (``socket_cavity_err``,
        ``socket_cavity_yaw_deg``): offset by that magnitude in a direction and
        turned by that angle with a sign drawn per port from the episode seed.
        Empty, with no number drawn, when both are zero: the panel is then
        built as drawn."""
        cell = self.cell
        if cell.socket_cavity_err == 0 and cell.socket_cavity_yaw_deg == 0:
            return {}
        rng = self._rng(8)
        out = {}
        for i, t in enumerate(self.layout.types):
            if t != self.connector.name:
                continue
            ang, sign = rng.uniform(0, 2 * np.pi), rng.choice((-1.0, 1.0))
            out[i] = make_pose(rot_z(sign * np.radians(cell.socket_cavity_yaw_deg)),
                               cell.socket_cavity_err * np.array([np.cos(ang), np.sin(ang), 0.0]))
        return out

    def _build_calib_board(self) -> None:
        """Chessboard squares (coplanar boxes, matte) on a white plate lying on
        the table, a few mm and degrees off its nominal pose."""
        rng = self._rng(6)
        bd = CALIB_BOARD
        c = bd.center_B()
        R = rot_z(np.radians(rng.uniform(-3, 3)))
        self.X_WB_board = calib_board_pose_nominal() @ make_pose(R, c - R @ c + np.r_[rng.uniform(-0.004, 0.004, 2), 0.0])

        def mat(g):
            return sapien.render.RenderMaterial(base_color=[g, g, g, 1.0], roughness=1.0, specular=0.0, metallic=0.0)

        b = self.scene.create_actor_builder()
        half_sq = [bd.square / 2, bd.square / 2, 0.0005]
        for i in range(bd.cols + 1):
            for j in range(bd.rows + 1):
                black = (i + j) % 2 == 0
                b.add_box_visual(sapien.Pose([(i - 0.5) * bd.square, (j - 0.5) * bd.square, 0.0005]), half_sq,
                                 material=mat(0.03 if black else 0.85))
        half = [(bd.cols + 1) * bd.square / 2 + bd.margin, (bd.rows + 1) * bd.square / 2 + bd.margin, 0.001]
        b.add_box_visual(sapien.Pose([c[0], c[1], 0.0015]), half, material=mat(0.85))
        b.add_box_collision(sapien.Pose([c[0], c[1], 0.00125]), half[:2] + [0.00125])
        b.initial_pose = _pose(self.X_WB_board)
        self.board = b.build_static(name="calib_board")

    @property
    def X_HP_nominal(self) -> np.ndarray:
        """Nominal grasp: plug frame P in the hand frame H (the overmold centre
        at the TCP, plug axis along the approach axis, x_P = x_H)."""
        return nominal_grasp(self.connector)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self._gripper_cmd = None
        rng = self._rng(2)
        cell = self.cell
        pp = options.get("panel_pose")
        if pp is not None:
            dxyz, abg = _check_panel_pose(pp)
        else:
            r = cell.panel_pos_range
            dxyz = np.array([rng.uniform(-r, r), rng.uniform(-r, r), rng.uniform(-cell.panel_z_range, cell.panel_z_range)])
            abg = rng.uniform(-cell.panel_rot_range_deg, cell.panel_rot_range_deg, 3)
        X_nom = cell.X_W_panel_nominal()
        self._X_W_panel = make_pose(euler_xyz_to_R(*np.radians(abg)) @ X_nom[:3, :3], X_nom[:3, 3] + dxyz)
        self.panel_offset = dict(dxyz=[float(v) for v in dxyz], abg_deg=[float(v) for v in abg])
        X_panel = self._X_W_panel if not self.calib_board else make_pose(p=np.array([0.55, 0, -0.5]))
        for body in (self.panel, self.cavity_body):
            if body is not None:
                body.set_pose(Pose.create(_pose(X_panel)))
        # The seats of the target type stand still for the episode: the
        # success check reads their inverses.
        self._X_sW_seats = [inv(X) for t, X in zip(self.layout.types, self.socket_poses()) if t == self.connector.name]
        ge = options.get("grasp_error")
        if ge is not None:
            dxy, rv = _check_grasp_error(ge)
        else:
            rad = cell.grasp_pos_err * np.sqrt(rng.random())
            ang = rng.uniform(0, 2 * np.pi)
            dxy = np.array([rad * np.cos(ang), rad * np.sin(ang)])
            axis = rng.normal(size=3)
            axis[2] = 0.0
            rv = axis / np.linalg.norm(axis) * np.radians(cell.grasp_rot_err_deg) * rng.random()
        self.grasp_error = dict(dxy=[float(v) for v in dxy], rotvec=[float(v) for v in rv])
        self.X_HP_true = self.X_HP_nominal @ make_pose(rotvec_to_R(rv), np.array([dxy[0], dxy[1], 0.0]))
        # A plug handed over the other way up: held half a turn about its own axis.
        turned = options.get("plug_turned", False)
        if not isinstance(turned, bool):
            raise ValueError(f"reset option plug_turned={turned!r}: expected True or False")
        if turned:
            self.X_HP_true = self.X_HP_true @ make_pose(rot_z(np.pi))
        self.grip_drive._objs[0].set_pose_in_parent(_pose(self.X_HP_true))
        qpos = options.get("qpos", HOME_QPOS)
        self.agent.reset(torch.as_tensor(np.asarray(qpos, np.float32)[None]))
        self.agent.robot.set_qvel(torch.zeros(1, 9))
        X_WH = _mat(self.agent.robot.links_map["panda_hand"].pose)
        self.plug.set_pose(Pose.create(_pose(X_WH @ self.X_HP_true)))
        self.plug.set_linear_velocity(torch.zeros(1, 3))
        self.plug.set_angular_velocity(torch.zeros(1, 3))
        self.agent.controller.reset()
        if self.control_mode == IMPEDANCE_MODE:
            self.agent.controller.controllers["arm"].q_offset = np.r_[self.hw["q_offset"], 0.0, 0.0]
        # The slip the plug makes in the fingers at first contact (none drawn
        # when grasp_slip is 0, so other draws stay as they were).
        self.slip = None
        if cell.grasp_slip > 0:
            rs = self._rng(7)
            rad, ang = cell.grasp_slip * np.sqrt(rs.random()), rs.uniform(0, 2 * np.pi)
            self.slip = dict(dxy=[float(rad * np.cos(ang)), float(rad * np.sin(ang))], done=False)
        # Per-episode sensor noise streams; the F/T bias is the cell's.
        self.noise_rng = self._rng(4)
        self.ft_sensor = FTSensorModel.with_random_bias(np.random.default_rng([self.hw["ft_seed"]]), cell.ft_noise_scale)
        self.ft_sensor.rng = self._rng(5)
        self.depth_model = DepthNoiseModel()
        self.image_model = ImageNoiseModel()
        self.ft_buffer: list[np.ndarray] = []
        self._ft_pending: list[np.ndarray] = []
        self._fresh_ft_obs()
        self._disturbance = None
        # Each camera's last render, valid while the scene stands still: a
        # simulation step or a reset empties it.
        self._still: dict[str, Any] = {}
        self._aim_insertion_view()

    # Truth (scoring).
    def socket_poses(self) -> list[np.ndarray]:
        """True X_Ws of every port's seat, left to right: the mating cavity the
        plug enters and is scored against (off its housing where the cell has
        ``socket_cavity_err`` / ``socket_cavity_yaw_deg``)."""
        return [X @ self.cavities[i] if i in self.cavities else X for i, X in enumerate(self.housing_poses())]

    def housing_poses(self) -> list[np.ndarray]:
        """True X_Ws of every port's visible housing and opening, left to right:
        the pose the cameras see (the seat's unless the cavity is off it)."""
        return [self._X_W_panel @ X for X in port_poses_in_panel(self.layout)]

    @property
    def target_socket_pose(self) -> np.ndarray:
        return self.socket_poses()[self.target_index]

    def plug_pose(self) -> np.ndarray:
        """True X_WP (plug frame at the tip)."""
        # The PhysX body's own pose (what ManiSkill's batched Pose is built
        # from, the same float32 values) without the torch round trip: the
        # success check runs at every control step.
        return _mat(self.plug._objs[0].pose)

    def seating(self) -> list[tuple[float, np.ndarray]]:
        """Per port of the target type: (tip depth below the face, lateral xy
        offset of the tip) in the socket frame."""
        X_WP = self.plug_pose()
        out = []
        for X_sW in self._X_sW_seats:
            p = (X_sW @ X_WP)[:3, 3]
            out.append((float(-p[2]), p[:2].copy()))
        return out

    def seated(self) -> tuple[bool, float]:
        """(seated in some port of the target type, tip depth at the port
        nearest the tip laterally). Seated = at full depth within the seat
        tolerance and laterally inside the opening's clearance (a plug that
        missed the panel can be 'deep' beside it)."""
        spec = self.connector
        cx, cy = spec.clearance
        slack = 1e-4
        s = self.seating()
        ok = any(d >= spec.insertion_depth - spec.seat_tolerance and abs(p[0]) <= cx + slack and abs(p[1]) <= cy + slack
                 for d, p in s)
        depth = min(s, key=lambda dp: float(np.linalg.norm(dp[1])))[0]
        return bool(ok), depth

    def evaluate(self):
        ok, depth = self.seated()
        return dict(success=torch.tensor([ok]), seat_depth=torch.tensor([depth]))

    def _get_obs_extra(self, info: dict):
        """The observation's sensors, as a stock task's ``extra``: ``tcp_pose``
        (the hand's TCP, [p; q wxyz]) and ``ft``, the tared, Kalman-filtered
        wrist wrench (F frame, N and N m) at the end of the last control
        period, the readings of which (raw) are ``ft_period``. The tare is
        the filtered mean of the episode's first period (the plug in free
        space above the panel); zero before it. With a state observation also
        the truths a state-based policy gets in stock tasks: ``plug_pose``
        (the tip, X_WP) and ``seat_pose`` (the nearest target seat, X_Ws)."""
        self._measure_pending_ft()
        if self.ft_buffer:
            # The period's readings are the cell's (drain_ft), read once here.
            self._ft_obs.read(self.ft_buffer)
            self.ft_buffer = []
        out = dict(tcp_pose=self.agent.tcp.pose.raw_pose,
                   ft=torch.as_tensor(self._ft_obs.ft, dtype=torch.float32)[None])
        if self.obs_mode_struct.use_state:
            out.update(plug_pose=torch.as_tensor(_raw_pose(self.plug_pose()))[None],
                       seat_pose=torch.as_tensor(_raw_pose(self._nearest_seat()))[None])
        return out

    def _fresh_ft_obs(self) -> None:
        """The observation's F/T state from scratch: filter, tare, last
        period (what only _get_obs_extra reads; the sensor's noise streams go
        on)."""
        self._ft_obs = TaredWrench(1.0 / SIM_FREQ)

    @property
    def ft_period(self) -> np.ndarray:
        """The last control period's raw F/T readings the observation read (n, 6)."""
        return self._ft_obs.period_raw

    def set_state_dict(self, state: dict, env_idx: torch.Tensor = None):
        """The simulator's state, as in stock tasks. The scene changed under
        the sensors: the cameras' still renders are dropped, the samples not
        yet read too, and the F/T observation starts afresh."""
        super().set_state_dict(state, env_idx)
        self._still.clear()
        self._ft_pending = []
        self.ft_buffer = []
        self._fresh_ft_obs()

    def _nearest_seat(self) -> np.ndarray:
        """X_Ws of the target seat nearest the plug tip (the shaping's goal)."""
        p_W = self.plug_pose()[:3, 3]
        return min((inv(X_sW) for X_sW in self._X_sW_seats), key=lambda X: float(np.linalg.norm(X[:3, 3] - p_W)))

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """1 - tanh(d / DENSE_REWARD_SCALE), d the plug tip's distance to the
        full-depth point of the nearest target seat, plus 1 when seated (at
        most 2). For RL shaping only: vfi scores an episode by ``success``."""
        X_Ws = self._nearest_seat()
        p_seat = X_Ws[:3, :3] @ np.array([0.0, 0.0, -self.connector.insertion_depth]) + X_Ws[:3, 3]
        d = float(np.linalg.norm(self.plug_pose()[:3, 3] - p_seat))
        return torch.tensor([1.0 - np.tanh(d / DENSE_REWARD_SCALE) + float(info["success"][0])])

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / 2.0

    # --------------------------------------------------------------- sensing
    def _sim_time(self) -> float:
        return self._elapsed_steps[0].item() / CONTROL_FREQ

    def _ft_joint(self) -> SensorJoint:
        """The sensor's joint, looked up once per scene (ft_true runs at the
        simulation rate)."""
        j = getattr(self, "_ft_cache", None)
        arti = self.agent.robot._objs[0]
        if j is None or j.articulation is not arti:
            j = self._ft_cache = sensor_joint(arti, FT_LINK)
        return j

    def ft_true(self) -> np.ndarray:
        """Ideal wrench the hand (tool side) exerts on the sensor, in F."""
        return wrench_on_sensor(self._ft_joint())

    def ft_payload_truth(self) -> dict:
        """The 'CMM' reference for F/T calibration: true bias and the mass and
        centre of mass (in F) of everything below the sensor."""
        X_WF = _mat(self.agent.robot.links_map[FLANGE_LINK].pose)
        bodies = [self.agent.robot.links_map[n]._objs[0] for n in ("panda_hand", "panda_leftfinger", "panda_rightfinger")]
        bodies.append(self.plug._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent))
        m_tot, mc = 0.0, np.zeros(3)
        for b in bodies:
            X = _mat(b.get_entity_pose()) @ _mat(b.get_cmass_local_pose())
            m_tot += b.mass
            mc += b.mass * (inv(X_WF) @ X)[:3, 3]
        return dict(mass=m_tot, com_F=mc / m_tot, bias=self.ft_sensor.bias + self.ft_sensor.drift)

    def read_ft(self) -> np.ndarray:
        self._measure_pending_ft()
        return self.ft_sensor.measure(self.ft_true(), 1.0 / SIM_FREQ)

    def _measure_pending_ft(self) -> None:
        """Pass the true wrenches sampled since the last reading through the
        sensor model, in their order (one batch per control period)."""
        if self._ft_pending:
            self.ft_buffer.extend(self.ft_sensor.measure_batch(np.array(self._ft_pending), 1.0 / SIM_FREQ))
            self._ft_pending = []

    def apply_disturbance(self, force_W: np.ndarray | None, point_W: np.ndarray | None = None) -> None:
        """A persistent external force on the hand at a world point (test
        rig for stiffness measurements); None clears it."""
        self._disturbance = None if force_W is None else (np.asarray(force_W, float), np.asarray(point_W, float))

    def _before_simulation_step(self):
        d = getattr(self, "_disturbance", None)
        if d is not None:
            self.agent.robot.links_map["panda_hand"]._objs[0].add_force_at_point(d[0], d[1])

    def _after_simulation_step(self):
        # The F/T sensor samples at the simulation rate (500 Hz); its model is
        # applied when the samples are read.
        self._ft_pending.append(self.ft_true())
        slip = getattr(self, "slip", None)
        if slip is not None and not slip["done"]:
            self._slip_at_first_contact()
        self._still.clear()

    def _slip_at_first_contact(self) -> None:
        """Move the plug in the grasp by the episode's slip the first time it
        presses on the panel with more than SLIP_FORCE_N (a finite grasp force)."""
        f = np.asarray(self.scene.get_pairwise_contact_forces(self.plug, self.panel)).reshape(-1, 3)[0]
        if self.cavity_body is not None:
            f = f + np.asarray(self.scene.get_pairwise_contact_forces(self.plug, self.cavity_body)).reshape(-1, 3)[0]
        if float(np.linalg.norm(f)) < SLIP_FORCE_N:
            return
        dx, dy = self.slip["dxy"]
        self.X_HP_true = self.X_HP_true @ make_pose(p=np.array([dx, dy, 0.0]))
        self.grip_drive._objs[0].set_pose_in_parent(_pose(self.X_HP_true))
        self.slip.update(done=True, t=self._sim_time())

    def control_period(self, action: np.ndarray) -> None:
        """One control period of the cell: ``action`` (the arm's tool target,
        position and rotation vector, then the fingers' opening) to the
        controllers, then the simulation substeps. ``step`` does the same and
        then makes Gym's return (``evaluate`` for the info, the observation,
        the reward), which nothing in the cell reads at the control rate: an
        episode is scored once, at its end. The action goes as float32,
        as ``step`` carries it (so the motion is ``step``'s), and the fingers'
        drive target is set only when their command changes (setting the
        same target again changes nothing)."""
        a = np.asarray(action, np.float32)[None]
        if np.isnan(a).any():
            raise ValueError(f"a NaN in the cell's action {action}")
        ctrls = self.agent.controller.controllers
        ctrls["arm"].set_action(a[:, :6])
        if self._gripper_cmd != a[0, 6]:
            ctrls["gripper"].set_action(torch.from_numpy(a[:, 6:]))
            self._gripper_cmd = a[0, 6]
        self._step_action(None)
        self._elapsed_steps += 1

    def drain_ft(self) -> np.ndarray:
        """F/T readings taken since the last call, (n, 6)."""
        self._measure_pending_ft()
        out = np.array(self.ft_buffer) if self.ft_buffer else self.read_ft()[None]
        self.ft_buffer = []
        return out

    def render_cameras(self, names=("wrist", "mono1", "mono2")) -> dict[str, CameraFrame]:
        """Render and apply the sensor models; nominal intrinsics attached.

        A scene that has not moved since a camera's last exposure is not
        rendered again: the irradiance is the same, and each exposure still
        draws its own sensor noise (the approach step's three acquisitions per
        position are three exposures of a still scene)."""
        frames = {}
        for name in names:
            if name == "wrist":
                if name not in self._still:
                    self.scene.update_render()
                    cam = self.scene.sensors[name].camera._render_cameras[0]
                    cam.take_picture()
                    self._still[name] = (_rgb8(cam), -cam.get_picture("Position")[..., 2])
                rgb, z = self._still[name]
                depth = self.depth_model.apply(z, self.noise_rng, self.cell.depth_noise_scale)
                img = self.image_model.apply(rgb, self.noise_rng, self.cell.image_noise_scale)
                frames[name] = CameraFrame(img, WRIST_K_NOMINAL.copy(), depth)
            elif name in MONO_CAMERAS:
                if not self.cell.approach_cameras:
                    raise ValueError(f"camera {name!r}: this cell has no fixed cameras (approach_cameras=False)")
                if name not in self._still:
                    self._still[name] = self._render_mono(name.removesuffix("_full"), full=name.endswith("_full"))
                still, origin = self._still[name]
                c = self.cameras.cameras[int(name[4]) - 1]
                img = self.image_model.apply(still, self.noise_rng, self.cell.image_noise_scale * c.noise_scale)
                K = c.K()
                if name.endswith("_full"):
                    # Binned pixels: scale the renderer's edge coordinates.
                    K = np.diag([1 / _binning(c), 1 / _binning(c), 1.0]) @ (K + OPENCV_TO_RENDERER_K) - OPENCV_TO_RENDERER_K
                frames[name] = CameraFrame(img, K, origin=origin)
            else:
                raise ValueError(f"unknown camera {name!r}; cameras: wrist, {', '.join(MONO_CAMERAS)}")
        return frames

    def _mono_exposure(self, i: int, on: bool) -> None:
        c, strobe = self.cameras.cameras[i], self.mono_strobes[i]
        k = c.room_light if on else 1.0
        strobe.color = [c.strobe * t for t in MONO_STROBE_TINT] if on else [0.0, 0.0, 0.0]
        for light, colour in self.room_lights:
            light.color = list(colour * k)
        self.scene.set_ambient_light([a * k for a in self.ambient])
        self.scene.update_render()

    def _readout_window(self, i: int) -> tuple[int, int]:
        """Top-left pixel of mono camera ``i``'s readout window: centred where
        the drawing's camera sees the plug tip the joint encoders and the
        kinematic model put (what any policy knows too), pushed down to
        include the face below the tool."""
        ctrl = self.agent.controller.controllers["arm"]
        X_WH = ctrl.model.frame_pose(ctrl.joint_positions(), "panda_hand")
        p_Wt = (X_WH @ self.X_HP_nominal)[:3, 3] - np.array([0.0, 0.0, 0.006])
        p_Ct = transform_points(inv(mono_camera_poses(self.cell.panel_xyz)[i]), p_Wt[None])[0]
        c = self.cameras.cameras[i]
        K, n = c.K(), c.window_px
        uv = K[:2, :2] @ (p_Ct[:2] / p_Ct[2]) + K[:2, 2]
        return (int(np.clip(round(uv[0]) - n // 2, 0, c.width_px - n)),
                int(np.clip(round(uv[1]) - n // 2, 0, c.height_px - n)))

    def _render_mono(self, name: str, full: bool) -> tuple[np.ndarray, tuple[int, int]]:
        """The irradiance of one strobed exposure, before the sensor's noise,
        and the image's top-left pixel on the sensor: the readout window
        around the tool, supersampled and area-integrated (a machine-vision
        camera's region-of-interest readout); with ``full`` the whole sensor
        (binned where it is large), the window's integration pasted in. Lens
        blur, monochrome."""
        i = int(name[-1]) - 1
        c = self.cameras.cameras[i]
        self._mono_exposure(i, True)
        K = self.hw["K_mono"][i]
        s, n = c.supersample, c.window_px
        u0, v0 = self._readout_window(i)
        win = self.scene.sensors[f"{name}_window"].camera._render_cameras[0]
        win.set_focal_lengths(s * K[0, 0], s * K[1, 1])
        # SAPIEN's principal point is in pixel-edge coordinates (pixel i spans
        # [i, i + 1]): the window's edge u0 maps to 0, s x s hi-res pixels per pixel.
        win.set_principal_point(s * (K[0, 2] - u0), s * (K[1, 2] - v0))
        win.take_picture()
        rgb = cv2.resize(_rgb8(win).astype(np.float32), (n, n), interpolation=cv2.INTER_AREA)
        origin = (u0, v0)
        if full:
            cam = self.scene.sensors[name].camera._render_cameras[0]
            cam.take_picture()
            b = _binning(c)
            frame = _rgb8(cam).astype(np.float32)
            w = n // b
            frame[v0 // b:v0 // b + w, u0 // b:u0 // b + w] = cv2.resize(rgb, (w, w), interpolation=cv2.INTER_AREA)
            rgb, origin = frame, (0, 0)
        self._mono_exposure(i, False)
        mono = cv2.GaussianBlur(to_mono(np.clip(np.round(rgb), 0, 255).astype(np.uint8)).astype(np.float32), (0, 0),
                                c.blur_px)
        return np.clip(np.round(mono), 0, 255).astype(np.uint8), origin

    def observe(self, cameras=()) -> Observation:
        arti = self.agent.robot._objs[0]
        return Observation(
            t=self._sim_time(), q=self.agent.controller.controllers["arm"].joint_positions().copy(),
            dq=arti.get_qvel().copy(), ft=self.read_ft(),
            cameras=self.render_cameras(cameras) if cameras else {},
        )

    def true_camera_pose(self, name: str) -> np.ndarray:
        """X_WC (OpenCV axes) of a camera: the 'CMM' reference for calibration."""
        cam = self.scene.sensors[name].camera._render_cameras[0]
        return sapien_cam_to_cv(_mat(cam.get_global_pose()))

    def true_X_HC(self) -> np.ndarray:
        """True mount of the wrist camera (OpenCV axes) in the hand frame H."""
        return self.hw["X_HC"].copy()

    def true_board_pose(self) -> np.ndarray:
        """X_WB of the calibration board (reset option ``calib_board``)."""
        return self.X_WB_board.copy()

    def true_mono_G(self, step: float = 1e-4) -> np.ndarray:
        """CMM reference of `calibrate stereo`: image u of the plug tip per metre
        of horizontal displacement, from the true lenses and camera poses (2 x 2)."""
        p = self.plug_pose()[:3, 3]
        G = np.zeros((2, 2))
        for i, name in enumerate(("mono1", "mono2")):
            K, X_CW = self.true_intrinsics(name), inv(self.true_camera_pose(name))
            for j in range(2):
                d = np.zeros(3)
                d[j] = step
                q = transform_points(X_CW, np.array([p + d, p - d]))
                u = K[0, 0] * q[:, 0] / q[:, 2] + K[0, 2]
                G[i, j] = (u[0] - u[1]) / (2 * step)
        return G

    def true_intrinsics(self, name: str) -> np.ndarray:
        return self.hw["K_wrist"] if name == "wrist" else self.hw["K_mono"][int(name[-1]) - 1]

    def true_intrinsics_opencv(self, name: str) -> np.ndarray:
        """True K in OpenCV's pixel convention (pixel centres at integers, as
        image-measured coordinates are): the renderer's pixel i spans [i, i+1]
        (tests/test_sim.py), so cx and cy are 0.5 px smaller."""
        return self.true_intrinsics(name) - OPENCV_TO_RENDERER_K


SLIP_FORCE_N = 1.0
"""Contact force at which a grasp with ``grasp_slip`` slips (N)."""
GRIP_STIFFNESS = (2.0e4, 100.0)
"""Grasp stiffness: translational (N/m) and rotational (N m/rad) at the tip."""
GRIP_DAMPING = (20.0, 0.1)


def _check_panel_pose(pp: dict) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(pp, dict) or set(pp) - {"dxyz", "abg_deg"}:
        raise ValueError(f"reset option panel_pose={pp!r}: expected dict(dxyz=(dx, dy, dz), abg_deg=(a, b, g))")
    dxyz = np.asarray(pp.get("dxyz", (0, 0, 0)), float)
    abg = np.asarray(pp.get("abg_deg", (0, 0, 0)), float)
    if dxyz.shape != (3,) or abg.shape != (3,) or not np.all(np.isfinite(dxyz)) or not np.all(np.isfinite(abg)):
        raise ValueError(f"reset option panel_pose={pp!r}: dxyz and abg_deg must be 3 finite numbers")
    if np.any(np.abs(dxyz[:2]) > 0.08) or abs(dxyz[2]) > 0.03 or np.any(np.abs(abg) > 20):
        raise ValueError(f"reset option panel_pose={pp!r}: outside what the cell can reach/see "
                         "(|dx|,|dy| <= 0.08 m, |dz| <= 0.03 m, angles <= 20 deg)")
    return dxyz, abg


def _check_grasp_error(ge: dict) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(ge, dict) or set(ge) - {"dxy", "rotvec"}:
        raise ValueError(f"reset option grasp_error={ge!r}: expected dict(dxy=(dx, dy), rotvec=(rx, ry, rz))")
    dxy = np.asarray(ge.get("dxy", (0, 0)), float)
    rv = np.asarray(ge.get("rotvec", (0, 0, 0)), float)
    if dxy.shape != (2,) or rv.shape != (3,) or np.linalg.norm(dxy) > 0.003 or np.linalg.norm(rv) > np.radians(10):
        raise ValueError(f"reset option grasp_error={ge!r}: dxy (2, |.| <= 3 mm), rotvec (3, |.| <= 10 deg)")
    return dxy, rv
