"""vfi's wrist F/T sensor and impedance law on stock ManiSkill Panda tasks.

Importing this module adds one control mode, ``"impedance"``, to ManiSkill's
stock Panda agents (``panda``, ``panda_wristcam``): vfi's Cartesian impedance
law (:mod:`vfi.control.impedance`, through the cell's controller
:class:`tasks.controller.CartesianImpedanceController`), action the tool
target pose [p (m); rotation vector (rad)] in the world, then the stock
gripper's normalised command. The other modes, and the default, are the
stock ones, untouched. :class:`WristFT` wraps a stock task with vfi's sensor.
CPU simulation, one environment (docs/maniskill.md).
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.agents.robots.panda import Panda
from mani_skill.utils.structs.pose import Pose

from tasks.controller import CartesianImpedanceController, CartesianImpedanceControllerConfig
from tasks.robot import IMPEDANCE_MODE, ROBOT_COLLISION_BIT
from tasks.wrist_ft import FLANGE_LINK, FT_LINK, SensorJoint, pose_mat, sensor_joint, wrench_on_sensor
from vfi.control.robot_model import ARM_DOF, PandaModel
from vfi.geometry import R_to_quat_wxyz
from vfi.sensors import FTSensorModel, TaredWrench

MIN_SIM_FREQ = 500
"""Hz. The impedance law closes its loop at the simulation rate: stable at
500 Hz, marginal at 250 Hz (docs/cell.md); stock tasks simulate at 100 Hz."""
TCP_LINK = "panda_hand_tcp"


class StockPandaImpedanceController(CartesianImpedanceController):
    """The cell's impedance controller on a stock Panda: the tool frame is the
    stock TCP, the model's base the robot's root pose, the null-space posture
    the one the task resets to, no joint zero offsets."""

    def _initialize_action_space(self):
        sim_freq = self._sim_steps * self._control_freq
        if sim_freq < MIN_SIM_FREQ:
            raise ValueError(f"control_mode={IMPEDANCE_MODE!r} needs a simulation rate of at least {MIN_SIM_FREQ} Hz, "
                             f"this task simulates at {sim_freq} Hz: gym.make(..., sim_config=dict(sim_freq={MIN_SIM_FREQ}))")
        super()._initialize_action_space()
        self.model = PandaModel(urdf_path=self.config.urdf_path)
        links = {lk.name: lk for lk in self._px.get_links()}
        self._tcp = next(lk for n, lk in links.items() if n.endswith(TCP_LINK))
        self._hand = next(lk for n, lk in links.items() if n.endswith(FT_LINK))

    def reset(self):
        super().reset()
        self.model.X_WB = pose_mat(self._px.root_pose)
        # The TCP is fixed to the hand: its pose there, from the simulator's
        # description (the gripper drawing).
        self.X_H_tcp = np.linalg.inv(pose_mat(self._hand.entity_pose)) @ pose_mat(self._tcp.entity_pose)
        self.set_tool(self.X_H_tcp)
        self.q_null = self._px.get_qpos()[:ARM_DOF].copy()

    def set_tool(self, X_HT: np.ndarray) -> None:
        self.X_HT = np.asarray(X_HT, float).copy()
        super().set_tool(X_HT)


@dataclass
class StockPandaImpedanceConfig(CartesianImpedanceControllerConfig):
    """The cell's controller configuration; stiffness and damping as there."""

    urdf_path: str | None = None
    """The agent's description (its links' masses: the law compensates gravity)."""
    controller_cls = StockPandaImpedanceController


