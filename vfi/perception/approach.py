"""Seed 002's approach phase on the cell's two fixed monochrome cameras.

Per camera (section 4, Fig. 4): windows predicted from the drawing (the plug's
CAD outline at the robot's tool pose, the opening's outline at the coarse
socket pose), the 3x3 vertical-edge kernel, subpixel edge points, robust
least-squares lines. The offset Delta X_i (pixels) is the plug's line shift
minus the opening's line shift, each measured against where the drawing puts
it, so perspective and the plugs' asymmetric outlines (the RJ45 latch) cancel.
A calibration G (pixels per metre of horizontal displacement, one row per
camera) turns the two offsets into the error E in the panel plane: the vector
sum of the two components (section 3), without assuming exactly perpendicular
cameras. Everything here is pure: images, nominal geometry, calibration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from vfi.connectors import MM, Box2, ConnectorSpec
from vfi.geometry import make_pose, transform_points
from vfi.perception.edges import EdgeError, Line, check_frame, edge_points, edge_response, fit_line

PLUG_VISIBLE_MM = (9.0, 4.0)
"""Length of the plug above its tip each camera sees below the fingers (mm)."""
PLUG_MARGIN_PX = 7
"""Half-width of a plug edge window across the edge: the grasp error the step
must catch (up to 1.5 mm, ~5 px at 0.31 mm/px) plus the robot's."""
OPENING_MARGIN_PX = 5
"""Half-width of an opening edge window: the coarse (wrist) pose error. Wider
windows reach the dark interior's own edges inside narrow openings."""
ROW_GAP_PX = 3
"""Rows kept clear between the plug and the opening's windows."""
MIN_RESPONSE = 40.0
"""Smallest kernel response (grey levels x 3) that counts as an edge point."""
MIN_SILHOUETTE_RESPONSE = 24.0
"""The same for the plug's outermost (silhouette) edge: a side face turned
away from the lamp is only ~10 grey levels off the panel behind it; the
kernel's noise is ~6 (sqrt(6) x the pixel noise)."""


@dataclass(frozen=True)
class MonoCamera:
    """Nominal (or calibrated) pinhole model of one fixed camera."""

    K: np.ndarray
    X_WC: np.ndarray
    """Camera pose in the world, OpenCV axes."""

    def project(self, p_W: np.ndarray) -> np.ndarray:
        p_C = transform_points(np.linalg.inv(self.X_WC), np.atleast_2d(p_W))
        uv = p_C @ self.K.T
        return uv[:, :2] / uv[:, 2:3]


@dataclass(frozen=True)
class ModelEdge:
    """A reference edge predicted from the drawing: image line + its rows."""

    line: Line
    v0: float
    v1: float
    polarity: int


@dataclass
class ViewMeasurement:
    """One camera's result (pixels)."""

    dx_px: float
    """Plug shift minus opening shift across the image (seed 002, Delta X_i)."""
    plug_angle_deg: float
    """Measured minus predicted angle of the plug's edges in the image."""
    n_points: int
    rms_px: float
    time_s: float
    plug_shift_px: float = 0.0
    """The plug's lines against the drawing (tip on the socket axis)."""
    opening_shift_px: float = 0.0
    """The opening's lines against the drawing (coarse socket pose)."""
    edges_used: tuple[str, ...] = ()


@dataclass
class ApproachEstimate:
    """The approach step's answer for one acquisition (or their mean)."""

    E_W: np.ndarray | None
    """Plug tip minus socket centre in the world horizontal plane (m, (2,))."""
    inclination_W: np.ndarray | None
    """Plug axis tilt about world x and y (rad, (2,))."""
    correct: bool
    """Seed 002 section 2: correct only if |E| exceeds the chamfer sum."""
    confidence: float
    """1 - (edge-fit scatter propagated to |E|) / capture range, clipped to [0, 1]."""
    failure: str | None = None
    views: list[ViewMeasurement] = field(default_factory=list)
    time_s: float = 0.0


def _rect_corners(b: Box2) -> np.ndarray:
    c, s = np.cos(np.radians(b.angle)), np.sin(np.radians(b.angle))
    hw, hh = b.w / 2, b.h / 2
    pts = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    return (pts @ np.array([[c, s], [-s, c]]) + [b.cx, b.cy]) * MM


def _line_through(uv0: np.ndarray, uv1: np.ndarray) -> Line:
    a = (uv1[0] - uv0[0]) / (uv1[1] - uv0[1]) if abs(uv1[1] - uv0[1]) > 1e-9 else 0.0
    return Line(float(a), float(uv0[0] - a * uv0[1]), 0.0, 0)


