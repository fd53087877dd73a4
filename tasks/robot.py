"""The cell's robot: a torque-controlled Panda (ManiSkill agent).

Gravity stays on for every link (``balance_passive_force=False``): a wrist F/T
sensor must feel the hand's weight, and the impedance controller compensates
gravity itself with pinocchio, as a real torque-controlled arm does.
"""

from __future__ import annotations

import numpy as np
from mani_skill.agents.controllers import PDJointPosMimicControllerConfig
from mani_skill.agents.registration import register_agent
from mani_skill.agents.robots.panda import Panda

from tasks.controller import CartesianImpedanceControllerConfig
from vfi.control.robot_model import HOME_Q

IMPEDANCE_MODE = "impedance"
"""Control mode of vfi's Cartesian impedance law (tasks.controller)."""
STOCK_MODES = ("pd_joint_delta_pos", "pd_ee_delta_pose")
"""The stock Panda's control modes the cell's robot offers too."""
ROBOT_COLLISION_BIT = 29
"""Group-2 collision bit shared by the robot links and the grasped plug: the
plug is held by a drive (see ``panel_insert``), not by finger contacts."""


@register_agent()
class PandaVfi(Panda):
    uid = "panda_vfi"

    @property
    def _controller_configs(self):
        arm = CartesianImpedanceControllerConfig()
        gripper = PDJointPosMimicControllerConfig(
            self.gripper_joint_names,
            lower=0.0,
            upper=0.04,
            stiffness=self.gripper_stiffness,
            damping=self.gripper_damping,
            force_limit=self.gripper_force_limit,
            normalize_action=False,
            mimic={self.gripper_joint_names[0]: {"joint": self.gripper_joint_names[1]}},
        )
        # The stock Panda's joint and end-effector PD modes after the cell's
        # own (the default): they balance passive forces, for which ManiSkill
        # turns the robot's gravity off (the F/T sensor then feels no hand
        # weight), and vfi's motion primitives (tasks.interface) need the
        # impedance mode.
        stock = super()._controller_configs
        return {IMPEDANCE_MODE: dict(arm=arm, gripper=gripper, balance_passive_force=False),
                **{m: stock[m] for m in STOCK_MODES}}

    def _after_init(self):
        super()._after_init()
        for link in self.robot.links:
            link.set_collision_group_bit(group=2, bit_idx=ROBOT_COLLISION_BIT, bit=1)


HOME_QPOS = np.concatenate([HOME_Q, [0.004, 0.004]])
"""Initial joint positions: the home arm configuration, fingers at the plug."""
