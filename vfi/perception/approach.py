"""The two-camera paper's approach phase on the cell's two fixed monochrome cameras.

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
from vfi.perception.edges import EdgeError, Line, check_frame, edge_response

PLUG_VISIBLE_MM = (9.0, 8.0)
"""Length of the plug above its tip drawn for each camera (mm): what it sees
below the fingers and the overmold. Rows beyond what a camera sees give no
width-matched pair and drop out; too short a window leaves few rows (camera
2 at 4 mm: RJ45 accuracy 133 um, at 8 mm 12 um, with 1/sqrt(N) as the paper
says)."""
PLUG_MARGIN_PX = 7
"""Half-width of a plug edge window across the edge: the grasp error the step
must catch (up to 1.5 mm, ~5 px at 0.31 mm/px) plus the robot's."""
OPENING_MARGIN_PX = 3
"""Half-width of an opening rim window: the coarse (wrist) pose error (~1 mm)."""
ROW_GAP_PX = 3
"""Rows kept clear between the plug and the opening's windows."""
MIN_SILHOUETTE_RESPONSE = 24.0
"""Smallest kernel response (grey levels x 3) that counts as an edge point: a
plug face turned away from the lamp is only ~10 grey levels off the panel
behind it; the kernel's noise is ~6 (sqrt(6) x the pixel noise)."""
MIN_PLUG_ROWS = 4
"""Fewest rows with a plug edge pair for a plug measurement."""
MIN_LIT_FACE_ROWS = 4
"""Fewest rows with a lit face's pair, used where too few rows show the
silhouette. Where the plug's upper rows stand against something as light as
the plug, camera 2 may see only a few rows against the panel: on the
development set HDMI camera 2's look failures went 22 -> 19 of 320 with 4
rows instead of 5 (-> 12 with 3), and its gross errors did not increase; but
in the capture test 3 rows gave one look 1 mm wrong (seed 5081), which 4
rows refuse."""
PLUG_TRIM_PX = 0.3
"""Residuals kept for the plug's shift: within this of their median (px); the
points' noise is ~0.1 px, rows where a face boundary or the tip face stands in
for the silhouette are ~0.3-1 px off."""
PLUG_INSET_PX = 4
"""How far inside the drawn silhouette a lit face's boundary may stand in for
it (px): HDMI's bevels to camera 2 are ~3 px wide."""
WIDTH_TOL_PX = 1.0
"""How far a plug edge pair's separation may be from the drawn width (px)."""
PART_MIN_FRAC = 0.5
"""Narrowest plug part (one box of the drawing) whose own edge pair counts, as
a fraction of the silhouette's width at the row (HDMI's flat end beside its
bevel, to camera 1: 0.61; USB-A's 0.35 mm walls stay out)."""
AMBIGUOUS_GROUP_FRAC = 1 / 3
"""A second group of plug pair centres with this fraction of the inliers'
rows or more makes the plug's position ambiguous (see `check_one_plug`)."""
AMBIGUOUS_GROUP_PX = 4.0
"""How far from the inliers a second group must lie to be another pair
rather than the same edges on a face boundary (HDMI's bevels, ~3 px; RJ45's
camera-2 pairs 3.0-3.1 px off on a third of the rows in good looks)."""
STRONGER_PAIR_RATIO = 2.0
"""In a view across the wide side, a width-matched pair whose weaker edge is
this many times stronger than the nearest-width pair's weaker edge is taken
instead (see `plug_centre_points`)."""
SYMMETRIC_MIN_WIDTH = 0.8
"""Narrowest plug edge pair, as a fraction of the drawn width, in a view
across the plug's wide side (HDMI's lit face to camera 2: 0.86)."""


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
class Outline:
    """An object's near-vertical outline edges as the drawing puts them in one
    image: segments ``seg[k] = (lower end, upper end)`` in pixels. Its left and
    right bounds at a row are the extreme segments covering that row, so a
    plug's latch or a socket's slot counts only on the rows it spans. With
    ``side`` (-1 left, +1 right per segment) each bound comes from its own
    side's segments only: a slot seen slanted has rows that only one of its
    ends covers, and that end is not also the other bound."""

    seg: np.ndarray
    side: np.ndarray | None = None

    def bounds(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_left, u_right) at rows ``v``; NaN where no edge covers the row."""
        lo_end, hi_end = self.seg[:, 0], self.seg[:, 1]
        dv = lo_end[:, 1] - hi_end[:, 1]
        t = (v[None, :] - hi_end[:, 1:2]) / np.where(np.abs(dv) > 1e-9, dv, 1e-9)[:, None]
        u = hi_end[:, 0:1] + t * (lo_end[:, 0] - hi_end[:, 0])[:, None]
        cover = (t >= -1e-6) & (t <= 1 + 1e-6)
        cl = cr = cover
        if self.side is not None:
            cl, cr = cover & (self.side < 0)[:, None], cover & (self.side > 0)[:, None]
        ul = np.where(cl, u, np.inf).min(axis=0)
        ur = np.where(cr, u, -np.inf).max(axis=0)
        return np.where(cl.any(axis=0), ul, np.nan), np.where(cr.any(axis=0), ur, np.nan)

    @property
    def v_top(self) -> float:
        return float(self.seg[:, 1, 1].min())

    @property
    def v_bottom(self) -> float:
        return float(self.seg[:, 0, 1].max())


@dataclass
class ViewMeasurement:
    """One camera's result (pixels)."""

    dx_px: float
    """Plug shift minus opening shift across the image (the two-camera paper, Delta X_i)."""
    plug_angle_deg: float
    """Measured minus predicted angle of the plug's edges in the image."""
    n_points: int
    rms_px: float
    time_s: float
    plug_shift_px: float = 0.0
    """The plug's lines against the drawing (tip on the socket axis)."""
    opening_shift_px: float = 0.0
    """The opening's lines against the drawing (coarse socket pose)."""
    rim_shifts_px: tuple[float, float] = (float("nan"), float("nan"))
    """Each rim's shift (image left, right); NaN where it showed no contrast."""


