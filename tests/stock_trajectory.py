"""A stock task's trajectory under a fixed action sequence, printed as a
digest, in a process of its own (PhysX's engine and ManiSkill's registries
are per process): tests/test_maniskill.py compares it with and without vfi.

    python tests/stock_trajectory.py ENV_ID {stock,import,cell_closed,sensor}

``stock``: nothing of vfi imported; ``import``: vfi, tasks and
tasks.maniskill imported first; ``cell_closed``: a vfi cell made and closed
first; ``sensor``: the task wrapped with vfi's F/T sensor (which only reads).
The digest covers the robot's joint positions and velocities and every
actor's pose, each step.
"""

import gc
import hashlib
import sys

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import numpy as np


def main(env_id: str, variant: str) -> None:
    if variant != "stock":
        import tasks.maniskill as vms  # noqa: F401
        import vfi  # noqa: F401
    if variant == "cell_closed":
        from tasks import make_env

        make_env("hdmi").close()
        gc.collect()
    env = gym.make(env_id, obs_mode="state_dict")
    if variant == "sensor":
        env = vms.WristFT(env)
    env.reset(seed=7)
    base = env.unwrapped
    rng = np.random.default_rng(0)
    h = hashlib.sha256()
    for _ in range(25):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        h.update(base.agent.robot.get_qpos().numpy().tobytes())
        h.update(base.agent.robot.get_qvel().numpy().tobytes())
        for a in base.scene.actors.values():
            h.update(a.pose.raw_pose.numpy().tobytes())
    print("digest", h.hexdigest())


if __name__ == "__main__":
    main(*sys.argv[1:])
