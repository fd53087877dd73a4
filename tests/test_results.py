"""The one results module, summaries and the report (which never writes its inputs)."""

import json

import pytest

from policies import POLICIES, make_policy
from vfi.eval.stats import wilson_interval
from vfi.eval.trial import summarize
from vfi.results import ResultsError, ResultsWriter, read_records, write_records


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(99, 100)
    assert lo == pytest.approx(0.9455, abs=1e-3) and hi == pytest.approx(0.9982, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown policy 'magic'.*blind.*oracle"):
        make_policy("magic")
    assert {"oracle", "blind", "vision-only", "vision-approach"} <= set(POLICIES)


def test_a_policy_class_declares_what_it_needs_and_is_checked_when_made():
    from policies import policy_class
    from policies.base import Policy

    for attrs, msg in ((dict(uses_truth="yes"), "uses_truth must be True or False, not 'yes'"),
                       (dict(checkpoints=["a.pt"]), "checkpoints must be a tuple of strings"),
                       (dict(calib_files=("wrist.json", "x.json")), "calib_files must be a tuple of wrist.json or stereo.json"),
                       (dict(name=3), "name must be a string")):
        with pytest.raises(TypeError, match=msg):
            type("Mine", (Policy,), attrs)
    assert POLICIES["oracle"].uses_truth and POLICIES["vision-force"].needs_approach_cameras
    assert POLICIES["vision-approach"].calib_files == ("wrist.json", "stereo.json")
    # A user's class of its own gets the base's declarations: nothing probed for.
    cls = policy_class("policy_spy:EchoPolicy")
    assert issubclass(cls, Policy) and cls.uses_truth is False and cls.calib_files == () and cls().runs == 0


def _rec(i, cfg):
    return dict(episode=i, config=cfg, success=i % 2 == 0, t_insert_s=1.0 + i, peak_force_n=2.0, eps_pos_mm=0.0,
                failure=None if i % 2 == 0 else "not_seated", wall_s=3.0)


def _torn(p, cfg, n=3):
    p.write_text("\n".join(json.dumps(_rec(i, cfg)) for i in range(n)) + '\n{"episode": 3, "conf')
    return p.read_bytes()


def test_reading_skips_a_torn_last_line_and_writes_nothing(tmp_path):
    cfg = dict(policy="oracle", socket="hdmi")
    p = tmp_path / "r.jsonl"
    body = _torn(p, cfg)
    assert [r["episode"] for r in read_records(str(p))] == [0, 1, 2]
    assert p.read_bytes() == body


def test_the_writer_resumes_cuts_its_torn_line_and_appends_durably(tmp_path):
    cfg = dict(policy="oracle", socket="hdmi")
    p = tmp_path / "r.jsonl"
    _torn(p, cfg)
    with ResultsWriter(str(p), cfg) as w:
        assert set(w.done) == {0, 1, 2}
        w.append(dict(episode=3, success=True))
    recs = read_records(str(p))
    assert [r["episode"] for r in recs] == [0, 1, 2, 3] and recs[3]["config"] == cfg
    assert p.read_text().endswith("\n") and p.read_text().count("\n") == 4


def test_another_configuration_or_a_corrupt_line_is_refused_untouched(tmp_path):
    p = tmp_path / "r.jsonl"
    body = json.dumps(_rec(0, dict(policy="oracle", socket="hdmi"))) + "\n"
    p.write_text(body)
    with pytest.raises(ResultsError, match="different configuration.*policy"):
        ResultsWriter(str(p), dict(policy="blind", socket="hdmi"))
    assert p.read_text() == body
    bad = tmp_path / "bad.jsonl"
    bad.write_text("garbage\n" + body)
    with pytest.raises(ResultsError, match=r"bad.jsonl:1: not a JSON line"):
        ResultsWriter(str(bad), {})
    with pytest.raises(ResultsError, match="is a directory"):
        ResultsWriter(str(tmp_path), {})
    (tmp_path / "f").write_text("")
    with pytest.raises(ResultsError, match="is a file, not a directory"):
        ResultsWriter(str(tmp_path / "f" / "r.jsonl"), {})


def test_write_records_is_whole_or_nothing(tmp_path):
    p = tmp_path / "a" / "s.jsonl"
    write_records(str(p), [dict(a=1), dict(a=(1, 2))])
    assert [json.loads(x) for x in p.read_text().splitlines()] == [dict(a=1), dict(a=[1, 2])]
    assert not (tmp_path / "a" / "s.jsonl.tmp").exists()


def test_summary_statistics():
    cfg = dict(policy="oracle", socket="hdmi")
    s = summarize([_rec(i, cfg) for i in range(4)])["oracle/hdmi"]
    assert s["n"] == 4 and s["success"] == 2 and s["failures"] == {"not_seated": 2}
    assert s["t_insert_mean_s"] == pytest.approx(2.5)


def test_report_reads_a_directory_with_a_torn_file_and_leaves_it_byte_identical(tmp_path):
    from vfi.eval.report import write_report

    cfg = dict(policy="oracle", socket="hdmi")
    d = tmp_path / "runs"
    d.mkdir()
    (d / "a.jsonl").write_text("\n".join(json.dumps(_rec(i, cfg)) for i in range(6)) + "\n")
    torn = _torn(d / "b.jsonl", dict(policy="blind", socket="hdmi"))
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    out = write_report([str(d)], str(tmp_path / "rep"))
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before and before["b.jsonl"] == torn
    md = open(out["markdown"]).read()
    assert "oracle/hdmi | 6 | 3 (50.0%)" in md and "blind/hdmi | 3 |" in md
    page = open(out["html"]).read()
    assert page.count("data:image/png;base64,") == 2 and "<td>oracle/hdmi</td>" in page and "src=\"success.png" not in page
    assert "| oracle/hdmi | not_seated: 3 |" in md
    with pytest.raises(ValueError, match="does not exist"):
        write_report([str(tmp_path / "none.jsonl")], str(tmp_path / "rep"))
    with pytest.raises(ValueError, match="would overwrite the input"):
        write_report([out["markdown"]], str(tmp_path / "rep"))


def test_video_paths():
    from vfi.eval.trial import video_path

    assert video_path("out/v.mp4", 3, 1) == "out/v.mp4"
    assert video_path("out/v.mp4", 3, 2) == "out/v_ep3.mp4"


def test_paired_comparisons_count_discordant_episodes_with_exact_mcnemar():
    from vfi.eval.stats import mcnemar_exact, paired_comparisons

    assert mcnemar_exact(0, 5) == pytest.approx(0.0625) and mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0
    recs = []
    for seed in range(10):
        for pol, ok in (("vision-approach", seed < 5), ("vision-force", seed < 9)):
            recs.append(dict(episode=seed, seed=200000 + seed, success=ok, config=dict(policy=pol, socket="hdmi", perturb=[])))
    recs.append(dict(episode=20, seed=200020, success=True, config=dict(policy="vision-force", socket="hdmi", perturb=[])))
    (q,) = paired_comparisons(recs)
    assert (q["a"], q["b"], q["n"], q["a_only"], q["b_only"]) == ("vision-approach", "vision-force", 10, 0, 4)
    assert q["p"] == pytest.approx(0.125)


def test_report_draws_a_sweep_and_sets_the_papers_figures_beside_ours(tmp_path):
    from vfi.eval.report import write_report

    recs = []
    for slip, k_vf, k_vo in ((0.0, 10, 7), (0.25, 9, 4), (0.5, 8, 1)):
        for pol, k in (("vision-force", k_vf), ("vision-only", k_vo)):
            pert = [] if slip == 0 else [f"grasp_slip={slip}"]
            cfg = dict(policy=pol, socket="hdmi", perturb=pert, cell=dict(grasp_slip=slip))
            recs += [dict(_rec(i, cfg), success=i < k, attempts=2 if i < 5 else 4, seed=1000 + i) for i in range(10)]
    write_records(str(tmp_path / "r.jsonl"), recs)
    out = write_report([str(tmp_path / "r.jsonl")], str(tmp_path / "rep"))
    assert out["plots"] == ["distributions.png", "success.png", "sweep_grasp_slip.png"]
    md = open(out["markdown"]).read()
    assert "vision-only/hdmi [grasp_slip=0.5] | 10 | 1 (10.0%)" in md
    # Paired: in the default cell only vision-force seated episodes 7-9.
    assert "| hdmi | default | vision-force | vision-only | 10 | 3 | 0 | 0.25 |" in md
    # The two-step figure: seated within 2 corrections (attempts <= 3) is episodes 0-4.
    assert "| 77 % | vision-only/hdmi: 7/10 (70 %) |" in md and "vision-force/hdmi: 5/10 (50 %)" in md
    # It opens with the policy x type grid per condition, then the paired table, then the detail.
    grid = md.index("## Success: policy × socket type")
    assert grid < md.index("## Paired comparisons") < md.index("## Success per policy, socket type and condition")
    assert md.index("**default**") < md.index("**grasp_slip=0.25**") < md.index("**grasp_slip=0.5**")
    assert "| vision-force | 10 / 10 (72.2–100.0 %) |" in md and "| vision-only | 1 / 10 (1.8–40.4 %) |" in md


_HOLD = """
import sys
from vfi.results import ResultsWriter
with ResultsWriter(sys.argv[1], dict(policy="oracle", socket="hdmi")) as w:
    w.append(dict(episode=0, success=True))
    print("holding", flush=True)
    sys.stdin.read()
"""


def test_a_second_writer_of_one_file_is_refused_while_the_first_writes(tmp_path):
    import subprocess
    import sys

    cfg = dict(policy="oracle", socket="hdmi")
    p = tmp_path / "r.jsonl"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(p)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "holding\n"
        with pytest.raises(ResultsError, match=r"r.jsonl is being written by another run"):
            ResultsWriter(str(p), cfg)
    finally:
        holder.communicate("")
    assert holder.returncode == 0
    with ResultsWriter(str(p), cfg) as w:
        assert set(w.done) == {0}
        with pytest.raises(ResultsError, match="being written by another run"):
            ResultsWriter(str(p), cfg)
        w.append(dict(episode=1, success=False))
    assert [r["episode"] for r in read_records(str(p))] == [0, 1]


def test_report_counts_an_episode_once_when_a_file_is_given_twice_or_copied(tmp_path):
    from vfi.eval.report import write_report

    cfg = dict(policy="oracle", socket="hdmi", campaign_seed=1000)
    a, b = tmp_path / "a.jsonl", tmp_path / "copy.jsonl"
    a.write_text("".join(json.dumps(dict(_rec(i, cfg), seed=1000 + i)) + "\n" for i in range(4)))
    b.write_bytes(a.read_bytes())
    out = write_report([str(a), str(a), str(b)], str(tmp_path / "rep"))
    assert out["summary"]["oracle/hdmi"]["n"] == 4 and out["duplicates"] == 4
    md = open(out["markdown"]).read()
    assert "From 2 results files (4 episodes; 4 records of an episode already counted" in md
    assert md.count(f"`{a}`") == 1
    # The same episodes from a campaign started 2 seeds later: seeds 1002, 1003 are the same episodes.
    later = tmp_path / "later.jsonl"
    later.write_text("".join(json.dumps(dict(_rec(i, dict(cfg, campaign_seed=1002)), seed=1002 + i)) + "\n" for i in range(4)))
    assert write_report([str(a), str(later)], str(tmp_path / "rep2"))["summary"]["oracle/hdmi"]["n"] == 6


def test_report_keeps_runs_with_other_calibration_force_limit_or_code_apart(tmp_path):
    from vfi.eval.report import write_report

    base = dict(policy="vision-only", socket="hdmi", perturb=[], force_limit=40.0, calib_dir="calibration/data",
                calibration={"wrist.json": "ab"}, code_version="0.1.0+aaaaaaa")
    runs = {"default": base, "ablation": dict(base, calib_dir=None, calibration={}),
            "soft": dict(base, force_limit=30.0), "other code": dict(base, code_version="0.1.0+bbbbbbb")}
    recs = []
    for name, cfg in runs.items():
        recs += [dict(_rec(i, cfg), success=name == "default" or i < 2, seed=1000 + i) for i in range(4)]
    write_records(str(tmp_path / "r.jsonl"), recs)
    out = write_report([str(tmp_path / "r.jsonl")], str(tmp_path / "rep"))
    rows = {k: s["success"] for k, s in out["summary"].items()}
    calibrated = f"calib_dir=calibration/data, calibration=#{_hash({'wrist.json': 'ab'})}"
    default = f"vision-only {{{calibrated}, code_version=0.1.0+aaaaaaa, force_limit=40.0}}"
    ablation = "vision-only {calib_dir=none, calibration=none, code_version=0.1.0+aaaaaaa, force_limit=40.0}"
    assert rows == {"vision-only/hdmi " + default[len("vision-only "):]: 4,
                    "vision-only/hdmi " + ablation[len("vision-only "):]: 2,
                    f"vision-only/hdmi {{{calibrated}, code_version=0.1.0+aaaaaaa, force_limit=30.0}}": 2,
                    f"vision-only/hdmi {{{calibrated}, code_version=0.1.0+bbbbbbb, force_limit=40.0}}": 2}
    assert all(s["n"] == 4 for s in out["summary"].values())
    # The ablation is paired with the calibrated run, episode by episode, not written over it.
    (q,) = [q for q in out["paired"] if {q["a"], q["b"]} == {default, ablation}]
    assert q["n"] == 4 and q["a_only"] + q["b_only"] == 2
    # One run, one row as before: no label.
    assert list(summarize([_rec(i, base) for i in range(2)])) == ["vision-only/hdmi"]


def _hash(v) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(v, sort_keys=True).encode()).hexdigest()[:7]


