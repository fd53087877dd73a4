"""The socket's yaw from the two fixed cameras, against the coarse pose.

Beyond "An integrated vision-force system for peg-in-hole assembly
operations" (the two-camera paper), which measures the offset only. Each
camera sees the opening's rims running away from it across the face; the
approach measurement (`vfi.perception.approach_measure.measure_view`) finds
them row by row against the drawing at the coarse socket pose
(`ViewMeasurement.rim_slopes`: the residuals' slope du/dv). A socket turned
about its axis by psi against that pose turns those rims in the image by
about atan(tan(psi) / sin t) (t the camera's depression: 2-3 deg per deg),
where the plug's tip edge across the view turns by only sin t (0.3-0.4 deg
per deg, too little to read here; docs/notebook.md). So per rim

    psi = (atan(s_drawn + m) - atan(s_drawn)) / (d atan(s_drawn) / d psi)

with the drawing's sensitivity taken numerically, the rims and the cameras
combined by their variances (each slope's standard error), over the
acquisitions of a look. Handed on with its standard error; the plug's own
yaw in the fingers is not seen (the insertion's yaw compliance takes it up).

Contract: pure functions of the measurements and the drawing; no image, no
simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.connectors import ConnectorSpec
from vfi.geometry import make_pose, rot_z
from vfi.perception.approach_model import MonoCamera, opening_outline

SENS_STEP_DEG = 0.5
"""Half-step of the numerical sensitivity (deg)."""
MIN_SENSITIVITY = 0.5
"""Rims whose image angle turns less than this per degree of yaw are not read."""
NEWTON_STEPS = 2
"""Newton steps solving each rim's angle for the yaw (one is within 3 %
at 3 deg)."""
SIGMA_FLOOR_DEG = 0.1
"""Smallest standard error of one rim's image angle (deg): the fit's
scatter does not see the drawing's and the rendering's systematic part."""
YAW_SIGMA_FLOOR_DEG = 0.1
"""Smallest standard error of a look's yaw (deg): the rims' errors are
not independent. Without it, 67-70 % of the capture test's readings lay
within two sigmas of the truth (development seeds 162000-162099; errors
p50 0.04-0.06 deg, p95 0.11-0.20 deg)."""


@dataclass(frozen=True)
class YawMeasurement:
    """The socket's yaw against the coarse pose, from one look."""

    yaw_deg: float | None
    """Turn of the true socket about its axis against the coarse pose (deg);
    None where no rim could be read."""
    sigma_deg: float | None
    """Its standard error (deg)."""
    rims: int
    """Rims (over cameras and acquisitions) that were read."""
    failure: str | None = None


def rim_sensitivity(cam: MonoCamera, X_Ws: np.ndarray, spec: ConnectorSpec) -> np.ndarray:
    """Per rim (image left, right): the change of its drawn image angle,
    atan(du/dv) in degrees, per degree of socket yaw, and its drawn slope
    du/dv; (2, 2)."""
    def slopes(X):
        o = opening_outline(cam, X, spec)
        out = []
        for side in (-1, 1):
            lo, hi = o.seg[o.side == side][0]
            out.append((hi[0] - lo[0]) / (hi[1] - lo[1]))
        return np.array(out)
    h = np.radians(SENS_STEP_DEG)
    sp, sm = slopes(X_Ws @ make_pose(rot_z(h))), slopes(X_Ws @ make_pose(rot_z(-h)))
    sens = (np.degrees(np.arctan(sp)) - np.degrees(np.arctan(sm))) / (2 * SENS_STEP_DEG)
    return np.column_stack([sens, slopes(X_Ws)])


def socket_yaw(views: list[list], cams: list[MonoCamera], X_Ws: np.ndarray, spec: ConnectorSpec) -> YawMeasurement:
    """The socket's yaw against ``X_Ws`` from a look's measurements
    (``views[k][i]``: acquisition k, camera i, each a `ViewMeasurement`
    with ``rim_slopes``): each rim's measured image angle solved for the yaw
    at which the drawing shows it (Newton steps on `rim_sensitivity`), all
    of them combined by inverse variance. Never raises."""
    readings = []  # (camera, rim, measured angle, its sigma)
    at_coarse = [rim_sensitivity(cam, X_Ws, spec) for cam in cams]
    for i, lin in enumerate(at_coarse):
        s_d = lin[:, 1]
        for acq in views:
            for r, (m, se, _) in enumerate(acq[i].rim_slopes):
                if np.isfinite(m):
                    readings.append((i, r, np.degrees(np.arctan(s_d[r] + m)),
                                     np.hypot(np.degrees(se / (1 + s_d[r] ** 2)), SIGMA_FLOOR_DEG)))
    if not readings:
        return YawMeasurement(None, None, 0, "no rim read for yaw")
    psi = np.zeros(len(readings))
    k = np.zeros(len(readings))
    for step in range(NEWTON_STEPS):
        for j, (i, r, a, _) in enumerate(readings):
            # Every reading starts at the coarse pose: its drawing serves the first step.
            lin = at_coarse[i] if step == 0 else rim_sensitivity(cams[i], X_Ws @ make_pose(rot_z(np.radians(psi[j]))), spec)
            sens, slope = lin[r]
            k[j] = sens
            if abs(sens) >= MIN_SENSITIVITY:
                psi[j] += (a - np.degrees(np.arctan(slope))) / sens
    keep = np.abs(k) >= MIN_SENSITIVITY
    if not keep.any():
        return YawMeasurement(None, None, 0, "no rim turns with yaw in these views")
    sig = np.array([rd[3] for rd in readings])[keep] / np.abs(k[keep])
    w = 1 / sig**2
    # Acquisitions of one still scene share their edges' errors: the
    # standard error is the single acquisition's, not divided by their count.
    n_acq = max(len(views), 1)
    return YawMeasurement(float(np.sum(w * psi[keep]) / w.sum()),
                          float(np.hypot(np.sqrt(n_acq / w.sum()), YAW_SIGMA_FLOOR_DEG)), int(keep.sum()))
