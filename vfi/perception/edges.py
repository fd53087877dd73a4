"""The two-camera paper (section 4, Fig. 4): vertical-edge kernel, windowing, subpixel edge
points and robust least-squares line fits, weak-perspective offsets.

Everything here is a pure function of a monochrome image (uint8 or float) and
plain numbers; no simulator, no calibration truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

VERT_EDGE = np.array([[1.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, -1.0]], np.float32)
"""The 3x3 vertical-edge kernel of the two-camera paper, section 4."""


class EdgeError(ValueError):
    """No usable edge: blank/saturated/occluded window or too few points."""


@dataclass(frozen=True)
class Line:
    """u = a v + b in image coordinates (pixels), fitted to ``n`` points."""

    a: float
    b: float
    rms: float
    n: int

    def u_at(self, v: float) -> float:
        return self.a * v + self.b

    @property
    def angle_deg(self) -> float:
        """Angle from the image vertical (positive: u grows downward)."""
        return float(np.degrees(np.arctan(self.a)))


def edge_response(img: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
    """Convolution with the vertical-edge kernel inside ``window``
    (u0, v0, u1, v1), computed on the window only (the two-camera paper's windowing for
    speed). Positive where intensity falls from left to right."""
    u0, v0, u1, v1 = window
    h, w = img.shape[:2]
    if not (0 <= u0 < u1 <= w and 0 <= v0 < v1 <= h) or u1 - u0 < 5 or v1 - v0 < 3:
        raise EdgeError(f"window {window} is empty or outside the {w}x{h} image")
    roi = img[v0:v1, u0:u1].astype(np.float32)
    # filter2D correlates; the kernel is applied as written (left minus right).
    return cv2.filter2D(roi, cv2.CV_32F, VERT_EDGE, borderType=cv2.BORDER_REPLICATE)


def edge_points(resp: np.ndarray, window: tuple[int, int, int, int], polarity: int,
                min_response: float) -> np.ndarray:
    """One subpixel edge point per row: the strongest response of the given
    polarity (+1: bright-to-dark left to right, -1: dark-to-bright), refined
    by a parabola through the peak and its neighbours (across the gradient).
    Returns (N, 2) points (u, v) in full-image pixels."""
    u0, v0 = window[0], window[1]
    r = polarity * resp
    cols = np.argmax(r[:, 1:-1], axis=1) + 1
    rows = np.arange(r.shape[0])
    peak = r[rows, cols]
    keep = peak >= min_response
    left, right = r[rows, cols - 1], r[rows, cols + 1]
    den = left - 2 * peak + right
    safe = np.abs(den) > 1e-9
    delta = np.zeros_like(den)
    delta[safe] = 0.5 * (left[safe] - right[safe]) / den[safe]
    u = u0 + cols + np.clip(delta, -0.5, 0.5)
    v = v0 + rows.astype(float)
    return np.column_stack([u[keep], v[keep]])


def _lsq_line(v: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """Least-squares u = a v + b in closed form (np.polyfit's lstsq costs ~10x)."""
    vm, um = v.mean(), u.mean()
    dv = v - vm
    a = float(dv @ (u - um) / max(dv @ dv, 1e-12))
    return a, float(um - a * vm)


def fit_line(points: np.ndarray, min_points: int = 8, inlier_px: float = 0.6, iters: int = 4) -> Line:
    """Least-squares line u = a v + b, robust to outliers by iterative
    trimming (refit on the points within ``inlier_px`` of the previous fit,
    starting from a median-anchored fit): the 1/sqrt(N) benefit of the two-camera paper's
    interpolation without letting a stray edge pull the line. Numpy only: a
    whole edge (kernel, points, fit) takes ~1 ms here, ~8 ms with sklearn RANSAC."""
    pts = np.asarray(points, float)
    if len(pts) < min_points:
        raise EdgeError(f"too few edge points ({len(pts)} < {min_points})")
    v, u = pts[:, 1], pts[:, 0]
    # Start: slope from the two halves' medians, intercept through the median.
    mid = np.median(v)
    lo, hi = v <= mid, v > mid
    a = (np.median(u[hi]) - np.median(u[lo])) / max(np.median(v[hi]) - np.median(v[lo]), 1e-9) if hi.any() else 0.0
    b = float(np.median(u - a * v))
    inl = np.ones(len(u), bool)
    for _ in range(iters):
        inl = np.abs(u - (a * v + b)) <= max(inlier_px, 1e-6)
        if inl.sum() < min_points:
            raise EdgeError(f"too few edge inliers ({int(inl.sum())} < {min_points})")
        a, b = _lsq_line(v[inl], u[inl])
    res = u[inl] - (a * v[inl] + b)
    return Line(float(a), float(b), float(np.sqrt(np.mean(res**2))), int(inl.sum()))


def fit_edge(img: np.ndarray, window: tuple[int, int, int, int], polarity: int, min_response: float = 60.0) -> Line:
    """Kernel, points and line fit for one reference edge in one window."""
    resp = edge_response(img, window)
    return fit_line(edge_points(resp, window, polarity, min_response))


def check_frame(img: np.ndarray, window: tuple[int, int, int, int], min_std: float = 4.0) -> None:
    """Refuse blank, saturated or featureless windows before fitting."""
    u0, v0, u1, v1 = window
    roi = img[v0:v1, u0:u1]
    if roi.size == 0:
        raise EdgeError(f"window {window} is empty")
    if (roi >= 250).mean() > 0.5:
        raise EdgeError("window is saturated")
    if roi.std() < min_std:
        raise EdgeError("window is blank (no contrast)")


def pair_centre(left: Line, right: Line, v: float) -> float:
    """Image u of the centre line between two edges at row v."""
    return 0.5 * (left.u_at(v) + right.u_at(v))


def fit_linear_factor(dx_px: np.ndarray, dx_m: np.ndarray) -> tuple[float, float, float]:
    """The two-camera paper, 'vision system calibration': the conversion parameter that
    best interpolates (pixels -> metres). Returns (factor m/px, offset m,
    accuracy = max distance of samples from the fitted line, m)."""
    dx_px, dx_m = np.asarray(dx_px, float), np.asarray(dx_m, float)
    if len(dx_px) < 3 or np.ptp(dx_px) <= 0:
        raise ValueError("need at least 3 distinct displacements to fit a calibration factor")
    k, c = np.polyfit(dx_px, dx_m, 1)
    return float(k), float(c), float(np.max(np.abs(dx_m - (k * dx_px + c))))
