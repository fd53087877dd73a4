import ast
import dataclasses
import json
import pathlib

import pytest

from policies import POLICIES, make_policy
from vfi.eval.trial import check_resumable, read_results, summarize, wilson_interval
from vfi.observation import CameraFrame, Observation

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(99, 100)
    assert lo == pytest.approx(0.9455, abs=1e-3) and hi == pytest.approx(0.9982, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown policy 'magic'.*blind.*oracle"):
        make_policy("magic")
    assert {"oracle", "blind"} <= set(POLICIES)


def _rec(i, cfg):
    return dict(episode=i, config=cfg, success=i % 2 == 0, t_insert_s=1.0 + i, peak_force_n=2.0, eps_pos_mm=0.0,
                failure=None if i % 2 == 0 else "not_seated", wall_s=3.0)


def test_resume_reads_complete_records_and_drops_torn_line(tmp_path):
    cfg = dict(policy="oracle", socket="hdmi")
    p = tmp_path / "r.jsonl"
    p.write_text("\n".join(json.dumps(_rec(i, cfg)) for i in range(3)) + '\n{"episode": 3, "conf')
    assert check_resumable(str(p), cfg) == {0, 1, 2}
    assert p.read_text().endswith("\n") and len(read_results(str(p))) == 3


def test_results_of_another_configuration_are_refused_untouched(tmp_path):
    p = tmp_path / "r.jsonl"
    body = json.dumps(_rec(0, dict(policy="oracle", socket="hdmi"))) + "\n"
    p.write_text(body)
    with pytest.raises(ValueError, match="different configuration.*policy"):
        check_resumable(str(p), dict(policy="blind", socket="hdmi"))
    assert p.read_text() == body
    (tmp_path / "bad.jsonl").write_text("garbage\n")
    with pytest.raises(ValueError, match="not a JSON line"):
        check_resumable(str(tmp_path / "bad.jsonl"), {})


def test_summary_statistics():
    cfg = dict(policy="oracle", socket="hdmi")
    s = summarize([_rec(i, cfg) for i in range(4)])["oracle/hdmi"]
    assert s["n"] == 4 and s["success"] == 2 and s["failures"] == {"not_seated": 2}
    assert s["t_insert_mean_s"] == pytest.approx(2.5)


RESTRICTED = ["policies", "vfi/perception", "vfi/force", "calibration"]
TRUTH_NAMES = {"_env", "unwrapped", "target_socket_pose", "socket_poses", "seating", "seated", "plug_pose",
               "ft_true", "ft_payload_truth", "true_camera_pose", "true_intrinsics", "segmentation", "hw"}


def test_privilege_boundary():
    """Observation-only code never imports the task package nor touches the
    names through which the simulator's truth is reachable."""
    for d in RESTRICTED:
        for path in (ROOT / d).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    assert not any(a.name.split(".")[0] in ("tasks", "mani_skill", "sapien") for a in node.names), path
                if isinstance(node, ast.ImportFrom) and node.module:
                    assert node.module.split(".")[0] not in ("tasks", "mani_skill", "sapien"), (path, node.module)
                if isinstance(node, ast.Attribute):
                    assert node.attr not in TRUTH_NAMES, (path, node.attr)


def test_observation_carries_sensor_data_only():
    assert {f.name for f in dataclasses.fields(Observation)} == {"t", "q", "dq", "ft", "cameras"}
    assert {f.name for f in dataclasses.fields(CameraFrame)} == {"image", "K", "depth"}


def test_report_writes_markdown_and_plot(tmp_path):
    from vfi.eval.report import write_report

    cfg = dict(policy="oracle", socket="hdmi")
    p = tmp_path / "r.jsonl"
    p.write_text("\n".join(json.dumps(_rec(i, cfg)) for i in range(6)) + "\n")
    out = write_report([str(p)], str(tmp_path / "rep"))
    md = open(out["markdown"]).read()
    assert "oracle/hdmi | 6 | 3 (50.0%)" in md
    assert pathlib.Path(out["plot"]).stat().st_size > 1000
    with pytest.raises(ValueError, match="does not exist"):
        write_report([str(tmp_path / "none.jsonl")], str(tmp_path / "rep"))


def test_video_paths():
    from vfi.eval.trial import video_path

    assert video_path("out/v.mp4", 3, 1) == "out/v.mp4"
    assert video_path("out/v.mp4", 3, 2) == "out/v_ep3.mp4"
