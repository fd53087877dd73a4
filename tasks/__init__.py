"""ManiSkill tasks of the cell. Importing registers them (and the agent)."""

import functools

from tasks.panel_insert import PanelInsertEnv
from vfi.config import CellConfig

ENV_ID = "VfiPanelInsert-v1"


def make_env(socket: str, cell: CellConfig | None = None) -> PanelInsertEnv:
    """The cell with a ``socket`` target, CPU simulation, no observation
    buffers (the arm observes on demand); returns the unwrapped task."""
    import gymnasium as gym

    _freeze_long_lived()
    return gym.make(ENV_ID, socket_type=socket, cell=cell or CellConfig(), obs_mode="none", reward_mode="sparse").unwrapped


@functools.cache
def _freeze_long_lived() -> None:
    """Once per process, before the first env: move what the interpreter holds
    for good (the modules of torch, ManiSkill, SAPIEN: ~3e5 objects) out of the
    collector's reach. ManiSkill's reset runs gc.collect() to free the old
    scene, and walking those took 0.3 s per reset (measured). Freezing before
    any env exists keeps every scene collectable: frozen objects are never
    collected, so freezing later would keep the garbage cycles of every env
    made before (a calibration that builds 60 envs ran out of memory)."""
    import gc

    gc.collect()
    gc.freeze()


__all__ = ["ENV_ID", "PanelInsertEnv", "make_env"]
