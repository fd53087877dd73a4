"""The measured noise of every reading the force stage's belief fuses
(:mod:`vfi.belief`), per connector type, and the thresholds its decisions use.

Each figure was measured on development seeds by
``scripts/measure_noise.py`` from the truth-scored records of a campaign
(docs/belief.md has the command and the table): the wrist pose's error at
the first press of ``wrist-force`` (socket and grasp error together, what the
belief's prior is about), the approach's residual after its looks
(``vision-approach``), and the force networks' corrections against the
truth's residual at the press they followed (``vision-force``). A type with
no entry (a user's own, ``--connectors``) gets the broadest of the shipped
ones: a belief too broad costs probes, one too narrow costs seats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

P_SURE = 0.95
"""The belief's capture probability at which the plug is inserted rather
than probed: its 95 % region lies inside the capture range."""
P_TRY = 0.2
"""Where no look measured, the capture probability at the wrist pose at
which the first insertion goes there (where vision-only and
vision-approach insert) even though the belief is not sure: a stage that
tries first what they do seats what they seat, and a stalled insertion is
a reading like a press. On development seeds 152000-152029 USB-C's wrist
pose held 0.4-0.5 (its yaw prior is broad) and probing first lost 3 plugs
the plain insertion seated; with the rule, none. After an accepted look
the rule cost USB-A 1.3 s a mean episode and gained nothing there, so a
look's target is tried first only when the belief is sure of it."""
PRIOR_TAIL = 0.1
"""Share of the prior in its broad tail (``vfi.belief.TAIL_SCALE`` x the
wrist sigma): on development seeds 150000-150029 a few wrist poses per type
were 3 sigmas off, which a Gaussian prior would never let a look correct."""
SEAT_TOL = 5e-4
"""How far short of the insertion depth (m, kinematics) a plug still counts
as in: the probing press's own test (``vfi.control.probe.press_probe``)."""


@dataclass(frozen=True)
class NoiseModel:
    """One type's measured reading noise (sigmas: m, m, rad)."""

    wrist: tuple[float, float, float]
    """The wrist pose's error (with the grasp's) along dx, dy, yaw: the prior."""
    wrist_mean: tuple[float, float, float]
    """The offset's median over the measured episodes: the prior's centre (a
    hand-eye or grasp bias the wrist pose does not see)."""
    look_bias: tuple[float, float]
    """A look's median error (a taught zero slightly off), taken off every look."""
    look: tuple[float, float]
    """An approach look's error along dx, dy (the fixed cameras measure no yaw)."""
    look_outlier: float
    """Share of looks wrong by more than three of their sigmas without
    being implausible to the prior (a look that saw no error where there was one)."""
    net: tuple[float, float, float]
    """The straight-press network's correction error."""
    face_net: tuple[float, float, float]
    """The face probe's network's correction error."""
    net_outlier: float
    """Share of network corrections wrong by more than three sigmas."""
    capture: tuple[float, float]
    """Lateral error (m) the compliant insertion seats from: the largest
    residual at the approach's hand-over below which vision-approach seated
    every plug (not the spec's chamfer plus clearance: the impedance and the
    chamfer steer further on some types, and a tongue or latch inside the
    opening binds tighter on others)."""
    capture_yaw: float
    """Yaw error (rad) the insertion's compliance about the socket axis takes
    up: truth-placed plugs at the true position seat at it (docs/cell.md,
    "Yaw compliance")."""


_MM, _DEG = 1e-3, float(np.radians(1.0))

def _model(wrist, wrist_mean, look, look_bias, net, face_net, capture, capture_yaw, look_outlier,
           net_outlier) -> NoiseModel:
    """A model from record units (mm, deg)."""
    def si(v):
        return tuple(float(x) * (_MM if i < 2 else _DEG) for i, x in enumerate(v))

    return NoiseModel(wrist=si(wrist), wrist_mean=si(wrist_mean), look=si(look), look_bias=si(look_bias),
                      look_outlier=look_outlier, net=si(net), face_net=si(face_net), net_outlier=net_outlier,
                      capture=si(capture), capture_yaw=capture_yaw * _DEG)


NOISE: dict[str, NoiseModel] = {
    "usb-c": _model((0.13, 0.15, 1.71), (-0.01, 0.07, 0.78), (0.16, 0.15), (0.0, 0.0), (0.15, 0.16, 2.64),
                    (0.15, 0.16, 2.64), (0.245, 0.28), 1.5, look_outlier=0.2, net_outlier=0.05),
    "displayport": _model((0.32, 0.16, 0.53), (0.03, 0.12, 0.14), (0.16, 0.13), (-0.03, 0.0), (0.26, 0.10, 0.54),
                          (0.73, 0.51, 1.31), (0.4, 0.4), 2.5, look_outlier=0.14, net_outlier=0.1),
    "rj45": _model((0.10, 0.12, 0.31), (-0.02, 0.25, 0.10), (0.10, 0.15), (-0.09, -0.02), (0.17, 0.22, 0.25),
                   (0.55, 0.59, 0.43), (0.5, 0.5), 2.5, look_outlier=0.07, net_outlier=0.1),
    "hdmi": _model((0.15, 0.15, 0.35), (-0.04, 0.14, 0.09), (0.15, 0.10), (-0.05, -0.02), (0.11, 0.11, 0.90),
                   (0.43, 0.37, 1.16), (0.4, 0.4), 2.5, look_outlier=0.07, net_outlier=0.1),
    "usb-a": _model((0.33, 0.14, 0.41), (0.0, 0.14, 0.17), (0.11, 0.14), (-0.10, -0.11), (0.16, 0.17, 0.61),
                    (0.24, 0.43, 1.16), (0.2, 0.2), 2.5, look_outlier=0.2, net_outlier=0.125),
}
"""Measured on development seeds 150000-150029 (30 episodes per type of
``wrist-force``, ``vision-approach`` and ``vision-force``; centres and
biases are medians, core sigmas from the median absolute deviation, outlier
shares beyond three of them;
``python scripts/measure_noise.py DIR ...``, docs/belief.md). USB-C has no
look (its taught zero scatters past its capture range) nor face network:
its look is the broadest of the others, its face network its straight one.
The captures: the largest hand-over residual below which vision-approach
seated every plug of those episodes (USB-C: the spec's chamfer plus
clearance), and the largest yaw error at which vision-only seated."""


def noise_model(socket: str) -> NoiseModel:
    """The type's measured model, or for a type measured by nobody the
    broadest of the shipped ones, component by component."""
    if socket in NOISE:
        return NOISE[socket]
    ms = list(NOISE.values())

    def widest(attr):
        v = np.max([np.atleast_1d(getattr(m, attr)) for m in ms], axis=0)
        return tuple(float(x) for x in v) if v.size > 1 else float(v[0])

    return NoiseModel(**{f: widest(f) for f in NoiseModel.__dataclass_fields__})
