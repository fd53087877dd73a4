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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.control.motion import INSERT_STIFFNESS, Arm, ForceWatch, move_linear, pose_gap, tare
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
did not reach its own tolerance: between presses the arm keeps the soft
insertion stiffness, and with the kinematic model slightly off (joint zero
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
    arm.set_stiffness(INSERT_STIFFNESS, X_Ws[:3, :3])
    z_end, step = -depth - overshoot, speed * arm.dt
    z, seated, failure = hover_dz, False, None
    raw = []
    for _ in range(int(np.ceil((hover_dz - z_end) / step)) + 1):
        z = max(z - step, z_end)
        readings = arm.step(probe_pose(X_Ws, dx, dy, yaw, z, tilt))
        if watch.update(readings) > force_limit:
            failure = "force_limit"
            break
        z_meas = (X_sW @ arm.tool_pose())[2, 3]
        if z_meas < -depth + 5e-4:
            seated = True
            break
        if z_meas - z > stall_gap:
            break
    t_contact = arm.t
    if failure is None:
        for _ in range(dwell_steps):
            rd = np.atleast_2d(arm.step(probe_pose(X_Ws, dx, dy, yaw, z, tilt)))
            watch.update(rd)
            raw.append(rd)
        raw = np.vstack(raw)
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
    return ProbeReading(wrench_s, depth_reached, seated, failure, watch.peak, arm.t - t0, watch.tare, t_contact)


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

PROBE_DESIGNS: dict[str, tuple[tuple[float, float], ...]] = {
    "straight": (),
    "tilted": ((TILT, 0.0), (-TILT, 0.0), (0.0, TILT), (0.0, -TILT)),
    "corner": ((TILT, TILT), (TILT, -TILT), (-TILT, TILT), (-TILT, -TILT)),
}
"""The probes: a straight press, then tilted-edge presses at the same offset
and yaw, each tilted (about the socket x, then y axis) so that one edge
(``tilted``: the four sides) or one corner (``corner``: the four corners)
leads. ``all`` (collection only) makes every press of every design so that
the designs are compared on the same presses."""
PROBE_DESIGNS["all"] = PROBE_DESIGNS["tilted"] + PROBE_DESIGNS["corner"]
N_STRAIGHT = 8
"""Features of the straight press (``ProbeReading.features``)."""
N_TILTED = 7
"""Features of a tilted press: wrench (6) and the depth its tip reached (mm)."""


def check_design(design: str) -> str:
    """``design`` if it names a probe design, else the option's clear error."""
    if design not in PROBE_DESIGNS:
        raise InputError(f"--probe {design!r}: expected one of {', '.join(PROBE_DESIGNS)}")
    return design


def n_features(design: str) -> int:
    """Length of a design's feature vector."""
    return N_STRAIGHT + N_TILTED * len(PROBE_DESIGNS[design])


def feature_columns(source: str, design: str) -> np.ndarray:
    """Columns of ``design``'s features within a vector collected with
    ``source`` (a design whose presses include ``design``'s)."""
    src = PROBE_DESIGNS[source]
    missing = [t for t in PROBE_DESIGNS[design] if t not in src]
    if missing:
        raise ValueError(f"probe {design!r} needs presses that probe {source!r} did not make")
    cols = list(range(N_STRAIGHT))
    for t in PROBE_DESIGNS[design]:
        i = N_STRAIGHT + N_TILTED * src.index(t)
        cols += list(range(i, i + N_TILTED))
    return np.array(cols)


@dataclass
class ProbeSet:
    """What a probe tells: its straight press and its tilted presses."""

    straight: ProbeReading
    tilted: list[ProbeReading]

    @property
    def failure(self) -> str | None:
        return next((r.failure for r in [self.straight, *self.tilted] if r.failure is not None), None)

    @property
    def peak_force(self) -> float:
        return max(r.peak_force for r in [self.straight, *self.tilted])

    def features(self) -> np.ndarray:
        """The design's network input: the straight press's features, then
        each tilted press's wrench and depth (mm), in the design's order."""
        return np.concatenate([self.straight.features(SET_FORCE_N)]
                              + [np.r_[r.wrench_s, r.depth * 1e3] for r in self.tilted])


def run_probe(arm: Arm, X_Ws: np.ndarray, dx: float, dy: float, yaw: float, depth: float, force_limit: float,
              design: str = "straight", first: ProbeReading | None = None) -> ProbeSet:
    """The straight press at (dx, dy, yaw) (or ``first``, one already made
    there); if it stalled with a reading that can be trusted, the design's
    tilted presses at the same offset and yaw, each from its own hover, then
    back to the straight press's hover. A straight press that went in stays in."""
    check_design(design)
    first = first or press_probe(arm, X_Ws, dx, dy, yaw, depth, force_limit)
    out = ProbeSet(first, [])
    if first.went_in or first.failure is not None:
        return out
    for tilt in PROBE_DESIGNS[design]:
        # Stiff in free space for the move to the hover (it settles in half the
        # time); the press itself sets the insertion stiffness. The tilted
        # presses' hovers settle to HOVER_TOL only: what they read is the
        # encoder height and the wrench at the stall, not the start.
        arm.set_stiffness(FREE_SPACE_STIFFNESS)
        rd = press_probe(arm, X_Ws, dx, dy, yaw, TILTED_DEPTH, force_limit, hover_dz=TILTED_HOVER_DZ, tilt=tilt,
                         hover_tol=HOVER_TOL)
        out.tilted.append(rd)
        if rd.failure is not None:
            return out
    if out.tilted:
        X_hover = probe_pose(X_Ws, dx, dy, yaw, PROBE_HOVER_DZ)
        r = move_linear(arm, X_hover, speed=0.05, pos_tol=HOVER_TOL[0], ang_tol=HOVER_TOL[1])
        if not r.ok and not (r.reason == "not_converged" and _settled_near(arm, X_hover)):
            out.tilted[-1].failure = r.reason
    return out
