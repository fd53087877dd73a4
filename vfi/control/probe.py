"""The force stage's probing press: one compliant press of the plug toward the
socket, which either seats it or stalls on the socket and reads the wrench.

The two-camera paper hands the insertion, once plug and socket touch, to the
wrist F/T sensor: the wrench of a stalled press is what its network turns into
the correction. The press is the insertion itself (a seat ends it), so a plug
that needs no correction costs no extra motion. A stall is declared when the
commanded depth runs ``stall_gap`` ahead of the encoder-measured one: the
impedance then pushes with about ``K_z * stall_gap`` (the set force); the
wrench is averaged over a short dwell at that press, Kalman-filtered
(``vfi.sensors.make_ft_filter``), tared against the reading in free space and
expressed in the estimated socket's axes.

The probe designs (``PROBE_DESIGNS``) follow a straight press that stalled
with more presses at the same offset: tilted-edge presses (``press_probe``
with a tilt), or press-and-slides (``slide_probe``), which slide the lightly
pressed plug along the face and log the encoder-measured tool position and
the wrench along the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.control.motion import PRESS_STIFFNESS, Arm, ForceWatch, guarded, move_linear, pose_gap, step_through, tare
from vfi.errors import InputError
from vfi.geometry import make_pose, rot_x, rot_y, rot_z
from vfi.sensors import FT_RANGE, filter_step, make_ft_filter

PROBE_HOVER_DZ = 0.003
"""Height of the plug tip above the face between presses (m)."""
PROBE_SPEED = 0.01
"""Press speed along the socket axis (m/s)."""
STALL_GAP = 0.003
"""Measured-minus-commanded height that declares a stall (m): with the
insertion stiffness along z (800 N/m, ~0.9 N/mm measured through the grasp)
the press then pushes with about 2.7 N, enough for a yaw-jammed plug's moment
about the socket axis to stand well above the sensor noise."""
SET_FORCE_N = STALL_GAP * 900.0
"""The press force at a stall (N): the stall gap times the ~0.9 N/mm measured
through the grasp; the force network's features carry it."""
HOVER_TOL = (0.3e-3, np.radians(0.3))
"""How close to its hover (m, rad) a press may start from when the move there
did not reach its own tolerance: between presses the arm keeps the press's
soft stiffness (``PRESS_STIFFNESS``), and with the kinematic model slightly off (joint zero
offsets) its gravity compensation is off by a few hundredths of a newton,
~0.1 mm at 400 N/m; the press itself runs at that stiffness anyway."""
DWELL_STEPS = 6
"""Control steps the press is held before the wrench is read (the last half averaged)."""


@dataclass
class ProbeReading:
    """What one press tells: the features of the force stage's network."""

    wrench_s: np.ndarray
    """Tared, filtered wrench at the stall (or at the back stop) in the
    estimated socket's axes, [F (N); M (N m) about the sensor origin]."""
    depth: float
    """How far the plug tip went below the socket face (m, kinematics)."""
    went_in: bool
    """The press reached the insertion depth (the plug went in)."""
    failure: str | None
    """``force_limit``, ``ft_saturated`` or ``ft_implausible`` (no correction
    may be drawn from the reading), or None."""
    peak_force: float
    t: float
    """Duration of the press (simulated s), hover to hover."""
    tare: np.ndarray
    """The free-space reading the wrench was tared against (raw, sensor frame)."""
    t_contact: float = 0.0
    """The arm's clock (``arm.t``, simulated s) when the press stalled or went in."""
    z_hold: float = 0.0
    """Commanded tip height (m, estimated socket frame) the press held at."""

    def features(self, set_force: float = 0.0) -> np.ndarray:
        """The network's input: wrench (6), depth (mm), set force (N)."""
        return np.r_[self.wrench_s, self.depth * 1e3, set_force]


