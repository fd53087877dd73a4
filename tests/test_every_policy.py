"""Every registered policy on every connector type, one episode each, as
`vfi trial` runs it (checked inputs, the calibration read once, the policy
in the policy host, the truth-side score): the oracle seats, and every other
policy ends in a record, seated or with a reason, never an exception."""

import pytest

from policies import POLICIES
from vfi.connectors import CONNECTORS

pytestmark = pytest.mark.sim

SEED = 1000
"""A development seed (episode 0 of the default campaign)."""


@pytest.mark.parametrize("name", sorted(POLICIES))
@pytest.mark.parametrize("socket", sorted(CONNECTORS))
def test_every_policy_runs_an_episode_on_every_connector_type(socket, name, cell_env, tmp_path):
    from vfi.eval.trial import TrialConfig, episode_job, prepare, run_episode

    cfg = TrialConfig(policy=name, socket=socket, episodes=1, seed=SEED, out=str(tmp_path / f"{name}.jsonl"))
    p = prepare(cfg)
    # One environment per socket type for all its policies (the module's):
    # a record depends on its seed only, not on what the env ran before.
    rec, _ = run_episode(cell_env(socket, p.cell), episode_job(cfg, p, 0))
    what = f"{name}/{socket}: {rec['failure']!r}"
    assert rec["uses_truth"] is (name == "oracle"), what
    assert isinstance(rec["success"], bool) and rec["t_insert_s"] >= 0 and rec["peak_force_n"] >= 0, what
    if rec["success"]:
        assert rec["failure"] is None, what
    else:
        # A reason, as the policy or the scoring gives it: one line, no traceback.
        f = rec["failure"]
        assert isinstance(f, str) and f.strip() and "\n" not in f and "Traceback" not in f, what
    if name == "oracle":
        assert rec["success"] and rec["eps_pos_mm"] < 1e-6, what
    if name in ("vision-force", "wrist-force") and rec["failure"] not in ("no_detection",):
        # The belief's account: after every stage its estimate and
        # spread; every reading accepted or rejected, with its reason.
        pr = rec["policy_record"]
        assert pr["belief"][0]["stage"] == "wrist" and len(pr["belief"][0]["sigma"]) == 3, what
        assert all(r["accepted"] or r["reason"] for r in pr["readings"]), what
