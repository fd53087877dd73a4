"""Every command: its --help, its smallest real invocation, and bad input
refused with a clear message before anything is built or written."""

import json
import pathlib
import shutil

import pytest

from vfi.cli import COMMANDS, main, resolve
from vfi.errors import InputError


def _run(capsys, argv) -> dict:
    main(argv)
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("key", sorted(COMMANDS), ids=lambda k: " ".join(k))
def test_help_of_every_command(key, capsys):
    cls, runner, _ = resolve(key)
    assert callable(runner)
    with pytest.raises(SystemExit) as e:
        main([*key, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "usage: vfi " + " ".join(key) in out and "--seed" in out
    assert "--connectors DIR" in out and "--models DIR" in out
    if key in (("trial",), ("campaign",)):
        assert "--policy-option" in out


def test_unknown_command(capsys):
    assert "unknown command 'frobnicate'" in _error(capsys, ["frobnicate"])


TRIAL_BAD = [
    (["--force-limit", "nan"], "--force-limit nan: must be a finite force in (0, 100] N"),
    (["--force-limit", "-5"], "--force-limit -5.0: must be a finite force"),
    (["--perturb", "panel_pos_range=nan"], "panel_pos_range=nan: must be a finite number"),
    (["--perturb", "grasp_rot_err_deg=inf"], "grasp_rot_err_deg=inf: must be a finite number"),
    (["--perturb", "panel_xyz=5.55,0,0.08"], "panel_xyz=5.55,0.0,0.08: x must be within [0.45, 0.65] m"),
    (["--perturb", "camera_mount_err=0.5"], "camera_mount_err=0.5: must be within [0.0, 0.005] m"),
    (["--perturb", "hardware_seed=-1"], "hardware_seed=-1: must be within [0, 2147483647]"),
    (["--perturb", "n_ports=4", "n_ports=5"], "--perturb n_ports: given more than once"),
    (["--perturb", "panel_pos_range"], "expected KEY=VALUE"),
    (["--seed", "-1"], "--seed -1: must be >= 0"),
    (["--seed", "5"], "overlap the training seeds 0-999"),
    (["--seed", "199995"], "straddle the development and test ranges"),
    (["--episodes", "0"], "--episodes 0: must be within [1, 100000]"),
    (["--policy", "magic"], "unknown policy 'magic'"),
    (["--policy", "no_such_module:Policy"], "no module named 'no_such_module' (it must be importable"),
    (["--policy", "policies:NoSuchPolicy"], "policies has no policy class 'NoSuchPolicy'"),
    (["--policy", "policies.base:EpisodeContext"], "has no policy class 'EpisodeContext' (a class with a run(ctx)"),
    (["--policy", "oracle:"], "give package.module:Class"),
    (["--policy", "policy_spy:BadDeclarations"], "calib_files must be a tuple of wrist.json or stereo.json, not ('ft.json',)"),
    (["--socket", "vga"], "unknown socket type"),
    (["--policy", "vision-only", "--calib-dir", "no/such/dir"], "--calib-dir 'no/such/dir' does not exist"),
    (["--video", "v.gif"], "--video 'v.gif': must end in .mp4 or .png"),
    (["--policy", "vision-approach", "--perturb", "approach_cameras=false"], "needs the fixed cameras; this cell has none"),
]


@pytest.mark.parametrize("argv,msg", TRIAL_BAD, ids=[" ".join(a) for a, _ in TRIAL_BAD])
def test_trial_bad_input_is_refused_before_anything_is_written(argv, msg, tmp_path, capsys):
    out = tmp_path / "sub" / "r.jsonl"
    assert msg in _error(capsys, ["trial", "--out", str(out), *argv])
    assert not (tmp_path / "sub").exists()


@pytest.mark.parametrize("perturb,msg", [("panel_pos_range=0.01", "the panel's randomization is the calibration's own"),
                                          ("mono_mount_err=0.5", "must be within [0.0, 0.02] m")])
def test_calibrate_stereo_bad_cell_is_refused_before_anything_is_built(perturb, msg, tmp_path, capsys):
    out = tmp_path / "cal"
    assert msg in _error(capsys, ["calibrate", "stereo", "--perturb", perturb, "--out", str(out)])
    assert not out.exists()


def test_a_missing_force_network_is_refused(tmp_path, capsys, monkeypatch):
    import policies.force

    monkeypatch.setattr(policies.force, "CHECKPOINT_DIR", str(tmp_path / "checkpoints"))
    out = tmp_path / "r.jsonl"
    err = _error(capsys, ["trial", "--policy", "wrist-force", "--socket", "usb-a", "--out", str(out)])
    assert "force_usb-a.pt, which does not exist" in err and not out.exists()


def test_a_truth_labelled_force_network_is_refused_unless_asked(tmp_path, capsys, monkeypatch):
    """`vfi train force --labels truth` makes the ablation's network: no cell
    has truth labels, so a policy runs it only with --allow-truth-labels, and
    its records then name it."""
    import policies.force
    from vfi.control.probe import n_features
    from vfi.eval.trial import TrialConfig, prepare
    from vfi.force.network import ForceNet, save_force_net

    monkeypatch.setattr(policies.force, "CHECKPOINT_DIR", str(tmp_path / "checkpoints"))
    save_force_net(ForceNet(4, n_features("straight")), str(tmp_path / "checkpoints" / "force_usb-a.pt"),
                   dict(labels="truth", socket="usb-a"))
    out = tmp_path / "r.jsonl"
    err = _error(capsys, ["trial", "--policy", "wrist-force", "--socket", "usb-a", "--out", str(out)])
    assert "force_usb-a.pt, a force network trained on the simulator's truth labels" in err
    assert "give --allow-truth-labels" in err and not out.exists()
    cfg = TrialConfig(policy="wrist-force", socket="usb-a", out=str(out), allow_truth_labels=True)
    assert prepare(cfg).config["truth_labelled"] == ["force_usb-a.pt"]
    # A network of vision labels runs as before, its records unchanged.
    save_force_net(ForceNet(4, n_features("straight")), str(tmp_path / "checkpoints" / "force_usb-a.pt"),
                   dict(labels="vision", socket="usb-a"))
    assert "truth_labelled" not in prepare(cfg).config


def test_calibration_that_is_missing_corrupt_or_of_another_cell_is_refused(tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    cal = tmp_path / "cal"
    shutil.copytree("calibration/data", cal)
    (cal / "stereo.json").unlink()
    err = _error(capsys, ["trial", "--policy", "vision-approach", "--calib-dir", str(cal), "--out", str(out)])
    assert "lacks stereo.json, which this policy reads" in err
    (cal / "wrist.json").write_text('{"schema": "vfi.wrist_calibration", "version": 1, "K": [1, 2], '
                                    '"provenance": {"hardware_seed": 7}}')
    err = _error(capsys, ["trial", "--policy", "vision-only", "--calib-dir", str(cal), "--out", str(out)])
    assert "wrist.json" in err and "missing field" in err
    err = _error(capsys, ["trial", "--policy", "vision-only", "--perturb", "hardware_seed=8", "--out", str(out)])
    from vfi.provenance import cell_id

    assert f"was taught on another cell ({cell_id(7)}, this cell {cell_id(8)})" in err and ": 7" not in err
    (cal / "wrist.json").write_text("{ not json")
    assert "is corrupt" in _error(capsys, ["trial", "--policy", "vision-only", "--calib-dir", str(cal), "--out", str(out)])
    assert "is a directory" in _error(capsys, ["trial", "--out", str(tmp_path)])
    assert not out.exists()


def test_the_fixed_cameras_are_part_of_the_stereo_calibrations_identity_only():
    from vfi.config import CellConfig
    from vfi.provenance import ProvenanceError, check_calibration

    wrist = ("wrist.json", "wrist_intrinsics.json")
    for cell in (CellConfig(approach_cameras=False), CellConfig(mono_mount_err=0.002)):
        assert set(check_calibration("calibration/data", wrist, cell.hardware())) == set(wrist)
        with pytest.raises(ProvenanceError, match="stereo.json' was taught on another cell"):
            check_calibration("calibration/data", ("stereo.json",), cell.hardware())
    with pytest.raises(ProvenanceError, match="wrist.json' was taught on another cell .camera_mount_err"):
        check_calibration("calibration/data", wrist, CellConfig(camera_mount_err=0.001).hardware())


def test_calibration_files_name_their_cell_by_an_id_that_is_not_its_seed(tmp_path):
    """The shipped files name the cell by cell_id (a slow hash), never by the
    hardware seed the simulator draws the cell's errors from; a file of the
    old form (the seed) is still read, and checked against the same id."""
    from vfi.config import CellConfig
    from vfi.provenance import ProvenanceError, cell_id, check_calibration

    files = ("wrist.json", "wrist_intrinsics.json", "stereo.json")
    for name in files:
        text = (pathlib.Path("calibration/data") / name).read_text()
        assert "hardware_seed" not in text and json.loads(text)["provenance"]["cell"] == cell_id(7)
    assert cell_id(7) != cell_id(8)
    old = json.loads((pathlib.Path("calibration/data") / "wrist.json").read_text())
    prov = old["provenance"]
    del prov["cell"]
    prov["hardware_seed"] = 7
    (tmp_path / "wrist.json").write_text(json.dumps(old))
    assert set(check_calibration(str(tmp_path), ("wrist.json",), CellConfig().hardware())) == {"wrist.json"}
    with pytest.raises(ProvenanceError, match=f"another cell .{cell_id(7)}, this cell {cell_id(9)}"):
        check_calibration(str(tmp_path), ("wrist.json",), CellConfig(hardware_seed=9).hardware())
    del prov["hardware_seed"]
    (tmp_path / "wrist.json").write_text(json.dumps(old))
    with pytest.raises(ProvenanceError, match="does not record the cell it was taught on"):
        check_calibration(str(tmp_path), ("wrist.json",), CellConfig().hardware())


def test_the_default_calibration_is_the_shipped_one_from_any_working_directory(tmp_path, monkeypatch):
    """--calib-dir's default names the shipped files wherever the command
    runs; the records keep the name as given (their resume key unchanged)."""
    from vfi.eval.trial import TrialConfig, prepare
    from vfi.paths import SHIPPED_CALIBRATION, WRIST_FILE
    from vfi.provenance import sha256

    monkeypatch.chdir(tmp_path)
    p = prepare(TrialConfig(policy="vision-only", out=str(tmp_path / "r.jsonl")))
    assert p.calibration.files == {WRIST_FILE: sha256(f"{SHIPPED_CALIBRATION}/{WRIST_FILE}")}
    assert p.calibration.wrist.method != "nominal" and p.config["calib_dir"] == "calibration/data"
    assert set(p.config["calibration"]) == {"wrist.json"} and set(p.config["checkpoints"]) == {"detector.pt", "espcn_x4.pt"}
    with pytest.raises(InputError, match="--calib-dir 'mine' does not exist"):
        prepare(TrialConfig(policy="vision-only", calib_dir="mine", out=str(tmp_path / "r.jsonl")))


def test_report_smallest_invocation(tmp_path, capsys):
    p = tmp_path / "r.jsonl"
    rec = dict(episode=0, config=dict(policy="oracle", socket="hdmi"), success=True, t_insert_s=1.0, peak_force_n=2.0,
               eps_pos_mm=None, failure=None, wall_s=3.0)
    p.write_text(json.dumps(rec) + "\n")
    res = _run(capsys, ["report", str(p), "--out", str(tmp_path / "rep")])
    assert res["summary"]["oracle/hdmi"]["success"] == 1


def test_a_bug_is_a_traceback_not_bad_input(tmp_path, monkeypatch):
    """Only an InputError is "vfi: error:" and exit 2; a ValueError from a bug propagates (a traceback, exit 1)."""
    import vfi.eval.report

    def bug(a):
        raise ValueError("a bug, not the user's input")

    monkeypatch.setattr(vfi.eval.report, "run_report", bug)
    with pytest.raises(ValueError, match="a bug, not the user's input"):
        main(["report", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "rep")])


def test_report_on_a_record_without_its_policy_is_refused(tmp_path, capsys):
    p = tmp_path / "r.jsonl"
    rec = dict(episode=0, config=dict(socket="hdmi"), success=True, t_insert_s=1.0, peak_force_n=2.0, failure=None, wall_s=3.0)
    p.write_text(json.dumps(rec) + "\n")
    err = _error(capsys, ["report", str(p), "--out", str(tmp_path / "rep")])
    assert f"{p}:1: not a vfi record of this kind (missing config.policy)" in err
    assert not (tmp_path / "rep").exists()


def test_an_out_that_cannot_be_written_is_refused_before_anything_is_built(capsys):
    err = _error(capsys, ["trial", "--out", "/proc/1/x.jsonl"])
    assert "--out '/proc/1/x.jsonl': cannot create it, '/proc/1' is not writable" in err


@pytest.mark.sim
def test_detector_commands_smallest_invocation(tmp_path, capsys):
    """dataset -> train -> eval on a few images: the commands run end to end
    (the shipped detector's rebuild is `vfi dataset detector --n 100 --seed 0`)."""
    data = tmp_path / "data"
    res = _run(capsys, ["dataset", "detector", "--n", "4", "--seed", "0", "--out", str(data)])
    assert res["n"] == 4 and (data / "labels.json").exists()
    assert "reach the test seeds" in _error(capsys, ["dataset", "detector", "--n", "2", "--seed", "200000", "--out",
                                                     str(tmp_path / "x")])
    res = _run(capsys, ["train", "detector", "--data", str(data), "--iters", "2", "--out", str(tmp_path / "d.pt")])
    assert res["n_train"] >= 1
    assert "overlap the training seeds" in _error(capsys, ["eval", "detector", "--seed", "0", "--n", "2"])


@pytest.mark.sim
def test_calibrate_ft_and_eval_approach_smallest_invocations(tmp_path, capsys):
    res = _run(capsys, ["calibrate", "ft", "--poses", "6", "--out", str(tmp_path / "cal")])
    from vfi.provenance import cell_id

    prov = json.loads((tmp_path / "cal" / "ft.json").read_text())["provenance"]
    assert prov["cell"] == cell_id(7) and prov["command"].startswith("vfi") and res["mass_kg"] > 0
    assert "hardware_seed" not in (tmp_path / "cal" / "ft.json").read_text()
    res = _run(capsys, ["eval", "approach", "--points", "4", "--incl-points", "0", "--acquisitions", "1",
                        "--out", str(tmp_path / "ap")])
    assert res["position"]["n"] == 4 and len(res["calibration"]) == 1
    assert "overlap the training seeds" in _error(capsys, ["eval", "approach", "--seed", "3", "--out", str(tmp_path / "b")])
    assert "--calib-dir" in _error(capsys, ["eval", "approach", "--calib-dir", str(tmp_path / "none_here"),
                                            "--out", str(tmp_path / "b")])


@pytest.mark.sim
def test_eval_pose_train_superres_and_wrist_calibration_smallest_invocations(tmp_path, capsys):
    res = _run(capsys, ["eval", "pose", "--sockets", "rj45", "--angles", "0", "--trials", "1", "--positions", "1",
                        "--out", str(tmp_path / "pose")])
    assert (tmp_path / "pose" / "records.jsonl").read_text().count("\n") == 2 and "markdown" in res
    res = _run(capsys, ["train", "superres", "--pairs", "1", "--test-pairs", "1", "--epochs", "1",
                        "--out", str(tmp_path / "sr.pt")])
    assert res["test_pairs"] == 1 and (tmp_path / "sr.pt").exists()
    cal = tmp_path / "cal"
    res = _run(capsys, ["calibrate", "intrinsics", "--views", "6", "--out", str(cal)])
    from vfi.provenance import cell_id

    assert res["views"] == 6 and json.loads((cal / "wrist_intrinsics.json").read_text())["provenance"]["cell"] == cell_id(7)
    res = _run(capsys, ["calibrate", "hand-eye", "--views", "6", "--out", str(cal)])
    assert json.loads((cal / "wrist.json").read_text())["provenance"]["command"].startswith("vfi calibrate hand-eye")


@pytest.mark.sim
def test_force_commands_smallest_invocation(tmp_path, capsys):
    """collect (train and held-out seeds) -> train -> eval, and a trial of
    each force policy, on a couple of presses and one episode."""
    tr, te = tmp_path / "tr.jsonl", tmp_path / "te.jsonl"
    res = _run(capsys, ["collect", "force", "--episodes", "2", "--presses", "4", "--seed", "0", "--out", str(tr)])
    assert res["samples"] == 8 and res["vision_label_err_mm_rms"] is not None
    _run(capsys, ["collect", "force", "--episodes", "1", "--presses", "3", "--seed", "1000", "--out", str(te)])
    assert "training seeds only" in _error(capsys, ["train", "force", "--data", str(te), "--out", str(tmp_path / "x.pt")])
    ck = tmp_path / "f.pt"
    res = _run(capsys, ["train", "force", "--data", str(tr), "--out", str(ck), "--val-frac", "0.5"])
    assert ck.exists() and set(res["val_vs_truth"]) == {"network", "linear", "knn"}
    # A policy reads this file: it names its collection's cell, never the seed of the cell's errors.
    import torch

    from vfi.provenance import cell_id

    meta = torch.load(ck, weights_only=True)["meta"]
    assert "hardware_seed" not in json.dumps(meta) and meta["collection"]["cell"]["cell_id"] == cell_id(7)
    res = _run(capsys, ["eval", "force", "--checkpoint", str(ck), "--data", str(te), "--train-data", str(tr),
                        "--out", str(tmp_path / "ev")])
    assert res["split"] == "development" and res["inference_ms_per_correction"] > 0
    assert "training seeds" in _error(capsys, ["eval", "force", "--checkpoint", str(ck), "--data", str(tr),
                                               "--out", str(tmp_path / "ev2")])
