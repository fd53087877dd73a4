"""`vfi campaign`: conditions and config files, bad input, and on the cell:
records independent of the number of workers and of the backend, a killed
driver resumed and a killed worker replaced with every episode exactly once."""

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest
import tyro

from vfi.cli import main
from vfi.errors import InputError
from vfi.eval.campaign import Campaign, check, conditions, load_defaults, run_campaign
from vfi.eval.trial import WALL_CLOCK_FIELDS
from vfi.results import read_records

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


def test_conditions_from_condition_and_sweep():
    c = Campaign(condition=["default", "grasp_slip=0.001 hand_eye_drift=0.001"], sweep=["arm_joint_offset_deg=0.02,0.05"])
    assert conditions(c) == [("default", []), ("grasp_slip=0.001 hand_eye_drift=0.001", ["grasp_slip=0.001", "hand_eye_drift=0.001"]),
                             ("arm_joint_offset_deg=0.02", ["arm_joint_offset_deg=0.02"]),
                             ("arm_joint_offset_deg=0.05", ["arm_joint_offset_deg=0.05"])]
    assert conditions(Campaign()) == [("default", [])]


def test_a_toml_file_gives_the_fields_and_the_command_line_overrides_it(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('policies = ["oracle", "blind"]\nsockets = ["rj45", "usb-a"]\nepisodes = 7\nsweep = ["grasp_slip=0,0.5"]\n')
    c = tyro.cli(Campaign, args=["--config", str(p), "--episodes", "3"], default=load_defaults(str(p)))
    assert (c.policies, c.sockets, c.episodes, c.sweep) == (["oracle", "blind"], ["rj45", "usb-a"], 3, ["grasp_slip=0,0.5"])


CAMPAIGN_BAD = [
    (["--workers", "0"], "--workers 0: must be within [1, 64]"),
    (["--episodes", "0"], "--episodes 0: must be within [1, 100000]"),
    (["--policies", "oracle", "oracle"], "--policies oracle: given more than once"),
    (["--sweep", "grasp_slip"], "--sweep 'grasp_slip': must be KEY=V1,V2"),
    (["--sweep", "grasp_slip=9"], "grasp_slip=9.0: must be within"),
    (["--condition", "default", "default"], "condition 'default' given more than once"),
    (["--policies", "magic"], "unknown policy 'magic'"),
    (["--seed", "5"], "overlap the training seeds"),
    (["--policies", "vision-approach", "--condition", "approach_cameras=false"], "no trial of this campaign can run"),
]


@pytest.mark.parametrize("args,msg", CAMPAIGN_BAD, ids=[a[-1] for a, _ in CAMPAIGN_BAD])
def test_bad_campaign_input_is_refused_before_anything_is_written(args, msg, tmp_path, capsys):
    out = tmp_path / "c"
    assert msg in _error(capsys, ["campaign", "--policies", "blind", "--sockets", "rj45", "--out", str(out), *args])
    assert not out.exists()


@pytest.mark.parametrize("text,msg", [("episodes = 'ten'\n", "episodes must be an integer"),
                                      ("polices = ['oracle']\n", "unknown field 'polices'"),
                                      ("policies = 'oracle'\n", "policies must be a list of strings"),
                                      ("episodes = \n", "not a TOML file")])
def test_bad_config_files_are_refused(text, msg, tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text(text)
    assert msg in _error(capsys, ["campaign", "--config", str(p), "--out", str(tmp_path / "c")])
    assert msg and "does not exist" in _error(capsys, ["campaign", "--config", str(tmp_path / "none.toml")])


@pytest.mark.parametrize("text,msg", [("backend = 'pool'\n", "backend must be one of 'process', 'ray', not 'pool'"),
                                      ("force_limit = true\n", "force_limit must be a number, not True"),
                                      ("ray_address = 6379\n", "ray_address must be a string, not 6379"),
                                      ("allow_truth_labels = 1\n", "allow_truth_labels must be true or false, not 1")])
def test_config_files_are_checked_like_the_command_line(text, msg, tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=re.escape(f"--config {p}: {msg}")):
        load_defaults(str(p))
    assert msg in _error(capsys, ["campaign", "--config", str(p), "--out", str(tmp_path / "c")])
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("campaign,msg", [
    (dict(sweep=["grasp_slip=0,0.0005,0.00050"]), "--sweep 'grasp_slip=0,0.0005,0.00050': grasp_slip takes the value "
                                                  "0.0005 twice ('0.0005' and '0.00050')"),
    (dict(sweep=["n_ports=4,04"]), "n_ports takes the value 4 twice"),
    (dict(condition=["default", "grasp_slip=0"]), "conditions 'default' and 'grasp_slip=0' are the same cell"),
    (dict(condition=["grasp_slip=0.0005 hand_eye_drift=0.001", "hand_eye_drift=0.001 grasp_slip=0.0005"]), "the same cell"),
])
def test_a_sweep_that_repeats_a_value_or_the_same_cell_twice_is_refused(campaign, msg, tmp_path):
    with pytest.raises(InputError, match=re.escape(msg)):
        check(Campaign(policies=["blind"], out=str(tmp_path / "c"), **campaign))
    p = tmp_path / "c.toml"
    p.write_text("".join(f"{k} = {json.dumps(v)}\n" for k, v in campaign.items()))
    with pytest.raises(InputError, match=re.escape(msg)):
        check(load_defaults(str(p)))
    assert not (tmp_path / "c").exists()


def _silent_listener():
    """A TCP port where something listens and never answers (a foreign service)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    return s


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("kind", ["dead", "foreign"])
def test_a_dead_or_foreign_ray_address_is_a_clear_error_within_seconds(kind, tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install -e '.[ray]'")
    listener = _silent_listener() if kind == "foreign" else None
    port = listener.getsockname()[1] if listener else _free_port()
    out = tmp_path / "c"
    # Token authentication off: Ray's own wait for a head that never answers is then minutes long.
    env = dict(os.environ, RAY_AUTH_MODE="disabled")
    env.pop("RAY_ADDRESS", None)
    t0 = time.time()
    try:
        r = subprocess.run([sys.executable, "-m", "vfi.cli", "campaign", "--policies", "blind", "--sockets", "rj45",
                            "--episodes", "1", "--backend", "ray", "--ray-address", f"127.0.0.1:{port}", "--out", str(out)],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    finally:
        if listener:
            listener.close()
    assert time.time() - t0 < 30
    assert r.returncode == 2, r.stderr[-2000:]
    want = "answers, but not as a Ray cluster's head" if kind == "foreign" else "no Ray cluster answers at"
    assert f"vfi: error: --ray-address 127.0.0.1:{port}: " in r.stderr and want in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("args,msg", [(["--sockets", "vga"], "unknown socket type"),
                                      (["--condition", "grasp_slip=9"], "grasp_slip=9.0: must be within"),
                                      (["--workers", "0"], "--workers 0: must be within [1, 64]")])
def test_bad_demo_input_is_refused_before_anything_is_written(args, msg, tmp_path, capsys):
    out = tmp_path / "d"
    assert msg in _error(capsys, ["demo", "--out", str(out), *args])
    assert not out.exists()


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("keep")
    assert "is a file; give a directory" in _error(capsys, ["campaign", "--policies", "blind", "--out", str(f)])
    assert f.read_text() == "keep"


def test_policies_that_need_the_fixed_cameras_are_left_out_where_they_are_lost(tmp_path):
    plan, skipped = check(Campaign(policies=["vision-approach", "blind"], condition=["default", "approach_cameras=false"],
                                   out=str(tmp_path / "c")))
    assert [(t.policy, t.perturb) for t, _ in plan] == [("vision-approach", []), ("blind", []),
                                                         ("blind", ["approach_cameras=false"])]
    assert skipped == ["vision-approach/hdmi [approach_cameras=false]: needs the fixed cameras"]


def test_a_campaign_hands_its_run_options_to_every_trial(tmp_path):
    """trial and campaign share RunOptions (one definition, one default); each
    trial gets the campaign's, its condition's perturbations added (and of
    the policy options, those its policy has: tests/test_policy_options.py)."""
    import dataclasses

    from vfi.eval.campaign import trials
    from vfi.eval.trial import RunOptions, TrialConfig

    shared = {f.name for f in dataclasses.fields(RunOptions)}
    assert shared == {"seed", "perturb", "force_limit", "calib_dir", "allow_truth_labels", "policy_option"}
    assert issubclass(TrialConfig, RunOptions) and issubclass(Campaign, RunOptions)
    c = Campaign(policies=["blind"], seed=1234, perturb=["grasp_slip=0.0005"], force_limit=25.0, calib_dir="none",
                 allow_truth_labels=True, condition=["default", "arm_joint_offset_deg=0.05"], out=str(tmp_path / "c"))
    got = [t.run_options() for t in trials(c)]
    assert got == [dict(c.run_options(), perturb=c.perturb + extra) for extra in ([], ["arm_joint_offset_deg=0.05"])]
    assert all(t.policy_option == [] for t in trials(c))


def test_a_campaigns_episodes_are_frozen_jobs_carrying_the_calibration_read_once(tmp_path):
    """The driver's units: one frozen job per episode not yet recorded, each
    with the calibration its trial read (one object, pickled to a worker),
    so no worker reads a calibration file."""
    import dataclasses
    import pickle
    from types import SimpleNamespace

    import numpy as np

    from vfi.config import parse_perturb as _parse
    from vfi.eval.campaign import _units

    plan, _ = check(Campaign(policies=["vision-only", "blind"], episodes=3, seed=1000, condition=["default", "grasp_slip=0.0005"],
                             out=str(tmp_path / "c")))
    writers = [SimpleNamespace(done={1: {}} if k == 0 else {}) for k in range(len(plan))]
    units = _units(plan, writers)
    assert sorted((k, j.episode) for k, j in units) == sorted((k, i) for k in range(4) for i in range(3) if (k, i) != (0, 1))
    for k, job in units:
        t, p = plan[k]
        assert (job.policy, job.socket, job.cell, job.seed, job.force_limit) == (
            t.policy, t.socket, _parse(t.perturb), 1000 + job.episode, t.force_limit)
        assert job.cell is p.cell  # parsed once, when the trial was prepared
        assert job.calibration is p.calibration
    vision = next(j for k, j in units if j.policy == "vision-only")
    assert vision.calibration.wrist.method != "nominal" and set(vision.calibration.files) == {"wrist.json"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        vision.seed = 0
    back = pickle.loads(pickle.dumps(vision))
    assert np.array_equal(back.calibration.wrist.X_HC, vision.calibration.wrist.X_HC) and back.seed == vision.seed


# ---------------------------------------------------------------- on the cell

SEED = 1000
POLICIES = ("blind", "oracle", "vision-only")
"""vision-only for the perception in the loop: its records must not depend on
the process either (torch's thread count would change them)."""


def _campaign(out, **kw) -> Campaign:
    return Campaign(**dict(dict(policies=list(POLICIES), sockets=["rj45"], episodes=2, seed=SEED, out=str(out)), **kw))


def _argv(c: Campaign) -> list[str]:
    return ["campaign", "--policies", *c.policies, "--sockets", *c.sockets, "--episodes", str(c.episodes),
            "--seed", str(c.seed), "--workers", str(c.workers), "--out", c.out]


def _records(out) -> dict:
    """(policy, episode) -> record without its wall-clock fields; asserts each episode once."""
    got = {}
    for pol in POLICIES:
        for r in read_records(os.path.join(out, "default", f"{pol}_rj45.jsonl")):
            assert (pol, r["episode"]) not in got, f"{pol} episode {r['episode']} written twice"
            got[pol, r["episode"]] = {k: v for k, v in r.items() if k not in WALL_CLOCK_FIELDS}
    return got


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("one") / "c"
    run_campaign(_campaign(out), progress=False)
    recs = _records(out)
    assert sorted(recs) == [(p, i) for p in sorted(POLICIES) for i in range(2)]
    assert all(recs["oracle", i]["success"] for i in range(2)) and not any(recs["blind", i]["success"] for i in range(2))
    return recs


def _start(c: Campaign) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "vfi.cli", *_argv(c)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _wait_records(out, n: int, proc, timeout: float = 300) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        files = [os.path.join(out, "default", f"{p}_rj45.jsonl") for p in POLICIES]
        if sum(len(read_records(f)) for f in files) >= n:
            return
        assert proc.poll() is None, "the campaign ended early"
        time.sleep(0.5)
    raise AssertionError("no records in time")


def _workers(pid: int) -> list[int]:
    """The pool processes of a driver (not the multiprocessing resource tracker)."""
    out = []
    for d in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read()
        except (FileNotFoundError, ProcessLookupError, ValueError, IndexError, PermissionError):
            continue
        if ppid == pid and b"spawn_main" in cmd:
            out.append(int(d))
    return out


def _gone(pids, timeout: float = 15) -> bool:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if not [p for p in pids if os.path.exists(f"/proc/{p}") and "Z" not in open(f"/proc/{p}/stat").read().split()[2]]:
            return True
        time.sleep(0.3)
    return False


@pytest.mark.sim
def test_two_workers_give_the_same_records_and_a_killed_driver_resumes_exactly_once(one_worker, tmp_path):
    c = _campaign(tmp_path / "c", workers=2)
    proc = _start(c)
    _wait_records(c.out, 1, proc)
    workers = _workers(proc.pid)
    assert len(workers) == 2
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _gone(workers), "pool processes outlived their driver"
    assert len(_records(c.out)) < 6
    run_campaign(c, progress=False)  # the same command again: resumes
    assert _records(c.out) == one_worker


@pytest.mark.sim
def test_a_killed_worker_is_replaced_and_every_episode_runs_once(one_worker, tmp_path):
    c = _campaign(tmp_path / "c", workers=2)
    proc = _start(c)
    _wait_records(c.out, 1, proc)
    os.kill(_workers(proc.pid)[0], signal.SIGKILL)
    assert proc.wait(timeout=600) == 0
    assert _records(c.out) == one_worker


def _default_ray_cluster_file() -> str:
    """Where `ray start` records its head and `ray.init()` looks for one by default."""
    tmp = os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp"
    return os.path.join(tmp, "ray", "ray_current_cluster")


def _contents(path: str) -> str | None:
    return open(path).read() if os.path.exists(path) else None


@pytest.mark.sim
def test_the_ray_backend_gives_the_process_pool_records(one_worker, tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install -e '.[ray]'")
    ray_bin = shutil.which("ray", path=os.path.dirname(sys.executable))
    port = 20000 + secrets.randbelow(20000)
    env = dict(os.environ, RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(16))
    cluster_file = _default_ray_cluster_file()
    before = _contents(cluster_file)
    # Ray's own files in a directory of this test's (short: Ray's socket paths
    # must fit 107 bytes), so no cluster file is left where ray.init() would
    # look; and the head started elsewhere than the driver, as on a cluster:
    # its workers run in the head's directory, where the driver's relative
    # calibration path names nothing.
    ray_tmp = tempfile.mkdtemp(prefix="vfi-ray-", dir="/tmp")
    head_dir = tmp_path / "head"
    head_dir.mkdir()
    # A head started as a cluster would be; --block keeps it ours to stop.
    head = subprocess.Popen([ray_bin, "start", "--head", "--block", f"--port={port}", "--num-cpus=2", f"--temp-dir={ray_tmp}",
                             "--include-dashboard=false", "--disable-usage-stats"], env=env, cwd=head_dir,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        c = _campaign(tmp_path / "c", workers=2, backend="ray", ray_address=f"127.0.0.1:{port}")
        argv = [*_argv(c), "--backend", "ray", "--ray-address", c.ray_address]
        t0 = time.time()
        while True:
            r = subprocess.run([sys.executable, "-m", "vfi.cli", *argv], cwd=ROOT, env=env, capture_output=True, text=True)
            starting = "Could not" in r.stderr + r.stdout or "no Ray cluster answers" in r.stderr
            if r.returncode == 0 or time.time() - t0 > 120 or not starting:
                break
            time.sleep(2)  # the head is still starting
        assert r.returncode == 0, r.stderr[-2000:]
        assert json.loads(r.stdout.strip().splitlines()[-1])["episodes"] == 6
        assert _records(c.out) == one_worker
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            # A --block head does not always stop on SIGTERM; its processes are all in its session.
            os.killpg(head.pid, signal.SIGKILL)
            head.wait(timeout=30)
        shutil.rmtree(ray_tmp, ignore_errors=True)
    assert _contents(cluster_file) == before


@pytest.mark.sim
def test_without_an_address_the_ray_backend_runs_on_a_private_instance(tmp_path):
    """Neither a cluster file left by a stopped head nor a RAY_ADDRESS of a dead
    one is joined: without --ray-address the campaign starts its own Ray."""
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install -e '.[ray]'")
    ray_tmp = tempfile.mkdtemp(prefix="vfi-ray-", dir="/tmp")
    try:
        dead = f"127.0.0.1:{_free_port()}"
        cluster_file = os.path.join(ray_tmp, "ray", "ray_current_cluster")
        os.makedirs(os.path.dirname(cluster_file))
        with open(cluster_file, "w") as f:
            f.write(dead)
        env = dict(os.environ, RAY_TMPDIR=ray_tmp, RAY_ADDRESS=dead, RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(16))
        out = tmp_path / "c"
        r = subprocess.run([sys.executable, "-m", "vfi.cli", "campaign", "--policies", "blind", "--sockets", "rj45", "--episodes",
                            "1", "--seed", str(SEED), "--backend", "ray", "--out", str(out)],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        assert json.loads(r.stdout.strip().splitlines()[-1])["episodes"] == 1
        assert [rec["episode"] for rec in read_records(str(out / "default" / "blind_rj45.jsonl"))] == [0]
        assert _contents(cluster_file) == dead
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
