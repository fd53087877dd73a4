"""Fixtures the test modules share."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def cell_env():
    """``cell_env(socket, cell=None)``: the cell's environment
    (``tasks.make_env``) for a socket type and a ``vfi.config.CellConfig``
    (None: the default cell), made once per test module and closed after
    it. Tests that share one reset it to their own seed: what an episode
    does depends on its seed only (``vfi.eval.trial.run_episode``'s contract)."""
    from tasks import make_env

    envs: dict = {}

    def get(socket: str, cell=None):
        key = (socket, None if cell is None else json.dumps(cell.to_dict(), sort_keys=True))
        if key not in envs:
            envs[key] = make_env(socket) if cell is None else make_env(socket, cell)
        return envs[key]

    yield get
    for env in envs.values():
        env.close()
