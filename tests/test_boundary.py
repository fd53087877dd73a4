"""The privilege boundary, enforced: what observation-only code imports and
names, and everything a policy can reach by attribute from its context."""

import ast
import dataclasses
import pathlib

import numpy as np
import pytest

from vfi.observation import CameraFrame, Observation

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESTRICTED = ["policies", "vfi/perception", "vfi/control", "vfi/force", "calibration"]
"""Code that sees observations and calibration files only."""
SIM_PACKAGES = ("tasks", "mani_skill", "sapien", "gymnasium")
TRUTH_NAMES = {
    "_env", "unwrapped", "scene", "layout", "target_socket_pose", "socket_poses", "housing_poses", "cavities", "seating",
    "seated", "plug_pose",
    "ft_true", "ft_payload_truth", "true_camera_pose", "true_intrinsics", "true_intrinsics_opencv", "true_X_HC",
    "true_board_pose", "true_mono_G", "X_HP_true", "_X_W_panel", "segmentation", "hw", "hardware_seed",
    "camera_mount_err", "camera_mount_rot_err_deg", "intrinsics_err", "grasp_error", "panel_offset", "_LINKS",
    "__globals__", "__closure__", "cell_contents", "f_back", "gi_frame",
}
"""Members through which the simulator's truth is reachable (and the ways
around Python's attribute access: frames, closures, module globals)."""


def _imports(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_observation_only_code_imports_no_simulator_and_names_no_truth():
    for d in RESTRICTED:
        for path in (ROOT / d).rglob("*.py"):
            for mod in _imports(path):
                assert mod.split(".")[0] not in SIM_PACKAGES + ("gc", "inspect", "ctypes"), (path, mod)
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Attribute):
                    assert node.attr not in TRUTH_NAMES, (path, node.attr)
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                    assert node.func.id not in ("vars", "globals", "locals"), (path, node.func.id)
                    consts = [a.value for a in node.args if isinstance(a, ast.Constant)]
                    assert not (node.func.id in ("getattr", "hasattr") and set(consts) & TRUTH_NAMES), (path, consts)


def test_tasks_import_no_policy_and_only_eval_imports_both():
    for path in (ROOT / "tasks").rglob("*.py"):
        assert not any(m.split(".")[0] == "policies" for m in _imports(path)), path
    for path in (ROOT / "vfi").rglob("*.py"):
        mods = {m.split(".")[0] for m in _imports(path)}
        if {"tasks", "policies"} <= mods:
            assert path.parent.name == "eval", path


FILE_READERS = {"open", "load_json", "load_wrist_calibration", "load_calibration", "loadtxt", "read_text", "read_bytes"}
"""Calls that read a file by name (``json.load`` and a loader's ``.load`` are checked apart)."""


def test_policies_read_no_calibration_file():
    """The runner reads and checks the calibration once; a policy gets it as
    ``ctx.calibration``: nothing in ``policies/`` opens a file, parses JSON
    or imports the calibration loaders (``calibration``, ``vfi.calib_io``)."""
    for path in (ROOT / "policies").rglob("*.py"):
        for mod in _imports(path):
            assert mod.split(".")[0] not in ("json", "calibration", "pathlib") and mod != "vfi.calib_io", (path, mod)
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            assert name not in FILE_READERS, (path, node.lineno, name)
            # A loader's classmethod (StereoCalibration.load, Intrinsics.load) or json.load(s).
            if isinstance(f, ast.Attribute) and f.attr in ("load", "loads") and isinstance(f.value, ast.Name):
                assert not f.value.id[:1].isupper() and f.value.id != "json", (path, node.lineno, f.value.id)


def _is_sim_object(obj) -> bool:
    mod = type(obj).__module__ or ""
    return mod.split(".")[0] in ("sapien", "mani_skill", "gymnasium", "torch") or mod.startswith("tasks.")