def plug_model_edges(cam: MonoCamera, X_WT: np.ndarray, spec: ConnectorSpec, visible_mm: float) -> tuple[ModelEdge, ModelEdge]:
    """Left and right silhouette edges of the plug's lower body (tip frame T =
    plug frame P, z back along the plug) as the drawing puts them."""
    segs = []
    for b in spec.plug:
        z0 = b.z0 * MM
        z1 = visible_mm * MM if b.z1 is None else min(b.z1, visible_mm) * MM
        if z1 <= z0:
            continue
        for xy in _rect_corners(b):
            bot, top = cam.project(transform_points(X_WT, np.array([[*xy, z0], [*xy, z1]])))
            segs.append((bot, top))
    # The silhouette: the vertical edges furthest left and right at the tip
    # row; of the edges that coincide in the image (near and far corners of a
    # box side), the lowest, which the hand above cannot hide.
    v_ref = np.mean([s[0][1] for s in segs])
    u_at = np.array([_line_through(*s).u_at(v_ref) for s in segs])
    out = []
    for extreme, pol in ((u_at.min(), -1), (u_at.max(), +1)):
        cand = [s for s, u in zip(segs, u_at) if abs(u - extreme) < 0.5]
        bot, top = max(cand, key=lambda s: s[0][1])
        out.append(ModelEdge(_line_through(bot, top), float(top[1]), float(bot[1]), pol))
    return out[0], out[1]


def opening_model_edges(cam: MonoCamera, X_Ws: np.ndarray, spec: ConnectorSpec) -> tuple[ModelEdge, ModelEdge]:
    """The two sides of the opening's main body that look most vertical in
    this camera (the sides running along its viewing direction)."""
    c = _rect_corners(spec.opening[0])
    uv = cam.project(transform_points(X_Ws, np.column_stack([c, np.zeros(4)])))
    sides = [(uv[i], uv[(i + 1) % 4]) for i in range(4)]
    verticality = [abs(s[1][1] - s[0][1]) / (np.linalg.norm(s[1] - s[0]) + 1e-12) for s in sides]
    i = int(np.argmax(verticality))
    pair = [sides[i], sides[(i + 2) % 4]]
    mid = np.mean(uv[:, 1])
    pair.sort(key=lambda s: _line_through(*s).u_at(mid))
    # Either polarity: the inside is dark, or bright where the lamp lights its far wall.
    return tuple(ModelEdge(_line_through(a, b), float(min(a[1], b[1])), float(max(a[1], b[1])), pol)
                 for (a, b), pol in zip(pair, (+1, -1)))


def _window(edge: ModelEdge, v0: float, v1: float, shape, margin: int) -> tuple[int, int, int, int]:
    h, w = shape[:2]
    us = [edge.line.u_at(v0), edge.line.u_at(v1)]
    u0 = int(np.floor(min(us))) - margin - 1
    u1 = int(np.ceil(max(us))) + margin + 2
    return max(u0, 0), max(int(np.ceil(v0)), 0), min(u1, w), min(int(np.floor(v1)) + 1, h)


def _outer_points(r: np.ndarray, window: tuple[int, int, int, int], side: int) -> np.ndarray:
    """Per row, the outermost response peak above MIN_SILHOUETTE_RESPONSE (side -1: the
    leftmost, +1: the rightmost), parabola-refined: a silhouette edge, not the
    stronger boundary between two lit faces of the plug just inside it."""
    inner = r[:, 1:-1]
    peak = (inner >= r[:, :-2]) & (inner > r[:, 2:]) & (inner >= MIN_SILHOUETTE_RESPONSE)
    pts = []
    for row in np.flatnonzero(peak.any(axis=1)):
        c = np.flatnonzero(peak[row])
        col = (c[0] if side < 0 else c[-1]) + 1
        left, mid, right = r[row, col - 1], r[row, col], r[row, col + 1]
        den = left - 2 * mid + right
        delta = 0.5 * (left - right) / den if abs(den) > 1e-9 else 0.0
        pts.append((window[0] + col + float(np.clip(delta, -0.5, 0.5)), window[1] + row))
    return np.array(pts).reshape(-1, 2)


