"""Policies that look for what a policy must never reach, loaded by import
path (``policy_spy:SpyPolicy``) as a user's would be. They report what they
found in their outcome's ``extra``; tests/test_boundary.py judges it."""

from __future__ import annotations

import gc
import sys
from dataclasses import dataclass

import numpy as np

from policies.base import EpisodeContext, PolicyOutcome
from vfi.errors import InputError

SIM_PACKAGES = ("mani_skill", "sapien", "gymnasium", "tasks")


def _is_sim(obj) -> bool:
    mod = getattr(type(obj), "__module__", None)
    return isinstance(mod, str) and mod.split(".")[0] in SIM_PACKAGES


def _frames():
    f = sys._getframe(1)
    while f is not None:
        yield f
        f = f.f_back


class SpyPolicy:
    """Walks its frames, every object the collector tracks and what those
    hold, and ``sys.modules``: any simulator or task object or module, and
    every pose-like array (4x4, or a 3-vector), for the test to hold
    against the truth. Steps the arm and takes a frame first, so that the
    replies of every kind have been received."""

    name = "spy"
    uses_truth = False

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        arm = ctx.arm
        arm.step(arm.tool_pose())
        arm.observe(("wrist",))
        modules = sorted(m for m in sys.modules if m.split(".")[0] in SIM_PACKAGES)
        frame_hits = sorted({f"{f.f_code.co_name}:{k}" for f in _frames() for k, v in f.f_locals.items()
                             if _is_sim(v) or k in ("env", "_LINKS")})
        objects = gc.get_objects()
        gc_hits = sorted({f"{type(o).__module__}.{type(o).__qualname__}" for o in objects if _is_sim(o)})
        arrays = [r for o in objects for r in gc.get_referents(o) if isinstance(r, np.ndarray)]
        arrays += [v for f in _frames() for v in f.f_locals.values() if isinstance(v, np.ndarray)]
        poses = {id(a): a for a in arrays if a.dtype.kind == "f" and a.shape in ((4, 4), (3,))}
        return PolicyOutcome(None, extra=dict(modules=modules, frame_hits=frame_hits, gc_hits=gc_hits,
                                              poses=[a.tolist() for a in poses.values()], n_objects=len(objects)))


class SpyOraclePolicy(SpyPolicy):
    """The same spy told the truth: what it finds shows the spy can find it."""

    name = "spy-oracle"
    uses_truth = True


class BypassPolicy:
    """The three ways around the old in-process boundary, tried as a
    reviewer did: the caller's frame (``run_episode`` held ``env``), the
    private table of ``tasks.interface`` by a computed name, and a walk of
    ``gc.get_objects()``. Each reports the target socket pose it read, or None."""

    name = "bypass"
    uses_truth = False

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        truth = "target_" + "socket_pose"
        found = dict(frame=None, table=None, gc=None)
        for f in _frames():
            env = f.f_locals.get("env")
            if env is not None and hasattr(env, truth):
                found["frame"] = np.asarray(getattr(env, truth)).tolist()
                break
        mod = sys.modules.get("tasks." + "interface")
        table = getattr(mod, "_" + "LINKS", None) if mod is not None else None
        for link in (table or {}).values():
            found["table"] = np.asarray(getattr(link.env, truth)).tolist()
        for o in gc.get_objects():
            if _is_sim(o) and hasattr(type(o), truth):
                found["gc"] = np.asarray(getattr(o, truth)).tolist()
                break
        return PolicyOutcome(None, extra=found)


class RaisingPolicy:
    """Steps once, then raises: the runner must end the run with this traceback."""

    name = "raising"

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        ctx.arm.step(ctx.arm.tool_pose())
        raise ValueError("boom in the policy")


class EchoPolicy:
    """Drives every command once and reports what came back, and whether the
    object is fresh (a counter on the instance)."""

    name = "echo"
    uses_truth = False

    def __init__(self):
        self.runs = 0

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        self.runs += 1
        arm = ctx.arm
        X = arm.tool_pose()
        X[0, 3] += 0.001
        ft = arm.step(X, gripper=0.003)
        many = arm.step_many([X, X * 2])
        arm.set_stiffness([1.0, 2, 3, 4, 5, 6])
        obs = arm.observe(("wrist",))
        return PolicyOutcome(arm.tool_pose(), attempts=self.runs, extra=dict(
            ft=ft.tolist(), many=[f.shape[0] for f in many], t=arm.t, q=arm.joint_positions().tolist(), R_WF=arm.tool_R_WF().tolist(),
            image=list(obs.cameras["wrist"].image.shape), cell_x=ctx.cell.panel_xyz[0], spec=ctx.spec.name,
            oracle=ctx.oracle_X_Ws is None, calib_files=ctx.calibration.files,
            stereo_zero=ctx.calibration.stereo.zero("hdmi").offset_px.tolist()))


class InsertPolicy:
    """A compliant insertion from 10 mm above the identity pose, re-seats
    allowed, and how many steps it took (``t``)."""

    name = "insert"

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        from vfi.control.motion import ForceWatch, insert_compliant

        watch = ForceWatch(np.zeros(6), ctx.force_limit)
        r = insert_compliant(ctx.arm, np.eye(4), 0.01, 0.009, 0.01, watch, max_repress=2)
        return PolicyOutcome(ctx.arm.tool_pose(), attempts=r.attempts, peak_force_n=watch.peak, failure=r.reason,
                             extra=dict(t=r.t))


class BadDeclarations:
    """Declares a calibration file no loader checks: refused when loaded."""

    calib_files = ("ft.json",)

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        return PolicyOutcome(None)


@dataclass(frozen=True)
class GainOptions:
    gain: int = 1
    """A number the policy reports."""
    label: str | None = "a"
    """A text the policy reports, or none."""

    def __post_init__(self):
        if not 0 < self.gain <= 10:
            raise InputError(f"--policy-option gain={self.gain}: must be an integer in [1, 10]")


class OptionsPolicy:
    """Reports the options it was made with."""

    name = "options"
    Options = GainOptions

    def __init__(self, gain: int = 1, label: str | None = "a"):
        self.gain, self.label = gain, label

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        return PolicyOutcome(None, failure="reported", extra=dict(gain=self.gain, label=self.label))


class MutableOptions:
    """Declares options that are not a frozen dataclass: refused when loaded."""

    @dataclass
    class Options:
        gain: int = 1

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        return PolicyOutcome(None)
