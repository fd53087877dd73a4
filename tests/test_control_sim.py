"""Simulation tests of the controller, the force limit, and the runner."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import tasks  # noqa: F401
from tasks.interface import CellArm
from tasks.scripted import measure_stiffness, measure_tracking
from vfi.control.motion import ForceWatch, insert_compliant, move_linear, pre_insertion_pose, tare
from vfi.eval.trial import WALL_CLOCK_FIELDS, TrialConfig, run_trial
from vfi.geometry import make_pose
from vfi.results import read_records as read_results

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def env(cell_env):
    return cell_env("usb-a")


def test_impedance_stiffness_within_5_percent(env):
    env.reset(seed=0)
    k = measure_stiffness(env.unwrapped)
    assert np.all(np.abs(k / 2000.0 - 1) < 0.05), k


def test_tracking_of_a_5cm_move(env):
    env.reset(seed=1)
    r = measure_tracking(env.unwrapped)
    assert r["max_dev_mm"] < 2.0 and r["final_err_mm"] < 0.01 and r["settle_to_10um_s"] < 1.0, r
    arm = CellArm(env.unwrapped)
    X1 = arm.tool_pose() @ make_pose(p=np.array([0.0, 0.05, 0.0]))
    assert move_linear(arm, X1, speed=0.1).ok


def test_misaligned_press_stops_at_the_force_bound(env):
    env.reset(seed=2)
    u = env.unwrapped
    arm = CellArm(u)
    X_Ws = u.target_socket_pose @ make_pose(p=np.array([0.003, 0.0, 0.0]))
    assert move_linear(arm, pre_insertion_pose(X_Ws, 0.005)).ok
    w = ForceWatch(tare(arm), 6.0)
    r = insert_compliant(arm, X_Ws, 0.005, u.connector.insertion_depth, 0.01, w,
                         stiffness=(2000, 2000, 3000, 60, 60, 60))
    assert r.reason == "force_limit" and not r.ok
    assert 6.0 < w.peak < 9.0
    assert not u.seated()[0]


def _strip(recs):
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK_FIELDS} for r in recs]


def test_sigkill_and_resume_loses_and_duplicates_nothing(tmp_path):
    ref = str(tmp_path / "ref.jsonl")
    run_trial(TrialConfig(policy="oracle", socket="usb-a", episodes=3, seed=1007, out=ref), progress=False)
    out = str(tmp_path / "killed.jsonl")
    cmd = [sys.executable, "-m", "vfi.cli", "trial", "--policy", "oracle", "--socket", "usb-a", "--episodes", "3",
           "--seed", "1007", "--out", out]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 120:
        if os.path.exists(out) and open(out).read().count("\n") >= 1:
            break
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    n_before = len(read_results(out))
    assert 1 <= n_before < 3
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    got = read_results(out)
    assert [r["episode"] for r in got] == [0, 1, 2]
    assert _strip(got) == _strip(read_results(ref))


def test_trial_refuses_a_file_of_another_configuration_untouched(tmp_path, capsys):
    from vfi.cli import main

    other = tmp_path / "other.jsonl"
    body = json.dumps(dict(episode=0, config=dict(policy="blind"))) + "\n"
    other.write_text(body)
    with pytest.raises(SystemExit):
        main(["trial", "--out", str(other), "--episodes", "1"])
    assert "different configuration" in capsys.readouterr().err
    assert other.read_text() == body


def test_move_until_contact_finds_the_face_and_retreat_backs_out(env):
    from vfi.control.motion import move_until_contact, retreat

    env.reset(seed=4, options=dict(panel_pose=dict(dxyz=(0, 0, 0), abg_deg=(0, 0, 0))))
    u = env.unwrapped
    arm = CellArm(u)
    X_Ws = u.target_socket_pose @ make_pose(p=np.array([0.004, 0.0, 0.0]))  # beside the opening: solid face
    assert move_linear(arm, pre_insertion_pose(X_Ws, 0.005)).ok
    w = ForceWatch(tare(arm), 30.0)
    r = move_until_contact(arm, pre_insertion_pose(X_Ws, 0.005), -X_Ws[:3, 2], 0.01, 0.015, 2.0, w)
    assert r.ok and r.travel == pytest.approx(0.005, abs=0.0015), r
    assert retreat(arm, X_Ws, 0.01).ok
    assert (np.linalg.inv(X_Ws) @ arm.tool_pose())[2, 3] == pytest.approx(0.01, abs=1e-4)


def test_bench_reports_sane_orders_of_magnitude(tmp_path):
    from vfi.eval.bench import Bench, run_bench

    r = run_bench(Bench(repeats=2, out=str(tmp_path)))
    # Loose bounds (an order of magnitude around this machine's medians).
    assert 0.01 < r["reset_s_median"] < 2.0
    assert 0 < r["step_s_median"] < 0.2  # ~1 ms, rounded to the millisecond
    for cam in ("wrist", "mono1", "mono2", "mono1_full"):
        assert 0.01 < r[f"render_{cam}_s_median"] < 5.0  # mono ~0.1-0.3 s (supersampled tool window)
    # A still scene's second exposure renders nothing: the noise only.
    assert r["render_mono1_again_s_median"] < 0.5 * r["render_mono1_s_median"]
    stages = [r[f"sim_step_{k}_ms"] for k in ("law", "ft_model", "physx")]
    assert all(0.001 < v < 10.0 for v in stages) and sum(stages) < r["sim_step_total_ms"]
    assert 0.1 < r["oracle_real_time_factor_median"] < 100.0
    # The two-camera paper processing of one image pair (both cameras to E): ~10 ms here.
    assert 0.5 < r["approach_pair_ms_median"] < 100.0
    assert json.load(open(tmp_path / "bench.json")) == r