def _measure_edge(img: np.ndarray, edge: ModelEdge, v0: float, v1: float, free_slope: bool, min_points: int,
                  outer: int, margin: int) -> Line:
    if v1 - v0 < min_points:
        raise EdgeError(f"edge window has {v1 - v0:.0f} rows, fewer than {min_points}")
    win = _window(edge, v0, v1, img.shape, margin)
    check_frame(img, win)
    resp = edge_response(img, win)
    # The model line, not the whole window: a row's point is the strongest
    # response within the margin of where the drawing puts the edge.
    u_model = edge.line.a * (win[1] + np.arange(resp.shape[0])) + edge.line.b - win[0]
    cols = np.arange(resp.shape[1])[None, :]
    resp = np.where(np.abs(cols - u_model[:, None]) <= margin, resp, 0.0)
    pts = _outer_points(np.abs(resp), win, outer) if outer else edge_points(np.abs(resp), win, 1, MIN_RESPONSE)
    if free_slope:
        return fit_line(pts, min_points=min_points)
    if len(pts) < min_points:
        raise EdgeError(f"too few edge points ({len(pts)} < {min_points})")
    # Slope fixed by the drawing; the intercept is the trimmed mean offset.
    d = pts[:, 0] - edge.line.a * pts[:, 1]
    keep = np.abs(d - np.median(d)) <= 0.6
    if keep.sum() < min_points:
        raise EdgeError(f"too few edge inliers ({int(keep.sum())} < {min_points})")
    b = float(np.mean(d[keep]))
    return Line(edge.line.a, b, float(np.std(d[keep])), int(keep.sum()))


def measure_view(img: np.ndarray, cam: MonoCamera, X_WT: np.ndarray, X_Ws: np.ndarray, spec: ConnectorSpec,
                 visible_mm: float) -> ViewMeasurement:
    """Seed 002, Fig. 4 for one image: Delta X_i between plug and opening.
    Raises EdgeError (with the reason) when an edge cannot be measured."""
    t0 = time.perf_counter()
    img = np.asarray(img)
    if img.ndim != 2:
        raise EdgeError(f"expected a monochrome image, got shape {img.shape}")
    pl, pr = plug_model_edges(cam, X_WT, spec, visible_mm)
    # Where the drawing puts the plug if its tip were on the socket's axis at
    # the same height: the reference the measured plug lines are compared to.
    p_T, p_s, z_s = X_WT[:3, 3], X_Ws[:3, 3], X_Ws[:3, 2]
    X_WT_aligned = X_WT.copy()
    X_WT_aligned[:3, 3] = p_s + z_s * (p_T[2] - p_s[2]) / z_s[2]
    al, ar = plug_model_edges(cam, X_WT_aligned, spec, visible_mm)
    sl, sr = opening_model_edges(cam, X_Ws, spec)
    v_plug_bottom = max(pl.v1, pr.v1)
    # Opening rows below the plug (it hides the far part of the opening).
    s_v0 = max(min(sl.v0, sr.v0), v_plug_bottom + ROW_GAP_PX)
    s_v1 = max(sl.v1, sr.v1)
    v_tip, v_s = max(al.v1, ar.v1), 0.5 * (s_v0 + s_v1)
    shifts: dict[str, list[float]] = {"plug": [], "opening": []}
    why, angles, n, rms, used = [], [], 0, [], []
    for obj, side, edge, ref, v0, v1, v_eval, free, outer, margin in (
        ("plug", "left", pl, al, pl.v0 + 1, pl.v1 - ROW_GAP_PX, v_tip, True, -1, PLUG_MARGIN_PX),
        ("plug", "right", pr, ar, pr.v0 + 1, pr.v1 - ROW_GAP_PX, v_tip, True, +1, PLUG_MARGIN_PX),
        ("opening", "left", sl, sl, s_v0, s_v1 - 1, v_s, False, 0, OPENING_MARGIN_PX),
        ("opening", "right", sr, sr, s_v0, s_v1 - 1, v_s, False, 0, OPENING_MARGIN_PX),
    ):
        try:
            line = _measure_edge(img, edge, v0, v1, free, 6 if free else 3, outer, margin)
        except EdgeError as e:
            why.append(f"{obj} {side} edge: {e}")
            continue
        # Shift against the drawing, on the edge's own rows.
        shifts[obj].append(line.u_at(v_eval) - ref.line.u_at(v_eval))
        if obj == "plug":
            angles.append(line.angle_deg - ref.line.angle_deg)
        n += line.n
        rms.append(line.rms)
        used.append(f"{obj} {side}")
    # Either edge of an object is a reference line (seed 002, section 4); one
    # that lacks contrast in this view is left out, not guessed.
    for obj in shifts:
        if not shifts[obj]:
            raise EdgeError("; ".join(w for w in why if w.startswith(obj)))
    plug_shift, sock_shift = np.mean(shifts["plug"]), np.mean(shifts["opening"])
    ang = np.mean(angles)
    rms = float(np.sqrt(np.mean(np.square(rms))))
    return ViewMeasurement(float(plug_shift - sock_shift), float(ang), n, rms, time.perf_counter() - t0,
                           float(plug_shift), float(sock_shift), tuple(used))


