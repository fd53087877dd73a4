"""The two-camera paper's approach phase as a step any policy can call, and the
``vision-approach`` policy (Zhang et al. coarse pose + the two-camera paper correction, no
force), so the step's contribution is measured on the same episodes."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from policies import steps
from policies.base import EpisodeContext, Policy, PolicyOutcome
from policies.vision import CHECKPOINTS, WRIST_FILE
from vfi.cameras import active_set
from vfi.control.motion import move_linear, pre_insertion_pose
from vfi.errors import InputError
from vfi.paths import APPROACH_DZ, STEREO_FILE
from vfi.perception.approach_measure import ApproachEstimate, TaughtZero, approach_estimate, find_opening
from vfi.perception.approach_model import MonoCamera, fixed_views, nominal_mono_cameras


def nominal_cameras(ctx: EpisodeContext) -> list[MonoCamera]:
    """The fixed cameras as drawn (poses) with their data-sheet lenses; the
    cell's set must be the one this process reads (``--cameras``)."""
    if ctx.cell.cameras and ctx.cell.cameras != active_set().identity:
        raise ValueError(f"the cell's fixed cameras are {ctx.cell.cameras!r}, this process's data sheets "
                         f"{active_set().identity!r} (--cameras)")
    return nominal_mono_cameras(ctx.cell.panel_xyz)


def fixed_cameras(ctx: EpisodeContext) -> tuple[list[MonoCamera], np.ndarray | None, TaughtZero | None]:
    """The cameras (the drawing's, moved by the taught image shifts), G and,
    for the socket type when it was taught, its zero, from the calibration
    the runner read (``stereo.json``); without it (``--calib-dir none``) the
    drawing's cameras and G and no zero (the ablation)."""
    cal = ctx.calibration.stereo
    if cal is None:
        return nominal_cameras(ctx), None, None
    return cal.cameras(nominal_cameras(ctx)), cal.G, cal.zero(ctx.spec.name)


@dataclass
class ApproachResult:
    X_Ws_corrected: np.ndarray
    """The insertion target after the corrections (the coarse pose moved to
    the mean of the socket positions the looks measured)."""
    X_WT_final: np.ndarray | None = None
    """Tool pose at the last look: where the step hands over to the insertion."""
    estimates: list[ApproachEstimate] = field(default_factory=list)
    failure: str | None = None
    wall_s: float = 0.0
    """Wall-clock of the image processing (not the rendering or the motion)."""
    opening_searched: bool = False
    """Whether the first look found the opening only by searching around the
    coarse pose (`find_opening`)."""

    @property
    def measured(self) -> bool:
        """Whether any look measured E: only then is ``X_Ws_corrected`` a
        measurement (a first look that failed leaves the coarse pose)."""
        return any(e.E_W is not None for e in self.estimates)


def corrected_target(target: np.ndarray, X_hover: np.ndarray, X_WT: np.ndarray, E_W: np.ndarray) -> np.ndarray:
    """The socket pose to hover above next (the two-camera paper, section 2: move by -E).

    ``E_W`` is the plug's error where the images saw it, at the tool pose the
    kinematics measured (``X_WT``); move_linear stops within its 50 um
    tolerance of the commanded hover ``X_hover`` (above ``target``), so the
    correction starts from ``X_WT``: from ``X_hover`` it would keep that lag.
    """
    out = np.array(target, float, copy=True)
    out[:2, 3] += (X_WT[:3, 3] - X_hover[:3, 3])[:2] - np.asarray(E_W, float)
    return out