def impedance_mode(stiffness=(2000.0, 2000.0, 2000.0, 60.0, 60.0, 60.0), damping_ratio: float = 1.0,
                   k_null: float = 10.0) -> None:
    """Offer ``control_mode="impedance"`` on stock Panda agents made after
    this call, with this diagonal stiffness [N/m x3, N m/rad x3] (world axes),
    damping ratio and null-space stiffness (N m/rad). Import calls it with
    the defaults; the controller's ``set_stiffness`` changes it at run time."""
    arm = StockPandaImpedanceConfig(stiffness=tuple(stiffness), damping_ratio=damping_ratio, k_null=k_null)

    def configs(agent):
        out = _STOCK_CONFIGS.fget(agent)
        # The agent pops balance_passive_force from its mode's dict: a copy each time.
        out[IMPEDANCE_MODE] = dict(arm=replace(arm, urdf_path=agent.urdf_path), gripper=deepcopy(out["pd_ee_delta_pose"]["gripper"]),
                                   balance_passive_force=False)
        return out

    Panda._controller_configs = property(configs)


_STOCK_CONFIGS = Panda._controller_configs
impedance_mode()


@dataclass
class WristFTConfig:
    """vfi's wrist F/T sensor (:class:`vfi.sensors.FTSensorModel`, ATI
    Mini45-like) on a stock task."""

    seed: int = 0
    """Seeds the sensor's bias (fixed per sensor) and, with each reset's seed,
    its drift and noise."""
    noise_scale: float = 1.0
    """Scales bias, drift and noise (0: an ideal sensor, only quantised)."""
    sheet: dict = field(default_factory=dict)
    """Data-sheet fields of :class:`FTSensorModel` to override (``noise_sigma``,
    ``drift_sigma``, ``resolution``); empty: the Mini45-like sheet."""
    process_sigma: float = 50.0
    """Kalman filter's process noise (units/s^0.5): see :func:`make_ft_filter`."""
    meas_sigma: float = 0.1
    """Kalman filter's reading noise."""
    tare_first_period: bool = True
    """Tare on the filtered mean of each episode's first control period (the
    free-space reading then goes to zero); else the tare is zero until
    :meth:`WristFT.tare`."""


class WristFT(gym.Wrapper):
    """A stock ManiSkill task (CPU, one env, a Panda) with vfi's wrist F/T
    sensor between flange and hand, sampled at the simulation rate.

    ``obs["extra"]["ft"]`` (state and state_dict observations flatten it in):
    the tared, Kalman-filtered wrench [f; tau] (N, N m) in the flange frame F,
    torque about F's origin, at the end of the last control period.
    ``period_raw`` and ``period_filtered`` are that period's samples (n, 6),
    the raw readings and the filter's outputs. Nothing else of the task
    changes: its physics, rewards, and the rest of its observation."""

    def __init__(self, env: gym.Env, config: WristFTConfig | None = None):
        super().__init__(env)
        self.config = config or WristFTConfig()
        base = self.base
        if base.num_envs != 1 or base.gpu_sim_enabled:
            raise ValueError("WristFT reads one CPU-simulated environment (num_envs=1, sim_backend='physx_cpu')")
        self._sim_dt = 1.0 / (base._sim_steps_per_control * base.control_freq)
        self._bias = FTSensorModel.with_random_bias(np.random.default_rng([self.config.seed, 0]), self.config.noise_scale).bias
        self._joint: SensorJoint | None = None
        self._begin_episode(None)
        after_sim, after_control, extra = base._after_simulation_step, base._after_control_step, base._get_obs_extra
        set_state_dict = base.set_state_dict

        def after_simulation_step():
            after_sim()
            self._pending.append(wrench_on_sensor(self._sensor_joint()))

        def after_control_step():
            after_control()
            self._read_period()

        def obs_extra(info):
            return dict(extra(info), ft=torch.as_tensor(self.ft, dtype=torch.float32)[None])

        def set_state(state, env_idx=None):
            # The scene changed under the sensor: its reading starts afresh.
            set_state_dict(state, env_idx)
            self._fresh_reading()

        # Hooks on this instance only: the task's class, and every other
        # instance of it, stay stock.
        base.set_state_dict = set_state
        base._after_simulation_step = after_simulation_step
        base._after_control_step = after_control_step
        base._get_obs_extra = obs_extra
        base.update_obs_space(base.get_obs())

    @property
    def base(self):
        return self.env.unwrapped

    def _sensor_joint(self) -> SensorJoint:
        arti = self.base.agent.robot._objs[0]
        if self._joint is None or self._joint.articulation is not arti:
            self._joint = sensor_joint(arti, FT_LINK)
        return self._joint

    def _begin_episode(self, seed) -> None:
        """A fresh sensor state: the sensor's bias, drift from zero, noise from
        the reset's seed (or the stream so far, a reset without one)."""
        c = self.config
        if seed is not None or not hasattr(self, "sensor"):
            rng = np.random.default_rng([c.seed, 1] + ([] if seed is None else [int(np.ravel(seed)[0])]))
        else:
            rng = self.sensor.rng
        self.sensor = FTSensorModel(rng=rng, bias=self._bias.copy(), scale=c.noise_scale, **c.sheet)
        self._fresh_reading()

    def _fresh_reading(self) -> None:
        """Filter, tare and last period from scratch (the noise stream goes on)."""
        c = self.config
        self._pending: list[np.ndarray] = []
        self._reading = TaredWrench(self._sim_dt, c.process_sigma, c.meas_sigma, c.tare_first_period)

    def _read_period(self) -> None:
        if self._pending:
            self._reading.read(self.sensor.measure_batch(np.array(self._pending), self._sim_dt))
            self._pending = []

    @property
    def ft(self) -> np.ndarray:
        """The tared, filtered wrench at the end of the last control period (6)."""
        return self._reading.ft

    @property
    def period_raw(self) -> np.ndarray:
        return self._reading.period_raw

    @property
    def period_filtered(self) -> np.ndarray:
        return self._reading.period_filtered

    def tare(self) -> None:
        """Tare on the last period's filtered mean (hold still in free space)."""
        self._reading.tare()

    @property
    def tare_wrench(self) -> np.ndarray:
        """The wrench subtracted from the filtered readings (6)."""
        return self._reading.tare_wrench

    def reset(self, *, seed=None, options=None):
        self._begin_episode(seed)
        return self.env.reset(seed=seed, options=options)


