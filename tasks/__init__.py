"""ManiSkill tasks of the cell. Importing registers them (and the agent)."""

from tasks.panel_insert import PanelInsertEnv  # noqa: F401