@dataclass
class ApproachEstimate:
    """The approach step's answer for one acquisition (or their mean)."""

    E_W: np.ndarray | None
    """Plug tip minus socket centre in the world horizontal plane (m, (2,))."""
    inclination_W: np.ndarray | None
    """Plug axis tilt about world x and y (rad, (2,))."""
    correct: bool
    """The two-camera paper section 2: correct only if |E| exceeds the chamfer sum."""
    confidence: float
    """1 - (edge-fit scatter propagated to |E|) / capture range, clipped to [0, 1]."""
    failure: str | None = None
    views: list[ViewMeasurement] = field(default_factory=list)
    time_s: float = 0.0
    dx_px: np.ndarray | None = None
    """Each camera's Delta X_i pooled over the acquisitions (`pooled_dx`),
    before the taught zero is taken off (px)."""


@dataclass(frozen=True)
class TaughtZero:
    """What `calibrate stereo` taught for one socket type: each camera's
    Delta X_i at zero error through each rim of the opening (image left,
    right), as a line in the plug's yaw in that camera's view
    (`view_yaw_deg`), and the plug edges' image-angle zero. Over the
    randomized panels (yaw +-10 deg) the zero moved with the yaw on every
    development set (HDMI's camera-2 plug centre -1.0 px at -8 deg, +0.3
    px at +10 deg; RJ45's camera-2 rims -0.8 to +0.4 px), more than the
    episode-to-episode spread at one yaw. Each rim has its own zero because
    the rims' found edges stand at different depths of their chamfers
    (HDMI's camera 1: 1.1 and 1.6 px inside the drawn rims), so a look that
    finds one rim only is not off by half their difference; on the
    development sets the per-rim zero also took the spread of the other
    looks down (HDMI camera 1 0.306 -> 0.279 px robust sd, 73 -> 75 of 80
    episodes inside the capture range; USB-A 79 -> 80); the capture tests
    came out the same (HDMI 96, USB-A 99, RJ45 100 of 100)."""

    offset_px: np.ndarray
    """Delta X_i at view yaw 0, per camera and rim ((2, 2) px; a (2,) value,
    one per camera as older files hold, stands for both rims)."""
    slope_px_per_deg: np.ndarray
    """Its change per degree of view yaw, per camera and rim ((2, 2) px/deg; (2,) as above)."""
    angle_deg: np.ndarray
    """The plug edges' image angle (measured minus drawn) at zero tilt, per camera (deg)."""

    def __post_init__(self):
        for name in ("offset_px", "slope_px_per_deg"):
            v = np.asarray(getattr(self, name), float)
            if v.shape == (2,):
                v = np.repeat(v[:, None], 2, axis=1)
            if v.shape != (2, 2):
                raise ValueError(f"TaughtZero.{name} must be (2, 2) (camera, rim) or (2,), got {v.shape}")
            object.__setattr__(self, name, v)

    def offset_at(self, yaw_deg: np.ndarray) -> np.ndarray:
        """The zero at each camera's view yaw: (camera, rim) px."""
        return self.offset_px + self.slope_px_per_deg * np.asarray(yaw_deg, float)[:, None]


def view_yaw_deg(cam: MonoCamera, X_WT: np.ndarray) -> float:
    """The plug's yaw as one camera sees it: the angle about world z from the
    camera's horizontal image axis to the plug's x axis, folded into
    [-45, 45) deg (which of the plug's sides faces the camera is fixed by
    the cell, not by this angle)."""
    x_C, x_T = cam.X_WC[:3, 0], X_WT[:3, 0]
    a = np.degrees(np.arctan2(x_C[0] * x_T[1] - x_C[1] * x_T[0], x_C[0] * x_T[0] + x_C[1] * x_T[1]))
    return float((a + 45.0) % 90.0 - 45.0)