def test_a_plug_seated_after_a_force_limit_stop_is_a_success_that_says_the_limit_tripped():
    from types import SimpleNamespace

    import numpy as np

    from policies import PolicyOutcome
    from vfi.connectors import get_spec
    from vfi.eval.trial import score_episode

    def env(seated: bool):
        return SimpleNamespace(connector=get_spec("hdmi"), layout=SimpleNamespace(types=["hdmi"]),
                               socket_poses=lambda: [np.eye(4)], seated=lambda: (seated, 0.004 if seated else 0.0),
                               target_socket_pose=np.eye(4), plug_pose=lambda: np.eye(4))

    tripped = PolicyOutcome(np.eye(4), t_insert_s=1.0, peak_force_n=41.0, failure="force_limit")
    rec = score_episode(env(True), tripped)
    assert rec["success"] and rec["failure"] is None and rec["force_limit_tripped"]
    rec = score_episode(env(False), tripped)
    assert not rec["success"] and rec["failure"] == "force_limit" and rec["force_limit_tripped"]
    rec = score_episode(env(True), PolicyOutcome(np.eye(4), t_insert_s=1.0, peak_force_n=12.0))
    assert rec["success"] and not rec["force_limit_tripped"]
    s = summarize([dict(_rec(0, dict(policy="vision-force", socket="hdmi")), force_limit_tripped=True),
                   _rec(1, dict(policy="vision-force", socket="hdmi"))])
    assert s["vision-force/hdmi"]["force_limit_tripped"] == 1


def test_records_are_strict_json_with_non_finite_numbers_as_null(tmp_path):
    """A reading that came out NaN or infinite (a failed probe's correction)
    is written as null: every line parses with a parser that refuses NaN and
    Infinity, and nothing else in the record changes."""
    import json
    import math

    from vfi.results import ResultsWriter, read_records

    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    path = str(tmp_path / "r.jsonl")
    rec = dict(episode=0, success=False, correction=[math.nan, 0.5, math.inf], nested={"x": -math.inf, "y": 1.0})
    with ResultsWriter(path, {"policy": "p"}) as w:
        w.append(rec)
    lines = open(path).read().splitlines()
    got = [json.loads(line, parse_constant=refuse) for line in lines]
    assert got[0]["correction"] == [None, 0.5, None] and got[0]["nested"] == {"x": None, "y": 1.0}
    assert read_records(path)[0]["correction"] == [None, 0.5, None]