def probe_pose(X_Ws: np.ndarray, dx: float, dy: float, yaw: float, z: float,
               tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Tool target at lateral (dx, dy), yaw about the socket axis and height z,
    all in the estimated socket frame; ``tilt`` turns the plug about the
    socket's x then y axis through its tip centre (rad)."""
    R = rot_z(yaw)
    if tilt[0] or tilt[1]:
        R = rot_x(tilt[0]) @ rot_y(tilt[1]) @ R
    return X_Ws @ make_pose(R, np.array([dx, dy, z]))


def ft_check(readings: np.ndarray) -> str | None:
    """Why raw readings cannot be trusted (non-finite or at the sensor's range), or None."""
    r = np.atleast_2d(readings)
    if not np.all(np.isfinite(r)):
        return "ft_implausible"
    if np.any(np.abs(r) >= 0.999 * FT_RANGE):
        return "ft_saturated"
    return None


def _settled_near(arm: Arm, X: np.ndarray) -> bool:
    d, a = pose_gap(arm.tool_pose(), X)
    return d < HOVER_TOL[0] and a < HOVER_TOL[1]


def press_probe(arm: Arm, X_Ws: np.ndarray, dx: float, dy: float, yaw: float, depth: float, force_limit: float,
                hover_dz: float = PROBE_HOVER_DZ, stall_gap: float = STALL_GAP, speed: float = PROBE_SPEED,
                dwell_steps: int = DWELL_STEPS, overshoot: float = 0.002, retreat: bool = True,
                tilt: tuple[float, float] = (0.0, 0.0), hover_tol: tuple[float, float] | None = None) -> ProbeReading:
    """Hover at (dx, dy, yaw) above the estimated socket ``X_Ws``, tare, press
    along -z compliantly until the plug stalls or reaches ``depth``, hold,
    read the wrench; back to the hover if ``retreat`` (a seated plug stays).
    ``hover_tol`` (m, rad) loosens the hover moves' settling tolerance."""
    t0 = arm.t
    X_hover = probe_pose(X_Ws, dx, dy, yaw, hover_dz, tilt)
    watch = ForceWatch(np.zeros(6), force_limit)
    tol = {} if hover_tol is None else dict(pos_tol=hover_tol[0], ang_tol=hover_tol[1])
    r = move_linear(arm, X_hover, speed=0.05, watch=watch, **tol)
    if not r.ok and not (r.reason == "not_converged" and _settled_near(arm, X_hover)):
        return ProbeReading(np.zeros(6), 0.0, False, r.reason, watch.peak, arm.t - t0, np.zeros(6))
    watch = ForceWatch(tare(arm), force_limit)
    X_sW = np.linalg.inv(X_Ws)
    arm.set_stiffness(PRESS_STIFFNESS, X_Ws[:3, :3])
    z_end, step = -depth - overshoot, speed * arm.dt
    zs, z = [], hover_dz
    for _ in range(int(np.ceil((hover_dz - z_end) / step)) + 1):
        z = max(z - step, z_end)
        zs.append(z)
    # Until the bound, the seat or the stall, without a round trip per period.
    run = guarded(arm, [probe_pose(X_Ws, dx, dy, yaw, v, tilt) for v in zs],
                  watch.guard(X_kW=X_sW, below=-depth + 5e-4, lag_ref=np.array(zs), lag_gap=stall_gap))
    watch.update_all(run.ft)
    z = zs[len(run.ft) - 1]
    failure = "force_limit" if run.stop == "force_limit" else None
    seated = run.stop == "below"
    t_contact = arm.t
    if failure is None:
        rds = [np.atleast_2d(r) for r in step_through(arm, [probe_pose(X_Ws, dx, dy, yaw, z, tilt)] * dwell_steps)]
        watch.update_all(rds)
        raw = np.vstack(rds)
        failure = ft_check(raw)
    depth_reached = -float((X_sW @ arm.tool_pose())[2, 3])
    if failure is None:
        kf = make_ft_filter(arm.dt * dwell_steps / len(raw))
        filt = np.array([filter_step(kf, w) for w in raw])
        w_F = filt[len(filt) // 2:].mean(axis=0) - watch.tare
        R_sF = X_Ws[:3, :3].T @ arm.tool_R_WF()
        wrench_s = np.r_[R_sF @ w_F[:3], R_sF @ w_F[3:]]
    else:
        wrench_s = np.zeros(6)
    if retreat and not seated:
        move_linear(arm, X_hover, speed=0.02, **tol)
    return ProbeReading(wrench_s, depth_reached, seated, failure, watch.peak, arm.t - t0, watch.tare, t_contact, z)


TILT = np.radians(5.0)
"""Tilt of a tilted-edge press (rad): its low edge lies 0.6 mm (HDMI's long
side) below the tip centre, so a press whose low edge hangs over the opening
rests on the far rim at a height that falls by tan(5 deg) ~ 0.09 mm per mm
of lateral offset, against ~0.003 mm of encoder noise (docs/force.md)."""
TILTED_DEPTH = 1.5e-3
"""How deep a tilted press may go (m) before it stops: its low edge has
entered the opening; going further would wedge a tilted plug in it."""
TILTED_HOVER_DZ = 1.5e-3
"""Hover of a tilted press above the face (m): its low edge starts 0.9 mm
above it (HDMI), the face having been found by the straight press."""

FREE_SPACE_STIFFNESS = (2000.0, 2000.0, 2000.0, 60.0, 60.0, 60.0)
"""The controller's free-space stiffness (``tasks.controller``'s default), for
the moves between tilted presses."""

SLIDES = ("x+", "x-", "y+", "y-")
"""The slides a design may name: along the estimated socket's x or y axis,
toward + or - (``slide_probe``)."""

PROBE_DESIGNS: dict[str, tuple] = {
    "straight": (),
    "tilted": ((TILT, 0.0), (-TILT, 0.0), (0.0, TILT), (0.0, -TILT)),
    "corner": ((TILT, TILT), (TILT, -TILT), (-TILT, TILT), (-TILT, -TILT)),
    "slide": SLIDES,
    "slide+": ("x+", "y+"),
}
"""The probes: a straight press, then presses at the same offset and yaw.
A tilted step (tilt about the socket x, then y axis, rad) presses with one
edge (``tilted``: the four sides) or one corner (``corner``: the four
corners) leading; a slide step (``SLIDES``) presses lightly and slides the
plug along one socket axis through the offset (``slide``: each axis both
ways; ``slide+``: each axis once, toward +). ``all`` (collection only) makes
every tilted press of both tilted designs so that they are compared on the
same presses; ``slide`` serves ``slide+`` the same way."""
PROBE_DESIGNS["all"] = PROBE_DESIGNS["tilted"] + PROBE_DESIGNS["corner"]
N_STRAIGHT = 8
"""Features of the straight press (``ProbeReading.features``)."""
N_TILTED = 7
"""Features of a tilted press: wrench (6) and the depth its tip reached (mm)."""
SLIDE_SAMPLES = 8
"""Points of a slide's path its features are resampled to (every 0.36 mm of
the commanded sweep)."""
SLIDE_CHANNELS = 4
"""Per point of a slide: the measured position along the slide, the tip
height, the force along the slide, the moment about the axis across it."""
N_SLIDE = SLIDE_CHANNELS * SLIDE_SAMPLES + 4
"""Features of a slide: its resampled path, then whether it passed the rim,
where along the slide the force against it peaked, that peak, and the depth
of the press that started it."""


def _step_features(step) -> int:
    return N_SLIDE if isinstance(step, str) else N_TILTED


def check_design(design: str) -> str:
    """``design`` if it names a probe design, else the option's clear error."""
    if design not in PROBE_DESIGNS:
        raise InputError(f"--probe {design!r}: expected one of {', '.join(PROBE_DESIGNS)}")
    return design


def n_features(design: str) -> int:
    """Length of a design's feature vector."""
    return N_STRAIGHT + sum(_step_features(t) for t in PROBE_DESIGNS[design])


def feature_columns(source: str, design: str) -> np.ndarray:
    """Columns of ``design``'s features within a vector collected with
    ``source`` (a design whose presses include ``design``'s)."""
    src = PROBE_DESIGNS[source]
    missing = [t for t in PROBE_DESIGNS[design] if t not in src]
    if missing:
        raise ValueError(f"probe {design!r} needs presses that probe {source!r} did not make")
    starts = np.cumsum([N_STRAIGHT] + [_step_features(t) for t in src])
    cols = list(range(N_STRAIGHT))
    for t in PROBE_DESIGNS[design]:
        i = starts[src.index(t)]
        cols += list(range(i, i + _step_features(t)))
    return np.array(cols)


@dataclass
class ProbeSet:
    """What a probe tells: its straight press and the design's steps after it."""

    straight: ProbeReading
    steps: list
    """``ProbeReading`` of each tilted press, ``SlideReading`` of each slide,
    in the design's order (fewer where one failed)."""

    @property
    def failure(self) -> str | None:
        return next((r.failure for r in [self.straight, *self.steps] if r.failure is not None), None)

    @property
    def peak_force(self) -> float:
        return max(r.peak_force for r in [self.straight, *self.steps])

    def features(self) -> np.ndarray:
        """The design's network input: the straight press's features, then
        each tilted press's wrench and depth (mm) and each slide's
        ``slide_features``, in the design's order."""
        return np.concatenate([self.straight.features(SET_FORCE_N)]
                              + [slide_features(r) if isinstance(r, SlideReading) else np.r_[r.wrench_s, r.depth * 1e3]
                                 for r in self.steps])


def run_probe(arm: Arm, X_Ws: np.ndarray, dx: float, dy: float, yaw: float, depth: float, force_limit: float,
              design: str = "straight", first: ProbeReading | None = None) -> ProbeSet:
    """The straight press at (dx, dy, yaw) (or ``first``, one already made
    there); if it stalled with a reading that can be trusted, the design's
    steps at the same offset and yaw, each from its own hover, then back to
    the straight press's hover. A straight press that went in stays in."""
    check_design(design)
    first = first or press_probe(arm, X_Ws, dx, dy, yaw, depth, force_limit)
    out = ProbeSet(first, [])
    if first.went_in or first.failure is not None:
        return out
    for step in PROBE_DESIGNS[design]:
        # Stiff in free space for the move to the hover (it settles in half the
        # time); the press itself sets the insertion stiffness. The steps'
        # hovers settle to HOVER_TOL only: what they read is the encoder
        # height and the wrench at the stall or along the slide, not the start.
        arm.set_stiffness(FREE_SPACE_STIFFNESS)
        if isinstance(step, str):
            rd = slide_probe(arm, X_Ws, dx, dy, yaw, "xy".index(step[0]), step[1] == "+", force_limit)
        else:
            rd = press_probe(arm, X_Ws, dx, dy, yaw, TILTED_DEPTH, force_limit, hover_dz=TILTED_HOVER_DZ, tilt=step,
                             hover_tol=HOVER_TOL)
        out.steps.append(rd)
        if rd.failure is not None:
            return out
    if out.steps:
        X_hover = probe_pose(X_Ws, dx, dy, yaw, PROBE_HOVER_DZ)
        r = move_linear(arm, X_hover, speed=0.05, pos_tol=HOVER_TOL[0], ang_tol=HOVER_TOL[1])
        if not r.ok and not (r.reason == "not_converged" and _settled_near(arm, X_hover)):
            out.steps[-1].failure = r.reason
    return out


SLIDE_SWEEP = 2.5e-3
"""Length of a slide (m), centred on the probe's offset: from any start in
+-1.25 mm of a rim the slide crosses it."""
SLIDE_SPEED = 5e-3
"""Slide speed along the face (m/s): 0.1 mm per control step."""
SLIDE_DROP = 0.15e-3
"""Fall of the tip below the slide's contact height that declares the rim
passed (m): half HDMI's 0.3 mm chamfer, 50 times the encoder scatter."""
SLIDE_MAX_LAG = 0.5e-3
"""How far the measured tool may be from where the commanded slide could take
it (m): anywhere from not moved at all (the plug caught on a rim from the
start; HDMI's 1 mm off in one axis holds it there, 2.4 mm behind its
command at the 400 N/m lateral stiffness) to level with the command, give
or take this. Beyond it the encoders or the reading are not of a plug
sliding."""


@dataclass
class SlideReading:
    """What one press-and-slide tells, along its path."""

    axis: int
    """Socket axis slid along (0: x, 1: y)."""
    sign: float
    """Direction along it (+1 or -1)."""
    path: np.ndarray
    """(n, 10) per control step: commanded position along the slide from its
    start (m), the tool's measured x, y, z in the estimated socket frame
    relative to the probe's offset (m, kinematics), the tared, filtered
    wrench in the socket's axes (6)."""
    dropped: bool
    """The tip fell ``SLIDE_DROP`` below the contact height (it passed the
    rim into the chamfer), or the press that started the slide stopped that
    deep or went in (then it did not slide)."""
    failure: str | None
    peak_force: float
    t: float
    """Duration (simulated s), hover to hover."""
    depth: float = 0.0
    """Depth of the press that started the slide (m)."""


def slide_features(sr: SlideReading) -> np.ndarray:
    """A slide's features (``N_SLIDE``): at ``SLIDE_SAMPLES`` points of the
    commanded sweep, the measured position along the slide (mm, from the
    probe's offset), the tip height (mm), the force along the slide (N) and
    the moment about the axis across it (N m), position, force and moment
    signed along the slide's direction, each held at its last value
    past a stop; then whether it passed the rim, the measured position where
    the force against the slide peaked (a catch on the rim) and that force,
    and the start press's depth (mm). A slide that never slid (its start
    press entered the chamfer) reads its start everywhere."""
    s_k = np.linspace(0.0, SLIDE_SWEEP, SLIDE_SAMPLES)
    start = -0.5 * SLIDE_SWEEP
    P = sr.path
    if len(P) == 0:
        along = np.full(SLIDE_SAMPLES, start * 1e3)
        prof = np.r_[along, np.full(SLIDE_SAMPLES, -sr.depth * 1e3), np.zeros(2 * SLIDE_SAMPLES)]
        return np.r_[prof, float(sr.dropped), start * 1e3, 0.0, sr.depth * 1e3]
    a, c = sr.axis, 1 - sr.axis
    # Signed along the slide's direction, so that a slide toward - reads as
    # its mirror toward +: a catch on a rim holds the plug back, negative.
    along = P[:, 1 + a] * 1e3 * sr.sign
    f_along = P[:, 4 + a] * sr.sign
    m_across = P[:, 7 + c] * sr.sign
    prof = [np.interp(s_k, P[:, 0], v) for v in (along, P[:, 3] * 1e3, f_along, m_across)]
    i = int(np.argmin(f_along))
    return np.r_[np.concatenate(prof), float(sr.dropped), along[i], f_along[i], sr.depth * 1e3]


def slide_probe(arm: Arm, X_Ws: np.ndarray, dx: float, dy: float, yaw: float, axis: int, positive: bool,
                force_limit: float, sweep: float = SLIDE_SWEEP, speed: float = SLIDE_SPEED,
                drop: float = SLIDE_DROP) -> SlideReading:
    """Press-and-slide (docs/force.md, "Press-and-slide"): press at
    ``sweep / 2`` before (dx, dy) along the socket ``axis`` until the plug
    stalls on the face (the light press, ~2.7 N), then slide it ``sweep``
    along the axis (toward + if ``positive``) at the stalled press's
    commanded height, logging the encoder-measured tool position and the
    wrench at every control step; stop where the tip falls ``drop`` below
    its contact height (it passed the rim), then back to the hover. A slide
    whose reading is saturated fails ``ft_saturated``; one whose path is
    non-finite or runs where the command cannot take it (``SLIDE_MAX_LAG``)
    ``ft_implausible``."""
    t0 = arm.t
    sign = 1.0 if positive else -1.0
    e = np.zeros(2)
    e[axis] = sign
    start = np.array([dx, dy]) - 0.5 * sweep * e
    rd = press_probe(arm, X_Ws, start[0], start[1], yaw, TILTED_DEPTH, force_limit, retreat=False,
                     hover_tol=HOVER_TOL)
    out = SlideReading(axis, sign, np.zeros((0, 10)), False, rd.failure, rd.peak_force, 0.0, rd.depth)
    if rd.failure is None and (rd.went_in or rd.depth > drop):
        # The press at the slide's start entered the chamfer or the opening
        # (a yaw jam, or in): the rim lies there, and sliding a plug caught
        # in it would drag it along the wall.
        out.dropped = True
    elif rd.failure is None:
        X_sW = np.linalg.inv(X_Ws)
        watch = ForceWatch(rd.tare, force_limit)
        watch.peak = rd.peak_force
        R_sW = X_Ws[:3, :3].T
        kf, rows = None, []
        n = int(np.ceil(sweep / (speed * arm.dt)))
        ss = np.minimum(np.arange(1, n + 1) * speed * arm.dt, sweep)
        ps = [start + s * e for s in ss]
        # The slide as one guarded trajectory that logs the encoders after
        # every period: it stops on the bound, or where the tip drops past the rim.
        run = guarded(arm, [probe_pose(X_Ws, p[0], p[1], yaw, rd.z_hold) for p in ps],
                      watch.guard(X_kW=X_sW, below=-rd.depth - drop, record=True))
        raw = [np.atleast_2d(r) for r in run.ft]
        watch.update_all(raw)
        if run.stop == "force_limit":
            out.failure = "force_limit"
        for s, rds, X_WT, R_WF in list(zip(ss, raw, run.X_WTs, run.R_WFs))[:len(raw) - (run.stop == "force_limit")]:
            kf = kf or make_ft_filter(arm.dt / len(rds))
            w = np.array([filter_step(kf, r) for r in rds])[-1] - watch.tare
            R = R_sW @ R_WF
            x, y, z = (X_sW @ X_WT)[:3, 3]
            rows.append(np.r_[s, x - dx, y - dy, z, R @ w[:3], R @ w[3:]])
        out.dropped = run.stop == "below"
        out.path = np.array(rows).reshape(-1, 10)
        out.peak_force = watch.peak
        if out.failure is None and raw:
            out.failure = ft_check(np.vstack(raw))
        if out.failure is None and len(rows):
            lag = out.path[:, 0] - (out.path[:, 1 + axis] - start[axis] + (dx, dy)[axis]) * sign
            if (not np.all(np.isfinite(out.path)) or np.min(lag) < -SLIDE_MAX_LAG
                    or np.max(lag - out.path[:, 0]) > SLIDE_MAX_LAG):
                out.failure = "ft_implausible"
    X_hover = probe_pose(X_Ws, dx, dy, yaw, PROBE_HOVER_DZ)
    r = move_linear(arm, X_hover, speed=0.02, pos_tol=HOVER_TOL[0], ang_tol=HOVER_TOL[1])
    if out.failure is None and not r.ok and not (r.reason == "not_converged" and _settled_near(arm, X_hover)):
        out.failure = r.reason
    out.t = arm.t - t0
    return out