def _members(obj):
    if isinstance(obj, dict):
        return [(f"[{k!r}]", v) for k, v in obj.items()]
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [(f"[{i}]", v) for i, v in enumerate(obj)]
    out = []
    if hasattr(obj, "__dict__"):
        out += list(vars(obj).items())
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if name != "__weakref__" and hasattr(obj, name):
                out.append((name, getattr(obj, name)))
    return out


def reachable_violations(root, depth: int = 6) -> list[str]:
    """Paths from ``root`` to a simulator object or a truth-named member,
    following instance attributes, slots and containers up to ``depth``."""
    bad, seen = [], set()

    def walk(obj, path, d):
        if isinstance(obj, (str, bytes, int, float, bool, type(None), np.ndarray, np.generic)) or id(obj) in seen:
            return
        seen.add(id(obj))
        if _is_sim_object(obj) and path != "ctx.arm":
            bad.append(f"{path}: {type(obj).__module__}.{type(obj).__name__}")
            return
        if d == 0:
            return
        for name, v in _members(obj):
            if isinstance(name, str) and name in TRUTH_NAMES:
                bad.append(f"{path}.{name}")
            walk(v, f"{path}.{name}" if not name.startswith("[") else path + name, d - 1)

    walk(root, "ctx", depth)
    return bad


def test_the_walk_finds_a_simulator_object_and_a_truth_name():
    import sapien

    @dataclasses.dataclass
    class Leaky:
        arm: object
        spec: object

    class FakeArm:
        def __init__(self):
            self.ctrl = {"scene": [sapien.Pose()]}
            self.hardware_seed = 7

    bad = reachable_violations(Leaky(FakeArm(), None))
    assert any("sapien" in b for b in bad) and any(b.endswith("hardware_seed") for b in bad), bad


@pytest.mark.sim
def test_nothing_reachable_from_an_episode_context_is_simulator_or_truth():
    """The runner's real context for a vision policy: the narrow arm, the
    nominal cell, the board drawing, the calibration the runner read."""
    from policies import make_policy
    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.config import CellConfig
    from vfi.eval.trial import episode_context
    from vfi.paths import SHIPPED_CALIBRATION, STEREO_FILE, WRIST_FILE

    env = make_env("hdmi")
    env.reset(seed=1000)
    arm = CellArm(env)
    cal = CellCalibration.read(SHIPPED_CALIBRATION, (WRIST_FILE, STEREO_FILE), CellConfig().hardware())
    ctx = episode_context(env, arm, make_policy("vision-approach"), cal)
    assert reachable_violations(ctx) == []
    assert not hasattr(ctx.cell, "hardware_seed") and not hasattr(arm, "ctrl") and not hasattr(arm, "_env")
    assert ctx.oracle_X_Ws is None
    assert arm.tool_pose().shape == (4, 4) and arm.step(arm.tool_pose()).shape[1] == 6 and arm.t == arm.dt
    env.close()


def test_observation_carries_sensor_data_only():
    assert {f.name for f in dataclasses.fields(Observation)} == {"t", "q", "dq", "ft", "cameras"}
    assert {f.name for f in dataclasses.fields(CameraFrame)} == {"image", "K", "depth", "origin"}


# ---------------------------------------------------------------- the policy as a client of the cell

@pytest.fixture(scope="module")
def hdmi_env(cell_env):
    return cell_env("hdmi")


def _served(env, policy: str, seed: int = 1000) -> dict:
    """One episode of ``policy`` in the policy host, as the runner serves it; its outcome's extra."""
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.eval.cell import policy_host
    from vfi.eval.trial import episode_start

    env.reset(seed=seed)
    arm = CellArm(env)
    done, _ = policy_host().run(policy, {}, arm, lambda truth: episode_start(env, arm, 0, CellCalibration.nominal(), 40.0, truth))
    return done.extra