def _rect_corners(b: Box2) -> np.ndarray:
    c, s = np.cos(np.radians(b.angle)), np.sin(np.radians(b.angle))
    hw, hh = b.w / 2, b.h / 2
    pts = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    return (pts @ np.array([[c, s], [-s, c]]) + [b.cx, b.cy]) * MM


def plug_outline(cam: MonoCamera, X_WT: np.ndarray, spec: ConnectorSpec, visible_mm: float,
                 boxes=None) -> Outline:
    """The vertical edges of the plug's boxes from the tip up to ``visible_mm``
    (tip frame T = plug frame P, z back along the plug)."""
    ends = []
    for b in spec.plug if boxes is None else boxes:
        z0 = b.z0 * MM
        z1 = visible_mm * MM if b.z1 is None else min(b.z1, visible_mm) * MM
        if z1 > z0:
            ends += [[*xy, z] for xy in _rect_corners(b) for z in (z0, z1)]
    return Outline(cam.project(transform_points(X_WT, np.array(ends))).reshape(-1, 2, 2))


def opening_outline(cam: MonoCamera, X_Ws: np.ndarray, spec: ConnectorSpec, rim: bool = True) -> Outline:
    """The sides of the opening's boxes that run along this camera's view, on
    the face: the body widened by its lead-in chamfer, whose rim is what shows
    (``rim=False``: the chamfer's inner edge, the body one chamfer deep).
    Each side is drawn as its own bound (see `Outline`)."""
    b0 = spec.opening[0]
    if rim:
        boxes = [(Box2(b0.cx, b0.cy, b0.w + 2 * spec.chamfer_mm, b0.h + 2 * spec.chamfer_mm, b0.angle), 0.0)]
    else:
        boxes = [(b0, -spec.chamfer_mm * MM)]
    boxes += [(b, 0.0) for b in spec.opening[1:]]
    segs, side = [], []
    for b, z in boxes:
        uv = cam.project(transform_points(X_Ws, np.column_stack([_rect_corners(b), np.full(4, z)])))
        sides = [(uv[i], uv[(i + 1) % 4]) for i in range(4)]
        vert = [abs(q[1] - p[1]) / (np.linalg.norm(q - p) + 1e-12) for p, q in sides]
        i = int(np.argmax(vert))
        pair = [sides[i], sides[(i + 2) % 4]]
        first_left = pair[0][0][0] + pair[0][1][0] < pair[1][0][0] + pair[1][1][0]
        for (p, q), lr in zip(pair, (-1, 1) if first_left else (1, -1)):
            segs.append((p, q) if p[1] >= q[1] else (q, p))
            side.append(lr)
    return Outline(np.array(segs), np.array(side))


