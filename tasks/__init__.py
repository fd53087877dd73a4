"""ManiSkill tasks of the cell. Importing registers them (and the agent)."""

from tasks.panel_insert import PanelInsertEnv
from vfi.config import CellConfig

ENV_ID = "VfiPanelInsert-v1"


def make_env(socket: str, cell: CellConfig | None = None) -> PanelInsertEnv:
    """The cell with a ``socket`` target, CPU simulation, no observation
    buffers (the arm observes on demand); returns the unwrapped task."""
    import gymnasium as gym

    return gym.make(ENV_ID, socket_type=socket, cell=cell or CellConfig(), obs_mode="none", reward_mode="sparse").unwrapped


__all__ = ["ENV_ID", "PanelInsertEnv", "make_env"]