def _in_process(env, policy, seed: int = 1000) -> dict:
    """The same policy run the old way, in the cell's process (``run_episode``
    held ``env`` in its frame like this function does)."""
    from tasks.interface import CellArm
    from vfi.eval.trial import episode_context

    env.reset(seed=seed)
    arm = CellArm(env)
    return policy.run(episode_context(env, arm, policy, None)).extra


def _truths(env) -> list[np.ndarray]:
    """The poses a policy must never hold: every true socket pose and the plug's, and their positions."""
    poses = [env.target_socket_pose, *env.socket_poses(), env.plug_pose()]
    return poses + [X[:3, 3] for X in poses]


def _holds_truth(found: list, truths: list[np.ndarray]) -> bool:
    return any(np.shape(a) == T.shape and np.allclose(a, T, rtol=0, atol=1e-12) for a in found for T in truths)


@pytest.mark.sim
def test_a_spy_policy_finds_no_simulator_object_module_or_true_pose(hdmi_env):
    """Loaded by import path, the spy walks its frames, gc.get_objects() (and
    what those objects hold) and sys.modules in the policy's process."""
    found = _served(hdmi_env, "policy_spy:SpyPolicy")
    assert found["modules"] == [] and found["frame_hits"] == [] and found["gc_hits"] == []
    assert found["n_objects"] > 1000 and len(found["poses"]) > 10
    assert not _holds_truth(found["poses"], _truths(hdmi_env))


@pytest.mark.sim
def test_the_spy_can_find_what_it_looks_for(hdmi_env):
    """Not vacuous: the spy told the true pose (uses_truth) finds it, and the
    spy run in the cell's process (the old boundary) finds the simulator."""
    from policy_spy import SpyPolicy

    told = _served(hdmi_env, "policy_spy:SpyOraclePolicy")
    assert _holds_truth(told["poses"], [hdmi_env.target_socket_pose]) and told["modules"] == []
    old = _in_process(hdmi_env, SpyPolicy())
    assert "sapien" in old["modules"] and "tasks.interface" in old["modules"]
    assert any(h.startswith("tasks.") for h in old["gc_hits"]) and any(h.endswith(":env") for h in old["frame_hits"])


@pytest.mark.sim
def test_the_old_bypasses_no_longer_reach_the_env(hdmi_env):
    """The caller's frame, the private table of tasks.interface and a gc walk:
    each read the true target pose in the cell's process; none reaches it
    from the policy's."""
    from policy_spy import BypassPolicy

    old = _in_process(hdmi_env, BypassPolicy())
    true = hdmi_env.target_socket_pose
    assert all(old[k] is not None and np.allclose(old[k], true) for k in ("frame", "table", "gc")), old
    assert _served(hdmi_env, "policy_spy:BypassPolicy") == dict(frame=None, table=None, gc=None)


@pytest.mark.sim
def test_the_documented_user_policy_runs_by_import_path(tmp_path, monkeypatch):
    """docs/policies.md's policy, as a user would save it, in a campaign beside
    `blind`: it runs in the policy host, its records are scored like any
    policy's, and it inserts at the same drawing pose as `blind` does."""
    import re

    from vfi.eval.campaign import Campaign, run_campaign
    from vfi.results import read_records

    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "policies.md").read_text(), re.S).group(1)
    (tmp_path / "my_policy.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    c = Campaign(policies=["blind", "my_policy:NominalPolicy"], sockets=["hdmi"], episodes=1, seed=1000,
                 calib_dir="none", out=str(tmp_path / "out"))
    res = run_campaign(c, progress=False)
    mine, blind = (read_records(f)[0] for f in sorted(res["files"], key=lambda f: "blind" in f))
    assert mine["config"]["policy"] == "my_policy:NominalPolicy" and mine["uses_truth"] is False
    assert mine["eps_pos_mm"] == blind["eps_pos_mm"] > 0 and mine["eps_ori_deg"] == blind["eps_ori_deg"]
    assert mine["failure"] in (None, "not_seated", "force_limit") and mine["t_insert_s"] > 1.0
