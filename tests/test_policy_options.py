"""Policy options: one frozen dataclass per policy, set by --policy-option
KEY=VALUE, checked before anything is built, sent to the policy host and
written into every record's config."""

from __future__ import annotations

import dataclasses
import json

import pytest

from policies import POLICIES, policy_class
from policies.base import Policy, parse_options
from vfi.errors import InputError
from vfi.eval.campaign import Campaign, check, trials
from vfi.eval.trial import TrialConfig, prepare


def test_every_shipped_policy_declares_options_with_defaults():
    for name, cls in POLICIES.items():
        opts = cls.Options()
        assert dataclasses.is_dataclass(opts) and cls.from_options(opts) is not None, name
    assert dataclasses.asdict(POLICIES["vision-force"].Options()) == {
        "max_probes": 2, "fixed_yaw": True, "face_probe": "corner", "prior_floor": 0.1, "prior_floor_mm": 3.5,
        "prior_floor_deg": 3.0}
    assert dataclasses.asdict(POLICIES["vision-approach"].Options()) == {"acquisitions": 3, "max_iters": 3,
                                                                         "fixed_yaw": True}


def test_values_are_read_as_their_fields_types_and_go_to_the_policies_that_have_them():
    classes = {n: POLICIES[n] for n in ("vision-force", "wrist-force", "vision-approach", "spiral")}
    out = parse_options(classes, ["max_probes=4", "face_probe=none", "acquisitions=1"])
    assert out["vision-force"] == out["wrist-force"] == POLICIES["vision-force"].Options(max_probes=4, face_probe=None)
    assert out["vision-approach"].acquisitions == 1 and dataclasses.asdict(out["spiral"]) == {}
    assert parse_options({"vision-only": POLICIES["vision-only"]}, ["second_look=false"])["vision-only"].second_look is False


@pytest.mark.parametrize("items, match", [
    (["max_probes"], r"--policy-option 'max_probes': give KEY=VALUE"),
    (["max_probes=1", "max_probes=2"], r"--policy-option max_probes: given more than once"),
    (["probes=1"], r"--policy-option probes: no policy here has that option "
                   r"\(options: vision-force: face_probe, fixed_yaw, max_probes"),
    (["max_probes=two"], r"--policy-option max_probes=two: _?\w*'s max_probes is an int"),
    (["max_probes=9"], r"--policy-option max_probes=9: must be an integer in \[0, 8\]"),
    (["face_probe=sideways"], r"face_probe=sideways: must be one of straight, tilted, corner"),
    (["prior_floor=0.7"], r"prior_floor=0.7: must be a number in \[0, 0.5\]"),
    (["prior_floor_mm=0"], r"prior_floor_mm=0.0: must be a number in \(0, 5\]"),
])
def test_bad_options_are_refused_naming_the_option_and_what_it_allows(items, match):
    with pytest.raises(InputError, match=match):
        parse_options({"vision-force": POLICIES["vision-force"]}, items)


def test_a_bool_option_takes_true_or_false_only():
    with pytest.raises(InputError, match=r"second_look=yes: \w+'s second_look is true or false"):
        parse_options({"vision-only": POLICIES["vision-only"]}, ["second_look=yes"])


def test_a_users_options_must_be_a_frozen_dataclass_and_file_names_a_classmethod():
    with pytest.raises(InputError, match=r"Options must be a frozen dataclass"):
        policy_class("policy_spy:MutableOptions")
    with pytest.raises(TypeError, match=r"extra_checkpoints must be a classmethod"):
        type("P", (Policy,), {"extra_checkpoints": lambda self, socket: ()})


def test_a_trial_records_its_options_and_knows_its_files_without_making_the_policy(tmp_path, monkeypatch):
    made = []
    monkeypatch.setattr(POLICIES["vision-force"], "__init__", lambda self, *a, **k: made.append(1))
    p = prepare(TrialConfig(policy="vision-force", socket="hdmi", episodes=1, seed=1000, out=str(tmp_path / "r.jsonl"),
                            policy_option=["max_probes=1"]))
    assert p.config["policy_options"] == dict(dataclasses.asdict(POLICIES["vision-force"].Options()), max_probes=1)
    assert any(k.endswith("force_hdmi_corner.pt") for k in p.config["checkpoints"])
    q = prepare(TrialConfig(policy="vision-force", socket="hdmi", episodes=1, seed=1000, out=str(tmp_path / "r.jsonl"),
                            policy_option=["face_probe=none"]))
    assert not any(k.endswith("_corner.pt") for k in q.config["checkpoints"]) and q.config != p.config
    assert made == []  # the class's declarations said which files, no policy was made
    with pytest.raises(InputError, match="no policy here has that option"):
        prepare(TrialConfig(policy="spiral", out=str(tmp_path / "s.jsonl"), policy_option=["max_probes=1"]))
    assert not (tmp_path / "r.jsonl").exists() and not (tmp_path / "s.jsonl").exists()


def test_a_campaign_gives_each_policy_its_own_keys_and_refuses_a_key_none_has(tmp_path):
    c = Campaign(policies=["vision-approach", "vision-force"], sockets=["hdmi"], episodes=1, seed=1000,
                 policy_option=["max_probes=3", "acquisitions=2"], out=str(tmp_path / "c"))
    by_policy = {t.policy: t.policy_option for t in trials(c)}
    assert by_policy == {"vision-approach": ["acquisitions=2"], "vision-force": ["max_probes=3"]}
    plan, _ = check(c)
    assert {t.policy: p.config["policy_options"] for t, p in plan} == {
        "vision-approach": {"acquisitions": 2, "max_iters": 3, "fixed_yaw": True},
        "vision-force": dict(dataclasses.asdict(POLICIES["vision-force"].Options()), max_probes=3)}
    bad = dataclasses.replace(c, policy_option=["second_look=false"])
    with pytest.raises(InputError, match="second_look: no policy here has that option"):
        check(bad)
    assert not (tmp_path / "c").exists()


def test_the_policy_host_makes_the_policy_with_the_options_it_is_sent():
    from test_protocol import StubArm, _start

    from vfi.eval.cell import policy_host

    host = policy_host()
    arm = StubArm()
    done, _ = host.run("policy_spy:OptionsPolicy", {"gain": 7, "label": None}, arm, _start(arm))
    assert done.extra == {"gain": 7, "label": None}
    arm = StubArm()
    done, _ = host.run("policy_spy:OptionsPolicy", {}, arm, _start(arm))
    assert json.loads(json.dumps(done.extra)) == {"gain": 1, "label": "a"}