HOLD_STIFFNESS = (2.0e4, 100.0)
"""Stiffness of the hand-over's hold, translational (N/m) and rotational
(N m/rad): the cell's grasp drive (tasks.panel_insert.GRIP_STIFFNESS)."""
HOLD_DAMPING = (20.0, 0.1)
HOLD_COLLISION_BIT = ROBOT_COLLISION_BIT
"""Group-2 collision bit of the robot's links and the held part: they do not
collide (the part is held by the drive, not by finger contacts)."""


def hand_over(env: gym.Env, actor, X_TO: np.ndarray, half_width: float) -> None:
    """Put ``actor`` (a stock task's rigid object) in the hand, its frame O at
    X_TO in the tool frame T (the TCP), the fingers at ``half_width`` (m) from
    the centre: a part handed to the robot, the start of a test rig or an
    example (the task's own grasp is not vfi's subject). It is held as vfi's
    cell holds its plug, by a stiff 6-DoF drive to the hand, and does not
    collide with the robot: PhysX's friction grasp leaves a part jittering in
    the pads (~1 cm/s, its position still), the joint forces then carry a
    solver bias of ~0.4-1.2 N along the pinch axis (docs/maniskill.md)."""
    base = env.unwrapped
    robot = base.agent.robot
    q = robot.get_qpos().clone()
    q[0, -2:] = half_width
    robot.set_qpos(q)
    links = {lk.name: lk for lk in robot._objs[0].get_links()}
    X_WH = pose_mat(next(lk for n, lk in links.items() if n.endswith(FT_LINK)).entity_pose)
    X_WT = pose_mat(next(lk for n, lk in links.items() if n.endswith(TCP_LINK)).entity_pose)
    X_HO = np.linalg.inv(X_WH) @ X_WT @ X_TO
    X_WO = X_WH @ X_HO
    actor.set_pose(Pose.create_from_pq(torch.as_tensor(X_WO[:3, 3], dtype=torch.float32)[None],
                                       torch.as_tensor(R_to_quat_wxyz(X_WO[:3, :3]), dtype=torch.float32)[None]))
    actor.set_linear_velocity(torch.zeros(1, 3))
    actor.set_angular_velocity(torch.zeros(1, 3))
    for link in robot.links:
        link.set_collision_group_bit(group=2, bit_idx=HOLD_COLLISION_BIT, bit=1)
    actor.set_collision_group_bit(group=2, bit_idx=HOLD_COLLISION_BIT, bit=1)
    p = X_HO[:3, 3].astype(np.float32)
    drive = base.scene.create_drive(robot.links_map[FT_LINK], sapien.Pose(p=p, q=R_to_quat_wxyz(X_HO[:3, :3]).astype(np.float32)),
                                    actor, sapien.Pose())
    px = drive._objs[0]
    for axis in ("x", "y", "z"):
        getattr(px, f"set_drive_property_{axis}")(HOLD_STIFFNESS[0], HOLD_DAMPING[0], 1e4, "force")
    px.set_drive_property_slerp(HOLD_STIFFNESS[1], HOLD_DAMPING[1], 1e3, "force")
    px.set_drive_target(sapien.Pose())


