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
    nominal cell, the board drawing, the calibration directory."""
    from policies import make_policy
    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.eval.trial import episode_context

    env = make_env("hdmi")
    env.reset(seed=1000)
    arm = CellArm(env)
    ctx = episode_context(env, arm, make_policy("vision-approach"), "calibration/data")
    assert reachable_violations(ctx) == []
    assert not hasattr(ctx.cell, "hardware_seed") and not hasattr(arm, "ctrl") and not hasattr(arm, "_env")
    assert ctx.oracle_X_Ws is None
    assert arm.tool_pose().shape == (4, 4) and arm.step(arm.tool_pose()).shape[1] == 6 and arm.t == arm.dt
    env.close()


def test_observation_carries_sensor_data_only():
    assert {f.name for f in dataclasses.fields(Observation)} == {"t", "q", "dq", "ft", "cameras"}
    assert {f.name for f in dataclasses.fields(CameraFrame)} == {"image", "K", "depth"}
