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
from vfi.perception.edges import EdgeError, Line, check_frame, edge_response, fit_line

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
MIN_SILHOUETTE_RESPONSE = 24.0
"""Smallest kernel response (grey levels x 3) that counts as an edge point: a
plug face turned away from the lamp is only ~10 grey levels off the panel
behind it; the kernel's noise is ~6 (sqrt(6) x the pixel noise)."""
SINGLE_EDGE_MARGIN_PX = 3
"""Window half-width for an opening side measured alone (no width check)."""
WIDTH_TOL_PX = 1.0
"""How far a candidate pair's separation may be from the drawn width (px)."""


@dataclass(frozen=True)
class MonoCamera:
    """Nominal (or calibrated) pinhole model of one fixed camera."""

    K: np.ndarray
    X_WC: np.ndarray
    """Camera pose in the world, OpenCV axes."""
    X_CW: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "X_CW", np.linalg.inv(self.X_WC))

    def project(self, p_W: np.ndarray) -> np.ndarray:
        p_C = transform_points(self.X_CW, np.atleast_2d(p_W))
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
    ends = []
    for b in spec.plug:
        z0 = b.z0 * MM
        z1 = visible_mm * MM if b.z1 is None else min(b.z1, visible_mm) * MM
        if z1 > z0:
            ends += [[*xy, z] for xy in _rect_corners(b) for z in (z0, z1)]
    uv = cam.project(transform_points(X_WT, np.array(ends))).reshape(-1, 2, 2)
    segs = [(s[0], s[1]) for s in uv]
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
    """The opening's left and right outline edges in this camera: of the
    sides of its boxes that run along the viewing direction, the outermost
    (an RJ45's latch slot reaches past the body on one side). The body is
    taken at the face, widened by its lead-in chamfer, whose rim is what shows."""
    b0 = spec.opening[0]
    boxes = [Box2(b0.cx, b0.cy, b0.w + 2 * spec.chamfer_mm, b0.h + 2 * spec.chamfer_mm, b0.angle), *spec.opening[1:]]
    sides = []
    for b in boxes:
        uv = cam.project(transform_points(X_Ws, np.column_stack([_rect_corners(b), np.zeros(4)])))
        s4 = [(uv[i], uv[(i + 1) % 4]) for i in range(4)]
        vert = [abs(s[1][1] - s[0][1]) / (np.linalg.norm(s[1] - s[0]) + 1e-12) for s in s4]
        i = int(np.argmax(vert))
        sides += [s4[i], s4[(i + 2) % 4]]
    mid = float(np.mean([p[1] for s in sides for p in s]))
    sides.sort(key=lambda s: _line_through(*s).u_at(mid))
    # Either polarity: the inside is dark, or bright where the lamp lights its far wall.
    return tuple(ModelEdge(_line_through(a, b), float(min(a[1], b[1])), float(max(a[1], b[1])), pol)
                 for (a, b), pol in ((sides[0], +1), (sides[-1], -1)))