class ManiSkillArm:
    """A :class:`vfi.control.motion.Arm` over a :class:`WristFT`-wrapped stock
    task in the impedance mode: vfi's motion primitives (guarded moves, the
    spiral search) drive it as they drive the cell. ``gripper`` is the stock
    gripper's normalised command held while it moves (-1 closed, 1 open)."""

    def __init__(self, env: WristFT, gripper: float = -1.0):
        base = env.base
        if base.control_mode != IMPEDANCE_MODE:
            raise ValueError(f"ManiSkillArm needs control_mode={IMPEDANCE_MODE!r}, the task has {base.control_mode!r}")
        self.env = env
        self.ctrl: StockPandaImpedanceController = base.agent.controller.controllers["arm"]
        self.gripper = gripper
        self.dt = 1.0 / base.control_freq
        self.steps = 0

    def step(self, X_WD: np.ndarray) -> np.ndarray:
        """One control period toward the tool target; the period's raw readings (n, 6)."""
        self.env.step(np.r_[CartesianImpedanceController.action_from_pose(X_WD), self.gripper].astype(np.float32))
        self.steps += 1
        return self.env.period_raw

    def tool_pose(self) -> np.ndarray:
        return self.ctrl.tool_pose()

    def tool_R_WF(self) -> np.ndarray:
        return self.ctrl.model.frame_pose(self.ctrl.joint_positions(), FLANGE_LINK)[:3, :3]

    def set_stiffness(self, K, R_Wk=None) -> None:
        self.ctrl.set_stiffness(K, R_Wk)

    def set_payload(self, mass: float, p_Tcom: np.ndarray) -> None:
        """A held part's mass (kg) and centre of mass in the current tool
        frame (its data sheet), for the law's gravity compensation."""
        self.ctrl.set_payload(mass, (self.ctrl.X_HT @ np.r_[p_Tcom, 1.0])[:3])

    def set_tool(self, X_TCP_tool: np.ndarray) -> None:
        """Control another tool frame (a held part's tip), given in the TCP
        frame; the target holds where the tool is."""
        self.ctrl.set_tool(self.ctrl.X_H_tcp @ X_TCP_tool)
        self.ctrl.hold_current()

    def rest_here(self) -> None:
        """Make the current arm configuration the null-space posture. The
        posture torque is projected dynamically, not statically,
        consistently: far from its posture it leaves a static tool error
        (0.1 mm at 2000 N/m, 0.2 rad away, measured)."""
        self.ctrl.q_null = self.ctrl.joint_positions()[:ARM_DOF].copy()

    @property
    def t(self) -> float:
        return self.steps * self.dt


__all__ = ["IMPEDANCE_MODE", "ManiSkillArm", "WristFT", "WristFTConfig", "hand_over", "impedance_mode"]
