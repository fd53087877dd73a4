"""ManiSkill tasks of the cell. Importing registers them (and the agent)."""

from tasks.panel_insert import PanelInsertEnv
from vfi.config import CellConfig

ENV_ID = "VfiPanelInsert-v1"


def make_env(socket: str, cell: CellConfig | None = None) -> PanelInsertEnv:
    """The cell with a ``socket`` target, CPU simulation, no observation
    buffers (the arm observes on demand); returns the unwrapped task."""
    import gc

    import gymnasium as gym

    env = gym.make(ENV_ID, socket_type=socket, cell=cell or CellConfig(), obs_mode="none", reward_mode="sparse").unwrapped
    # ManiSkill's reset runs gc.collect() to free the old scene; with the
    # interpreter's long-lived objects (torch, ManiSkill, the models: ~3e5)
    # frozen out of the collector's reach, that collect walks only what the
    # episodes made (0.3 s -> 3 us per reset, measured). Objects still die by
    # reference count; only the first scene's cycles outlive it.
    gc.freeze()
    return env


__all__ = ["ENV_ID", "PanelInsertEnv", "make_env"]