def _row_peaks(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local maxima of |response| above MIN_SILHOUETTE_RESPONSE: (rows, subpixel
    cols, |response|), refined by a parabola across the gradient."""
    inner = r[:, 1:-1]
    rows, c = np.nonzero((inner >= r[:, :-2]) & (inner > r[:, 2:]) & (inner >= MIN_SILHOUETTE_RESPONSE))
    c = c + 1
    left, mid, right = r[rows, c - 1], r[rows, c], r[rows, c + 1]
    den = left - 2 * mid + right
    delta = np.where(np.abs(den) > 1e-9, 0.5 * (left - right) / np.where(np.abs(den) > 1e-9, den, 1.0), 0.0)
    return rows, c + np.clip(delta, -0.5, 0.5), mid


def _roi(img: np.ndarray, ul: np.ndarray, ur: np.ndarray, v: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    h, w = img.shape[:2]
    u = np.r_[ul, ur]
    return (max(int(np.floor(np.nanmin(u))) - margin - 2, 0), max(int(v[0]), 0),
            min(int(np.ceil(np.nanmax(u))) + margin + 3, w), min(int(v[-1]) + 1, h))


def _rows(v0: float, v1: float) -> np.ndarray:
    v = np.arange(int(np.ceil(v0)), int(np.floor(v1)) + 1, dtype=float)
    if len(v) < 2:
        raise EdgeError(f"the edge rows {v0:.0f}-{v1:.0f} are hidden or outside the view")
    return v


def _row_candidates(img: np.ndarray, outline: Outline, v0: float, v1: float, margin: int):
    """Kernel peaks row by row in the window around an outline's drawn bounds:
    yields (row v, drawn u_left, drawn u_right, peak columns u, their |response|)."""
    v = _rows(v0, v1)
    ul_all, ur_all = outline.bounds(v)
    keep = np.isfinite(ul_all) | np.isfinite(ur_all)
    if keep.sum() < 2:
        raise EdgeError("the drawn outline covers no rows of the window")
    v, ul_all, ur_all = v[keep], ul_all[keep], ur_all[keep]
    win = _roi(img, ul_all, ur_all, v, margin)
    check_frame(img, win)
    rows, cols, mag = _row_peaks(np.abs(edge_response(img, win)))
    u = win[0] + cols
    drawn = {float(vv): (a, b) for vv, a, b in zip(v, ul_all, ur_all)}
    splits = np.flatnonzero(np.diff(rows)) + 1  # np.nonzero lists peaks row by row
    for row, uu, mm in zip(rows[np.r_[0, splits]] if len(rows) else [], np.split(u, splits), np.split(mag, splits)):
        vv = float(win[1] + row)
        if vv in drawn:
            yield vv, *drawn[vv], uu, mm


def plug_centre_points(img: np.ndarray, outline: Outline, v0: float, v1: float, margin: int,
                       lit_face: bool, parts=(), strongest: bool = False) -> np.ndarray:
    """The plug's edges against the drawing, row by row: (N, 3) array of
    (u_measured - u_drawn, v, edge), both sides' points, or with ``lit_face``
    the pair's centre against the drawn centre; ``edge`` numbers the edge a
    point lies on (silhouette left 0, right 1; parts' edges from 2).

    Per row, every kernel peak near each drawn bound is a candidate; the pair
    kept is the one whose separation is nearest the drawn width, within
    WIDTH_TOL_PX of it. Where a face turned from the lamp merges with the
    background (HDMI's and USB-A's sides to camera 2), the widest visible pair
    is the lit face's, narrower than the silhouette. Every plug is mirror
    symmetric across its wide side (x of the plug frame), so in a view of
    that side (the wide side across the image) that pair's centre is still
    the plug's centre: with ``lit_face``, pairs down to SYMMETRIC_MIN_WIDTH of
    the drawn width count. Fingers and overmold edges beside the plug give
    pairs wider than the drawing and are refused.

    ``strongest`` (a view across the wide side): a width-matched pair whose
    weaker edge is STRONGER_PAIR_RATIO times the nearest-width pair's is
    taken instead. On the lower rows of HDMI's 3-deg tilted plug to camera
    2, a dark band of the panel beside the plug and the plug's bevel
    boundary (responses ~55 and ~50) are a pair of the drawn width 5.5 px
    off the silhouette (~130 and ~148), and at times nearer the drawn width.

    ``parts``: outlines of single boxes of the plug whose own pairs count too,
    against their own drawn edges (HDMI's flat end, 2.7 of its 4.45 mm, is
    lit where its bevel merges with the panel; a dark panel feature beside
    the flat end and the bevel's start give a silhouette-wide pair one bevel
    off, which the flat end's pairs outvote in the shift's inliers).
    """
    inset = PLUG_INSET_PX if lit_face else 0
    out = []
    vg = _rows(v0, v1)
    part_bounds = [dict(zip(vg, zip(*o.bounds(vg)))) for o in parts]
    for vv, ul, ur, uu, mm in _row_candidates(img, outline, v0, v1, margin + inset):
        w = ur - ul
        for k, pb in enumerate(part_bounds):
            bl, br = pb.get(vv, (np.nan, np.nan))
            wb = br - bl
            if np.isfinite(wb) and wb >= PART_MIN_FRAC * w and abs(wb - w) > WIDTH_TOL_PX:
                ij = _width_matched_pair(uu[np.abs(uu - bl) <= margin], uu[np.abs(uu - br) <= margin],
                                         wb, wb - WIDTH_TOL_PX)
                if ij is not None:
                    out += [(ij[0] - bl, vv, 2 + 2 * k), (ij[1] - br, vv, 3 + 2 * k)]
        il = (uu >= ul - margin) & (uu <= ul + margin + inset)
        ir = (uu <= ur + margin) & (uu >= ur - margin - inset)
        ij = _width_matched_pair(uu[il], uu[ir], w, SYMMETRIC_MIN_WIDTH * w if lit_face else w - WIDTH_TOL_PX,
                                 (mm[il], mm[ir]) if strongest else None)
        if ij is None:
            continue
        if lit_face:
            out.append((0.5 * (ij[0] + ij[1]) - 0.5 * (ul + ur), vv, 0))
        else:
            # Each side against its own drawn edge: a row where one side's
            # drawn edge steps (the RJ45 latch's end) loses only that point.
            out += [(ij[0] - ul, vv, 0), (ij[1] - ur, vv, 1)]
    return np.array(out, float).reshape(-1, 3)


def pair_centres(points: np.ndarray) -> np.ndarray:
    """Each row's edge pair as one point: (mean of the pair's two residuals,
    v, pair number), from `plug_centre_points`' per-edge points (edges 2k and
    2k + 1 are pair k's left and right). The found edges of a plug stand
    ~0.8 px closer together than the drawn silhouette in some views (HDMI to
    camera 2: left +0.3, right -0.5 px on every row); trimmed as one pool,
    the per-edge residuals kept one side or the other as the median moved
    between them, and the shift jumped by that gap between looks of the
    same scene. A pair's centre does not see the width."""
    out = []
    for k in np.unique(points[:, 2] // 2):
        left = {v: u for u, v, e in points if e == 2 * k}
        right = {v: u for u, v, e in points if e == 2 * k + 1}
        out += [(0.5 * (left[v] + right[v]), v, k) for v in sorted(set(left) & set(right))]
    return np.array(out, float).reshape(-1, 3)


def check_one_plug(centres: np.ndarray, inliers: np.ndarray, trim_px: float = PLUG_TRIM_PX) -> None:
    """Raise EdgeError where the pairs' centres (a view across the wide
    side) fall into two groups a plug part apart, the second with at least
    AMBIGUOUS_GROUP_FRAC of the inliers' rows: which one is the plug is then
    a guess. Before the ``strongest`` rule of `plug_centre_points`, HDMI's
    3-deg tilted plug to camera 2 showed pairs 5.5 px off on a third to a
    half of its rows, and the larger group was the wrong one in most such
    acquisitions (E 1.4-1.7 mm off). On the development set the
    second groups that far away had under 0.3 of the inliers' rows, or
    fewer than MIN_PLUG_ROWS rows (beside a lit face's few inliers)."""
    if inliers.all():
        return
    rest, k, n2 = _densest_window(centres[~inliers, 0], trim_px)
    n_in = int(inliers.sum())
    off = float(np.median(rest[k:k + n2]) - np.mean(centres[inliers, 0]))
    if n2 >= max(MIN_PLUG_ROWS, AMBIGUOUS_GROUP_FRAC * n_in) and abs(off) > AMBIGUOUS_GROUP_PX:
        raise EdgeError(f"two plug edge pair groups {off:+.1f} px apart ({n_in} and {n2} rows)")


def edge_slope(points: np.ndarray) -> float:
    """The plug edges' slope du/dv against the drawing: the Theil-Sen median
    of the slopes between points of the same edge (``points[:, 2]``). A side
    whose found edge steps part-way up (RJ45's side face standing in for the
    silhouette on the rows above its latch in some lighting, a 1 px step)
    tilted the least-squares line through all points by ~3 deg; within-edge
    pairs across the step are a minority, so their median keeps the plug's
    tilt, and a tilted plug's ends still count (unlike the shift's inliers)."""
    slopes = []
    for e in np.unique(points[:, 2]):
        u, v = points[points[:, 2] == e, 0], points[points[:, 2] == e, 1]
        i, j = np.triu_indices(len(v), 1)
        ok = v[j] != v[i]
        slopes.append((u[j] - u[i])[ok] / (v[j] - v[i])[ok])
    s = np.concatenate(slopes) if slopes else np.zeros(0)
    if not len(s):
        raise EdgeError("no two plug edge points on different rows")
    return float(np.median(s))


def _width_matched_pair(cl: np.ndarray, cr: np.ndarray, w: float, w_min: float,
                        mag: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float] | None:
    """The (left, right) peaks whose separation is nearest ``w``, between
    ``w_min`` and w + WIDTH_TOL_PX, or with their responses ``mag`` the pair
    whose weaker edge is strongest; None if there is none."""
    if not len(cl) or not len(cr):
        return None
    sep = cr[None, :] - cl[:, None]
    ok = (sep >= w_min) & (sep <= w + WIDTH_TOL_PX)
    if not ok.any():
        return None
    i, j = np.unravel_index(np.argmax(np.where(ok, -np.abs(sep - w), -np.inf)), sep.shape)
    if mag is not None:
        weaker = np.where(ok, np.minimum(mag[0][:, None], mag[1][None, :]), -np.inf)
        k, m = np.unravel_index(np.argmax(weaker), sep.shape)
        if weaker[k, m] >= STRONGER_PAIR_RATIO * weaker[i, j]:
            i, j = k, m
    return float(cl[i]), float(cr[j])


def opening_side_points(img: np.ndarray, outline: Outline, v0: float, v1: float,
                        margin: int) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (u - u_drawn, v) of the opening's left and right rims, row by
    row: the widest pair of kernel peaks near the drawn bounds that is no
    wider than the drawn width (within WIDTH_TOL_PX). The rim is where the
    face ends; everything inside it (a lit inner wall the panel's tilt turns
    towards a camera, the dark interior, the tongue) lies between the rims;
    the shell ring's outer edge lies outside and gives a pair too wide. Where
    only one side has peaks, its outermost is that side's rim."""
    pl, pr = [], []
    for vv, ul, ur, uu, _ in _row_candidates(img, outline, v0, v1, margin):
        cl, cr = uu[np.abs(uu - ul) <= margin], uu[np.abs(uu - ur) <= margin]
        if len(cl) and len(cr):
            sep = cr[None, :] - cl[:, None]
            sep = np.where(sep <= ur - ul + WIDTH_TOL_PX, sep, -np.inf)
            i, j = np.unravel_index(np.argmax(sep), sep.shape)
            if np.isfinite(sep[i, j]):
                pl.append((cl[i] - ul, vv))
                pr.append((cr[j] - ur, vv))
        elif len(cl):
            pl.append((cl.min() - ul, vv))
        elif len(cr):
            pr.append((cr.max() - ur, vv))
    return np.array(pl).reshape(-1, 2), np.array(pr).reshape(-1, 2)


def rim_offset(points: np.ndarray, inner_px: np.ndarray, min_points: int, trim_px: float = 0.6) -> Line:
    """A rim's shift: the trimmed mean of its residuals against the drawn rim
    (the drawing fixes the slope), where some rows
    may show the chamfer's inner edge instead (``inner_px``: where the drawing
    puts that edge, against the rim, per point). A dark shell (RJ45) hides the
    rim on the rows its ring meets the dark chamfer; there the inner edge, one
    chamfer width inside, is the edge found, and the trimmed median flips
    between the two groups from one image to the next. Where that width is
    over two trims, a point on the inner edge counts at its rim-equivalent
    residual, and the shift that explains most points is taken if it
    explains clearly more than the trimmed median's (HDMI's and USB-A's 0.3
    mm chamfers, ~1 px, stay with the trimmed median)."""
    d = points[:, 0]
    base = d[residual_inliers(points, min_points, trim_px)]
    alt = np.where(np.abs(inner_px) > 2 * trim_px, d - inner_px, np.nan)
    if not np.isfinite(alt).any():
        return _shift_line(base)
    best = None
    for c in np.r_[d, alt[np.isfinite(alt)]]:
        on_rim = np.abs(d - c) <= trim_px
        on_inner = ~on_rim & (np.abs(alt - c) <= trim_px)
        key = (int(on_rim.sum() + on_inner.sum()), int(on_rim.sum()))
        if best is None or key > best[0]:
            best = (key, np.r_[d[on_rim], alt[on_inner]])
    vals = best[1]
    if len(vals) < len(base) + max(2, 0.25 * len(d)):
        vals = base
    return _shift_line(vals)


def _shift_line(d: np.ndarray) -> Line:
    """A shift as a slope-free Line: mean, scatter and count of residuals ``d``."""
    return Line(0.0, float(np.mean(d)), float(np.std(d)), len(d))


def _densest_window(d: np.ndarray, trim_px: float) -> tuple[np.ndarray, int, int]:
    """``d`` sorted, and the start and count of its values in the window of
    width 2 * ``trim_px`` that holds the most of them (from a value)."""
    ds = np.sort(d)
    counts = np.searchsorted(ds, ds + 2 * trim_px, side="right") - np.arange(len(ds))
    start = int(np.argmax(counts))
    return ds, start, int(counts[start])


def residual_inliers(points: np.ndarray, min_points: int, trim_px: float) -> np.ndarray:
    """Mask of the residuals within ``trim_px`` of their median, or of their
    densest group where the median falls between two groups."""
    if len(points) < min_points:
        raise EdgeError(f"too few edge points ({len(points)} < {min_points})")
    d = points[:, 0]
    keep = np.abs(d - np.median(d)) <= trim_px
    if keep.sum() < min_points:
        # Where the drawing's outline steps (near and far box corners) and the
        # image does not, the residuals split into two groups and the median
        # falls between them: take the densest group instead.
        ds, start, _ = _densest_window(d, trim_px)
        keep = np.abs(d - (ds[start] + trim_px)) <= trim_px
    if keep.sum() < min_points:
        raise EdgeError(f"too few edge inliers ({int(keep.sum())} < {min_points})")
    return keep


def measure_view(img: np.ndarray, cam: MonoCamera, X_WT: np.ndarray, X_Ws: np.ndarray, spec: ConnectorSpec,
                 visible_mm: float) -> ViewMeasurement:
    """The two-camera paper, Fig. 4 for one image: Delta X_i between plug and opening.
    Raises EdgeError (with the reason) when an edge cannot be measured."""
    t0 = time.perf_counter()
    img = np.asarray(img)
    if img.ndim != 2:
        raise EdgeError(f"expected a monochrome image, got shape {img.shape}")
    plug = plug_outline(cam, X_WT, spec, visible_mm)
    opening = opening_outline(cam, X_Ws, spec)
    inner = opening_outline(cam, X_Ws, spec, rim=False)
    # Where the drawing puts the plug if its tip were on the socket's axis at
    # the same height: the measured plug is compared with that.
    p_T, p_s, z_s = X_WT[:3, 3], X_Ws[:3, 3], X_Ws[:3, 2]
    p_aligned = p_s + z_s * (p_T[2] - p_s[2]) / z_s[2]
    uv_tip, uv_aligned = cam.project(np.array([p_T, p_aligned]))
    try:
        # One row off each end: the tip face and the fingers' line are not the silhouette.
        x_C = cam.X_WC[:3, 0]
        symmetric = abs(x_C @ X_WT[:3, 0]) > abs(x_C @ X_WT[:3, 1])
        # The silhouette's pairs first; a lit face's only where too few rows
        # show the silhouette (a narrower pair can also be one outer and one
        # inner boundary, off-centre, where the silhouette does show).
        tries = (False, True) if symmetric else (False,)
        # In a view along the plug's wide side its boxes' ends stand side by
        # side (HDMI's flat end and its bevel): each box's own pair is a
        # reference too; their residuals pool with the silhouette's.
        parts = [] if symmetric else [plug_outline(cam, X_WT, spec, visible_mm, [b])
                                      for b in spec.plug if b.angle % 90 == 0]
        for k, lit_face in enumerate(tries):
            pts = plug_centre_points(img, plug, plug.v_top + 1, plug.v_bottom - 1, PLUG_MARGIN_PX, lit_face, parts,
                                     strongest=symmetric)
            # In a view across the wide side the shift is the pairs' centres
            # (`pair_centres`); along it, each edge's points count on their
            # own, so a row whose pair is off on one side only (a bevel, the
            # RJ45 latch's end) keeps the other side's point.
            centres = pair_centres(pts) if symmetric and not lit_face else pts
            n_min = MIN_LIT_FACE_ROWS if lit_face else MIN_PLUG_ROWS if symmetric else 2 * MIN_PLUG_ROWS
            try:
                inl = residual_inliers(centres, n_min, PLUG_TRIM_PX)
                break
            except EdgeError:
                if k == len(tries) - 1:
                    raise
        # The shift: the mean of the inlying centre residuals over the visible
        # plug (the two-camera paper's interpolation, 1/sqrt(N)); its reference point, the
        # paper's "centre of rotation", is mid-way up the visible plug.
        # Extrapolating a fitted line to the tip instead amplifies the slope's
        # scatter ~10x.
        if symmetric:
            check_one_plug(centres, inl)
        shift_p = _shift_line(centres[inl, 0])
        ang = float(np.degrees(np.arctan(edge_slope(pts))))
    except EdgeError as e:
        raise EdgeError(f"plug edges: {e}") from None
    # Opening rows below the plug (it hides the far part of the opening).
    s_v0, s_v1 = max(opening.v_top, plug.v_bottom + ROW_GAP_PX), opening.v_bottom - 1
    try:
        # Each rim's trimmed mean; the opening's shift is their mean (one rim
        # alone where the other shows no contrast: the two-camera paper's single reference
        # line, section 4).
        sides, rims = [], [float("nan"), float("nan")]
        for side, pts_s in enumerate(opening_side_points(img, opening, s_v0, s_v1, OPENING_MARGIN_PX)):
            try:
                inner_px = inner.bounds(pts_s[:, 1])[side] - opening.bounds(pts_s[:, 1])[side]
                sides.append(rim_offset(pts_s, np.nan_to_num(inner_px), 2))
                rims[side] = sides[-1].b
            except EdgeError:
                continue
        if not sides:
            raise EdgeError("neither rim has 2 consistent edge points")
    except EdgeError as e:
        raise EdgeError(f"opening edges: {e}") from None
    res_s = Line(0.0, float(np.mean([r.b for r in sides])), float(np.sqrt(np.mean([r.rms**2 for r in sides]))),
                 sum(r.n for r in sides))
    plug_shift = shift_p.b + (uv_tip[0] - uv_aligned[0])
    sock_shift = res_s.b
    n = shift_p.n + res_s.n
    rms = float(np.sqrt((shift_p.rms**2 + res_s.rms**2) / 2))
    return ViewMeasurement(float(plug_shift - sock_shift), ang, n, rms, time.perf_counter() - t0,
                           float(plug_shift), float(sock_shift), (float(rims[0]), float(rims[1])))


def rim_dx(meas: list[list[ViewMeasurement]]) -> np.ndarray:
    """Each camera's Delta X_i through each rim from several acquisitions of
    the same scene (``meas[k][i]``: acquisition k, camera i; the two-camera paper
    averages three): the plug's shifts averaged, minus each rim's mean over
    the acquisitions that found it; (camera, rim) px, NaN for a rim none
    found."""
    if not meas:
        raise ValueError("rim_dx: no acquisitions")
    out = []
    for views in zip(*meas):
        rims = np.array([v.rim_shifts_px for v in views], float)
        found = ~np.isnan(rims).all(axis=0)
        rim_mean = np.full(2, np.nan)
        rim_mean[found] = np.nanmean(rims[:, found], axis=0)
        out.append(np.mean([v.plug_shift_px for v in views]) - rim_mean)
    return np.array(out)


def pooled_dx(meas: list[list[ViewMeasurement]], zero_px: np.ndarray | None = None) -> np.ndarray:
    """Each camera's Delta X_i from several acquisitions (`rim_dx`): the mean
    over the rims found of each rim's Delta X_i, less its taught zero
    ``zero_px`` ((camera, rim) px; none: 0). An acquisition that lost one
    rim must not stand for the opening with the other alone: HDMI's two
    rims show 1.1 and 1.6 px inside the drawn rims in camera 1, so without
    the rims' own zeros either one alone is ~1.4 px off the opening's
    centre, their mean is not."""
    d = rim_dx(meas) - (0.0 if zero_px is None else np.asarray(zero_px, float))
    if np.isnan(d).all(axis=1).any():
        raise ValueError("pooled_dx: no acquisition found a rim")
    return np.nanmean(d, axis=1)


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
                      spec: ConnectorSpec, G: np.ndarray | None = None, zero: TaughtZero | None = None,
                      visible_mm=PLUG_VISIBLE_MM) -> ApproachEstimate:
    """The approach step from one or more acquisitions (``images[k][i]``:
    acquisition k, camera i), averaged (the two-camera paper used three) over those in
    which both cameras' edges were measured.

    ``X_WT``: the tool (plug tip) pose from the robot's kinematics; ``X_Ws``:
    the coarse socket pose; ``G`` and the socket type's taught ``zero`` from
    `calibrate stereo` (default: the drawing's G, no offsets). Never raises
    on bad images: the reason is returned and no correction is proposed.
    """
    t0 = time.perf_counter()
    meas, reasons = [], []
    for acq in images:
        if len(acq) != len(cams):
            return ApproachEstimate(None, None, False, 0.0, failure=f"{len(acq)} images for {len(cams)} cameras",
                                    time_s=time.perf_counter() - t0)
        try:
            views = []
            for i, (img, cam, vis) in enumerate(zip(acq, cams, visible_mm)):
                try:
                    views.append(measure_view(img, cam, X_WT, X_Ws, spec, vis))
                except EdgeError as e:
                    raise EdgeError(f"camera {i + 1}: {e}") from None
            meas.append(views)
        except EdgeError as e:
            # An acquisition with an unusable frame is left out of the mean;
            # the look fails only when none is usable.
            reasons.append(str(e))
    if not meas:
        return ApproachEstimate(None, None, False, 0.0, failure=f"no edge: {reasons[0]}",
                                time_s=time.perf_counter() - t0)
    return estimate_from_views(meas, cams, X_WT, spec, G, zero, t0)


def estimate_from_views(meas: list[list[ViewMeasurement]], cams: list[MonoCamera], X_WT: np.ndarray,
                        spec: ConnectorSpec, G: np.ndarray | None = None, zero: TaughtZero | None = None,
                        t0: float | None = None) -> ApproachEstimate:
    """E, inclination, decision and confidence from the views already measured
    (``meas[k][i]``: acquisition k, camera i), the second half of
    `approach_estimate`; ``t0``: when the processing began (default now)."""
    t0 = time.perf_counter() if t0 is None else t0
    G = nominal_G(cams, X_WT) if G is None else np.asarray(G, float)
    dx = dx_pooled = pooled_dx(meas)
    ang = np.array([[m.plug_angle_deg for m in acq] for acq in meas]).mean(axis=0)
    if zero is not None:
        dx = pooled_dx(meas, zero.offset_at(np.array([view_yaw_deg(cam, X_WT) for cam in cams])))
        ang = ang - np.asarray(zero.angle_deg, float)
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
                            [m for acq in meas for m in acq], time.perf_counter() - t0, dx_pooled)


def socket_frame_error(E_W: np.ndarray, X_Ws: np.ndarray) -> np.ndarray:
    """E in the socket's x, y (m): the components the capture range is given in."""
    return (X_Ws[:3, :3].T @ np.r_[E_W, 0.0])[:2]


def shift_pose(X: np.ndarray, d_W: np.ndarray) -> np.ndarray:
    """``X`` translated by a horizontal world displacement ``d_W`` (2,)."""
    return make_pose(p=np.r_[d_W, 0.0]) @ X