def approach_step(ctx: EpisodeContext, X_Ws: np.ndarray, cams: list[MonoCamera], G: np.ndarray | None,
                  zero: TaughtZero | None = None, acquisitions: int = 3, max_iters: int = 3,
                  hover_dz: float = APPROACH_DZ) -> ApproachResult:
    """Hover above the coarse socket pose, measure E with both cameras, and
    correct while |E| exceeds the chamfer (the two-camera paper, section 2), at most
    ``max_iters`` times, each time to the mean of the socket positions the
    looks so far measured; the last correction is checked by one more look.
    A first look that finds no opening where the coarse pose puts it looks
    for it around there (`find_opening`) and measures against what it
    found. A failed look (no edge) ends the step with its reason: with no correction
    if it was the first, else at the mean of the looks that measured (the
    plug already hovers there; a later look that sees no edge measures
    nothing against them)."""
    arm, spec = ctx.arm, ctx.spec
    target, X_look = X_Ws.copy(), X_Ws
    res = ApproachResult(target)
    seen = []
    for it in range(max_iters + 1):
        X_hover = pre_insertion_pose(target, hover_dz)
        r = move_linear(arm, X_hover, speed=0.05)
        if not r.ok:
            res.failure = f"approach: {r.reason}"
            break
        X_WT = arm.tool_pose()
        # The tool stands still: every acquisition reads the same window.
        views = [fixed_views(arm.observe(("mono1", "mono2")).cameras, cams) for _ in range(acquisitions)]
        shots, cams_w = [v[0] for v in views], views[0][1]
        # The opening is looked for where the coarse pose puts it; the plug where the robot holds it.
        est = approach_estimate(shots, cams_w, X_WT, X_look, spec, G, zero)
        if it == 0 and (est.failure is not None or _one_rim_only(est)):
            # No edge, or one rim only, where the coarse pose puts the
            # opening (a wrist camera knocked since its calibration: at a
            # fine pixel a window 2 mm off the rim still finds an edge inside
            # the opening, a bevel, and measures against it): look for it
            # around there, on the same images; later looks draw it where it
            # was found. A search that finds it nowhere better keeps the look.
            t0 = time.perf_counter()
            X_found = find_opening(shots[0], cams_w, X_WT, X_Ws, spec)
            res.wall_s += time.perf_counter() - t0
            if X_found is not None and not np.allclose(X_found, X_Ws):
                found = approach_estimate(shots, cams_w, X_WT, X_found, spec, G, zero)
                if found.failure is None or est.failure is not None:
                    X_look, est = X_found, found
                    res.opening_searched = True
        res.estimates.append(est)
        res.wall_s += est.time_s
        res.X_WT_final = X_WT
        if est.failure is not None:
            res.failure = f"approach: {est.failure}"
            break
        # The two-camera paper's rule: inside the chamfer the insertion takes over.
        if not est.correct or it == max_iters:
            break
        # Every look measures the same socket: the next hover is over the mean
        # of the looks' socket positions, not the last one's alone (a camera-2
        # edge pair that flips with the plug's position made HDMI's successive
        # corrections alternate by +-0.45 mm).
        seen.append(corrected_target(target, X_hover, X_WT, est.E_W)[:2, 3])
        target = target.copy()
        target[:2, 3] = np.mean(seen, axis=0)
    res.X_Ws_corrected = target
    return res


def _one_rim_only(est: ApproachEstimate) -> bool:
    """Whether some camera found one rim of the opening only, in every
    acquisition of the look."""
    if est.failure is not None or not est.views:
        return False
    # views: acquisition by acquisition, both cameras each.
    rims = np.array([v.rim_shifts_px for v in est.views], float).reshape(-1, 2, 2)
    return bool(np.isnan(rims).any(axis=2).all(axis=0).any())


@dataclass(frozen=True)
class ApproachOptions:
    """``vision-approach``'s options (``--policy-option KEY=VALUE``)."""

    acquisitions: int = 3
    """Image acquisitions averaged per look (1 to 10; the two-camera paper's
    position test takes 3)."""
    max_iters: int = 3
    """Looks at most, each correcting the hover by what the last measured
    (1 to 10)."""
    fixed_yaw: bool = True
    """Turn the target by the fixed cameras' yaw reading, fused with the
    wrist pose's (`policies.steps.fused_yaw`); false: the two-camera paper's
    offset only."""

    def __post_init__(self):
        for key in ("acquisitions", "max_iters"):
            v = getattr(self, key)
            if not 1 <= v <= 10:
                raise InputError(f"--policy-option {key}={v}: must be an integer in [1, 10]")


class VisionApproachPolicy(Policy):
    """Zhang et al.'s coarse pose (wrist RGB-D), then the two-camera paper's approach
    correction from the two fixed cameras, then the same compliant insertion;
    no force correction."""

    name = "vision-approach"
    uses_truth = False
    calib_files = (WRIST_FILE, STEREO_FILE)
    checkpoints = CHECKPOINTS
    needs_approach_cameras = True
    Options = ApproachOptions

    def __init__(self, options: ApproachOptions | None = None):
        from policies.vision import VisionOnlyPolicy

        self.options = options or ApproachOptions()
        self.coarse = VisionOnlyPolicy()

    @classmethod
    def from_options(cls, options: ApproachOptions) -> VisionApproachPolicy:
        return cls(options)

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self.coarse)
        if est.X_Ws is None:
            return steps.stopped(est)
        est = steps.approach(ctx, est, self.options.acquisitions, self.options.max_iters, self.options.fixed_yaw)
        return steps.finish(steps.insert(ctx, est), est)