def _row_peaks(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local maxima of |response| above MIN_SILHOUETTE_RESPONSE: (rows, subpixel
    cols, strength), refined by a parabola across the gradient."""
    inner = r[:, 1:-1]
    rows, c = np.nonzero((inner >= r[:, :-2]) & (inner > r[:, 2:]) & (inner >= MIN_SILHOUETTE_RESPONSE))
    c = c + 1
    left, mid, right = r[rows, c - 1], r[rows, c], r[rows, c + 1]
    den = left - 2 * mid + right
    delta = np.where(np.abs(den) > 1e-9, 0.5 * (left - right) / np.where(np.abs(den) > 1e-9, den, 1.0), 0.0)
    return rows, c + np.clip(delta, -0.5, 0.5), mid


def paired_edge_points(img: np.ndarray, left: ModelEdge, right: ModelEdge, v0: float, v1: float,
                       margin: int) -> tuple[np.ndarray, np.ndarray]:
    """Edge points of an object's left and right reference edges, row by row.

    Per row, every kernel peak within ``margin`` of each predicted edge is a
    candidate; the pair kept is the one whose separation matches the drawing's
    width (within WIDTH_TOL_PX). A plug shows several lit faces and an opening
    its lit inner wall: the strongest or outermost boundary is often not the
    silhouette, but only the silhouette pair has the object's width.
    """
    if v1 - v0 < 2:
        raise EdgeError(f"the edge rows {v0:.0f}-{v1:.0f} are hidden or outside the view")
    h, w = img.shape[:2]
    us = [left.line.u_at(v0), left.line.u_at(v1), right.line.u_at(v0), right.line.u_at(v1)]
    win = (max(int(np.floor(min(us))) - margin - 2, 0), max(int(np.ceil(v0)), 0),
           min(int(np.ceil(max(us))) + margin + 3, w), min(int(np.floor(v1)) + 1, h))
    check_frame(img, win)
    rows, cols, _ = _row_peaks(np.abs(edge_response(img, win)))
    u = win[0] + cols
    pl, pr = [], []
    splits = np.flatnonzero(np.diff(rows)) + 1  # np.nonzero lists peaks row by row
    for row, uu in zip(rows[np.r_[0, splits]] if len(rows) else [], np.split(u, splits)):
        vv = float(win[1] + row)
        ul, ur = left.line.u_at(vv), right.line.u_at(vv)
        cl, cr = uu[np.abs(uu - ul) <= margin], uu[np.abs(uu - ur) <= margin]
        if not len(cl) or not len(cr):
            continue
        err = np.abs((cr[None, :] - cl[:, None]) - (ur - ul))
        i, j = np.unravel_index(np.argmin(err), err.shape)
        if err[i, j] <= WIDTH_TOL_PX:
            pl.append((cl[i], vv))
            pr.append((cr[j], vv))
    return np.array(pl).reshape(-1, 2), np.array(pr).reshape(-1, 2)


def single_edge_points(img: np.ndarray, edge: ModelEdge, v0: float, v1: float, margin: int) -> tuple[np.ndarray, float]:
    """Per row, the strongest kernel peak within ``margin`` of one predicted
    edge; with the median peak strength (grey levels x 3)."""
    h, w = img.shape[:2]
    us = [edge.line.u_at(v0), edge.line.u_at(v1)]
    win = (max(int(np.floor(min(us))) - margin - 2, 0), max(int(np.ceil(v0)), 0),
           min(int(np.ceil(max(us))) + margin + 3, w), min(int(np.floor(v1)) + 1, h))
    check_frame(img, win)
    rows, cols, strength = _row_peaks(np.abs(edge_response(img, win)))
    u, v = win[0] + cols, win[1] + rows.astype(float)
    near = np.abs(u - (edge.line.a * v + edge.line.b)) <= margin
    rows, u, v, strength = rows[near], u[near], v[near], strength[near]
    if not len(rows):
        return np.zeros((0, 2)), 0.0
    # The strongest peak of each row: sort by (row, strength), keep each row's last.
    order = np.lexsort((strength, rows))
    last = order[np.r_[np.flatnonzero(np.diff(rows[order])), len(order) - 1]]
    return np.column_stack([u[last], v[last]]), float(np.median(strength[last]))


def fit_fixed_slope(points: np.ndarray, a: float, min_points: int) -> Line:
    """Line with the drawing's slope through edge points: the intercept is
    the trimmed mean (for edges too short to fit a slope of their own)."""
    if len(points) < min_points:
        raise EdgeError(f"too few edge points ({len(points)} < {min_points})")
    d = points[:, 0] - a * points[:, 1]
    keep = np.abs(d - np.median(d)) <= 0.6
    if keep.sum() < min_points:
        raise EdgeError(f"too few edge inliers ({int(keep.sum())} < {min_points})")
    return Line(a, float(np.mean(d[keep])), float(np.std(d[keep])), int(keep.sum()))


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
    s_v1 = max(sl.v1, sr.v1) - 1
    v_tip, v_s = max(al.v1, ar.v1), 0.5 * (s_v0 + s_v1)
    try:
        # One row off each end: the tip face and the fingers' shadow line are not the silhouette.
        ptl, ptr = paired_edge_points(img, pl, pr, max(pl.v0, pr.v0) + 1, v_plug_bottom - 1, PLUG_MARGIN_PX)
        lines_p = [fit_line(ptl, min_points=5), fit_line(ptr, min_points=5)]
    except EdgeError as e:
        raise EdgeError(f"plug edges: {e}") from None
    try:
        psl, psr = paired_edge_points(img, sl, sr, s_v0, s_v1, OPENING_MARGIN_PX)
        lines_s = [fit_fixed_slope(psl, sl.line.a, 3), fit_fixed_slope(psr, sr.line.a, 3)]
        models_s = [sl, sr]
    except EdgeError as e:
        # One side of an opening may show no contrast from this camera (the
        # shell and the lit inner wall alike): the other side alone is the
        # reference line (seed 002, section 4), found close to the drawing.
        found = []
        for m in (sl, sr):
            try:
                pts, strength = single_edge_points(img, m, s_v0, s_v1, SINGLE_EDGE_MARGIN_PX)
                found.append((strength, fit_fixed_slope(pts, m.line.a, 3), m))
            except EdgeError:
                continue
        if not found:
            raise EdgeError(f"opening edges: {e}") from None
        _, line, m = max(found, key=lambda f: f[0])
        lines_s, models_s = [line], [m]
    # Shifts against the drawing, each on its own rows; the plug's at its tip.
    plug_shift = np.mean([ln.u_at(v_tip) - m.line.u_at(v_tip) for ln, m in zip(lines_p, (al, ar))])
    sock_shift = np.mean([ln.u_at(v_s) - m.line.u_at(v_s) for ln, m in zip(lines_s, models_s)])
    ang = np.mean([ln.angle_deg - m.line.angle_deg for ln, m in zip(lines_p, (al, ar))])
    lines = lines_p + lines_s
    n = sum(ln.n for ln in lines)
    rms = float(np.sqrt(np.mean([ln.rms**2 for ln in lines])))
    return ViewMeasurement(float(plug_shift - sock_shift), float(ang), n, rms, time.perf_counter() - t0,
                           float(plug_shift), float(sock_shift))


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
                      spec: ConnectorSpec, G: np.ndarray | None = None, offset_px: np.ndarray | None = None,
                      visible_mm=PLUG_VISIBLE_MM) -> ApproachEstimate:
    """The approach step from one or more acquisitions (``images[k][i]``:
    acquisition k, camera i), averaged (seed 002 used three).

    ``X_WT``: the tool (plug tip) pose from the robot's kinematics; ``X_Ws``:
    the coarse socket pose; ``G`` and ``offset_px`` from `calibrate stereo`
    (default: the drawing's G, no offset). Never raises on bad images: the
    reason is returned and no correction is proposed.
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
    if offset_px is not None:
        dx = dx - np.asarray(offset_px, float)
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