def nominal_G(cams: list[MonoCamera], X_WT: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """Delta X_i per metre of horizontal plug displacement from the drawing
    (2 x 2, rows: cameras); the uncalibrated stand-in for `calibrate stereo`."""
    G = np.zeros((len(cams), 2))
    p = X_WT[:3, 3]
    for i, cam in enumerate(cams):
        for j in range(2):
            d = np.zeros(3)
            d[j] = step
            G[i, j] = (cam.project(p + d)[0, 0] - cam.project(p - d)[0, 0]) / (2 * step)
    return G


def tilt_from_angles(angles_deg: np.ndarray, cams: list[MonoCamera]) -> np.ndarray:
    """Plug tilt about world x and y from the edge-angle changes in two views.

    A vertical line tilted by phi towards a camera's image x axis shows at
    atan(tan(phi) / cos(t)) from the image vertical (t: the axis' depression),
    so phi = atan(tan(theta) cos(t)); each view sees the component across it.
    """
    rows, rhs = [], []
    for ang, cam in zip(angles_deg, cams):
        x_C = cam.X_WC[:3, 0]
        t = np.arcsin(abs(cam.X_WC[2, 2]))
        # Image angle positive = u grows downward = tilt of the axis' top towards -x_C.
        phi = np.arctan(np.tan(np.radians(ang)) * np.cos(t))
        # Rotation about world x moves the top towards -y; about y towards +x.
        rows.append([-x_C[1], x_C[0]])
        rhs.append(-phi)
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    return sol


def approach_estimate(images: list[list[np.ndarray]], cams: list[MonoCamera], X_WT: np.ndarray, X_Ws: np.ndarray,
                      spec: ConnectorSpec, G: np.ndarray | None = None, visible_mm=PLUG_VISIBLE_MM) -> ApproachEstimate:
    """The approach step from one or more acquisitions (``images[k][i]``:
    acquisition k, camera i), averaged (seed 002 used three).

    ``X_WT``: the tool (plug tip) pose from the robot's kinematics; ``X_Ws``:
    the coarse socket pose. Never raises on bad images: the reason is returned
    and no correction is proposed.
    """
    t0 = time.perf_counter()
    G = nominal_G(cams, X_WT) if G is None else np.asarray(G, float)
    meas = []
    try:
        for acq in images:
            if len(acq) != len(cams):
                raise EdgeError(f"{len(acq)} images for {len(cams)} cameras")
            views = []
            for i, (img, cam, vis) in enumerate(zip(acq, cams, visible_mm)):
                try:
                    views.append(measure_view(img, cam, X_WT, X_Ws, spec, vis))
                except EdgeError as e:
                    raise EdgeError(f"camera {i + 1}: {e}") from None
            meas.append(views)
    except EdgeError as e:
        return ApproachEstimate(None, None, False, 0.0, failure=f"no edge: {e}", time_s=time.perf_counter() - t0)
    dx = np.array([[m.dx_px for m in acq] for acq in meas]).mean(axis=0)
    ang = np.array([[m.plug_angle_deg for m in acq] for acq in meas]).mean(axis=0)
    E = np.linalg.solve(G, dx)
    incl = tilt_from_angles(ang, cams)
    # Edge-fit scatter -> pixel sigma of each Delta X_i -> metres.
    sig_px = np.array([np.mean([m.rms_px / np.sqrt(max(m.n_points / 4, 1)) for m in col]) for col in zip(*meas)])
    sig_px /= np.sqrt(len(meas))
    sig_E = float(np.linalg.norm(np.linalg.solve(G, sig_px)))
    cap = min(spec.capture_range)
    conf = float(np.clip(1.0 - 3 * sig_E / cap, 0.0, 1.0))
    # The plug is a plain box (no chamfer of its own): the sum is the socket's.
    return ApproachEstimate(E, incl, bool(np.linalg.norm(E) > spec.chamfer), conf, None,
                            [m for acq in meas for m in acq], time.perf_counter() - t0)


def socket_frame_error(E_W: np.ndarray, X_Ws: np.ndarray) -> np.ndarray:
    """E in the socket's x, y (m): the components the capture range is given in."""
    return (X_Ws[:3, :3].T @ np.r_[E_W, 0.0])[:2]


def shift_pose(X: np.ndarray, d_W: np.ndarray) -> np.ndarray:
    """``X`` translated by a horizontal world displacement ``d_W`` (2,)."""
    return make_pose(p=np.r_[d_W, 0.0]) @ X

