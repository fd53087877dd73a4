"""``--models DIR``: a user's model files stand in for the shipped ones of the same name."""

import os
import subprocess
import sys

from vfi.paths import CHECKPOINT_DIR, DETECTOR_CHECKPOINT, MODELS_ENV, ROOT, model_file


def test_a_file_in_the_models_directory_stands_in_for_the_shipped_one(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "force_mini.pt").write_bytes(b"x")
    (mine / "detector.pt").write_bytes(b"x")
    monkeypatch.setenv(MODELS_ENV, os.pathsep.join([str(tmp_path / "empty"), str(mine)]))
    assert model_file(DETECTOR_CHECKPOINT) == str(mine / "detector.pt")
    assert model_file(os.path.join(CHECKPOINT_DIR, "force_mini.pt")) == str(mine / "force_mini.pt")
    # Not in the directory: the shipped file; not a shipped path: itself.
    assert model_file(os.path.join(CHECKPOINT_DIR, "espcn_x4.pt")) == os.path.join(CHECKPOINT_DIR, "espcn_x4.pt")
    assert model_file(str(tmp_path / "detector.pt")) == str(tmp_path / "detector.pt")
    monkeypatch.delenv(MODELS_ENV)
    assert model_file(DETECTOR_CHECKPOINT) == DETECTOR_CHECKPOINT


def test_a_missing_models_directory_is_a_cli_error(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop(MODELS_ENV, None)
    out = tmp_path / "t.jsonl"
    r = subprocess.run([sys.executable, "-m", "vfi.cli", "trial", "--models", str(tmp_path / "absent"), "--out", str(out)],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == f"vfi: error: --models {tmp_path / 'absent'}: no such directory (give a directory of model files)"
    assert not out.exists()
