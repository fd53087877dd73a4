"""What the images measure in the approach phase of "An integrated
vision-force system for peg-in-hole assembly operations" (the two-camera
paper), on the cell's two fixed monochrome cameras.

Contract: pure functions of the images, the drawing's predictions
(`vfi.perception.approach_model`) and a calibration; no simulator, no state.
Per camera (section 4, Fig. 4): in the windows the drawing predicts, the 3x3
vertical-edge kernel, subpixel edge points and robust shifts against the
drawn edges. `measure_view` gives Delta X_i (pixels): the plug's shift minus
the opening's, each against where the drawing puts it, so perspective and
the plugs' asymmetric outlines (the RJ45 latch) cancel; it raises EdgeError
with the reason where an edge cannot be measured. `rim_dx` and `pooled_dx`
pool several acquisitions per rim, less a `TaughtZero`;
`estimate_from_views` turns the two offsets through a calibration G
(pixels per metre, one row per camera) into the error E in the panel plane,
the vector sum of the two components (section 3) without assuming exactly
perpendicular cameras; `approach_estimate` does both and never raises on bad
images (the reason is returned). The module's constants tune the
measurement only, never the drawing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from vfi.connectors import ConnectorSpec
from vfi.geometry import make_pose
from vfi.perception.approach_model import (
    REFERENCE_MM_PER_PX,
    MonoCamera,
    Outline,
    nominal_G,
    opening_outline,
    plug_outline,
    tilt_from_angles,
    view_yaw_deg,
)
from vfi.perception.approach_yaw import YawMeasurement, socket_yaw
from vfi.perception.edges import EdgeError, Line, check_frame, edge_response

PLUG_VISIBLE_MM = (9.0, 8.0)
"""Length of the plug above its tip drawn for each camera (mm): what it sees
below the fingers and the overmold. Rows beyond what a camera sees give no
width-matched pair and drop out; too short a window leaves few rows, and the
shift's accuracy goes with 1/sqrt(N), as the paper says."""
PLUG_MARGIN_PX = 7
"""Half-width of a plug edge window across the edge: the grasp error the step
must catch (up to 1.5 mm, ~5 px at 0.31 mm/px) plus the robot's."""
OPENING_MARGIN_PX = 3
"""Half-width of an opening rim window: the coarse (wrist) pose error (~1 mm)."""
OPENING_SEARCH_MM = 4.5
"""How far from the coarse pose a first look that finds no opening looks for
it, each way in the socket plane (mm): a wrist camera knocked by 1 mm / 0.5
deg after its hand-eye calibration puts the coarse pose up to 3 mm off, where the
rim windows (`OPENING_MARGIN_PX`) hold no edge; a neighbouring port's rim
lies about 10 mm beyond the target's."""
OPENING_SEARCH_STEP_MM = 1.5
"""The search's grid step (mm): under twice a rim window's half-width
(3 px, ~0.9 mm), so at some node the opening lies inside the windows."""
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
the plug, camera 2 may see only a few rows against the panel; fewer than 4
rows let a wrong pair pass for the plug."""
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
rather than the same edges on a face boundary (HDMI's bevels, ~3 px)."""
STRONGER_PAIR_RATIO = 2.0
"""In a view across the wide side, a width-matched pair whose weaker edge is
this many times stronger than the nearest-width pair's weaker edge is taken
instead (see `plug_centre_points`)."""
SYMMETRIC_MIN_WIDTH = 0.8
"""Narrowest plug edge pair, as a fraction of the drawn width, in a view
across the plug's wide side (HDMI's lit face to camera 2: 0.86)."""


@dataclass(frozen=True)
class Tolerances:
    """The geometric windows and tolerances above in one camera's pixels.

    The ``*_PX`` constants that stand for lengths on the part (margins,
    gaps, bevel widths, width tolerances) are given at the framing they were
    tuned at (`REFERENCE_MM_PER_PX`) and scale with the camera's
    ``mm_per_px``; the trims stand for the edge points' noise, which is a
    fraction of a pixel at any framing, and stay in pixels."""

    plug_margin: int = PLUG_MARGIN_PX
    opening_margin: int = OPENING_MARGIN_PX
    row_gap: int = ROW_GAP_PX
    inset: int = PLUG_INSET_PX
    width: float = WIDTH_TOL_PX
    ambiguous_group: float = AMBIGUOUS_GROUP_PX

    @classmethod
    def of(cls, cam: MonoCamera) -> Tolerances:
        k = REFERENCE_MM_PER_PX / cam.mm_per_px
        if abs(k - 1) < 1e-9:
            return cls()
        return cls(round(PLUG_MARGIN_PX * k), round(OPENING_MARGIN_PX * k), round(ROW_GAP_PX * k),
                   round(PLUG_INSET_PX * k), WIDTH_TOL_PX * k, AMBIGUOUS_GROUP_PX * k)


REFERENCE_TOLERANCES = Tolerances()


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
    rim_slopes: tuple[tuple[float, float, int], ...] = ()
    """Per rim (image left, right): its points' du/dv against the drawn rim,
    that slope's standard error and the rows (`rim_slope`; (NaN, NaN, 0)
    where the rim showed no contrast), for `vfi.perception.approach_yaw`."""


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
    yaw: YawMeasurement | None = None
    """The socket's yaw against the coarse pose from the rims' slopes
    (`vfi.perception.approach_yaw.socket_yaw`)."""


@dataclass(frozen=True)
class TaughtZero:
    """What `calibrate stereo` taught for one socket type: each camera's
    Delta X_i at zero error through each rim of the opening (image left,
    right), as a line in the plug's yaw in that camera's view
    (`view_yaw_deg`), and the plug edges' image-angle zero. The zero is a
    line in the yaw because it moves with the panel's yaw more than it
    scatters at one yaw. Each rim has its own zero because the rims' found
    edges stand at different depths of their chamfers, so a look that finds
    one rim only is not off by half their difference."""

    offset_px: np.ndarray
    """Delta X_i at view yaw 0, per camera and rim ((2, 2) px; a (2,) value,
    one per camera as older files hold, stands for both rims)."""
    slope_px_per_deg: np.ndarray
    """Its change per degree of view yaw, per camera and rim ((2, 2) px/deg; (2,) as above)."""
    angle_deg: np.ndarray
    """The plug edges' image angle (measured minus drawn) at zero tilt, per camera (deg)."""
    scatter_px: np.ndarray | None = None
    """How far the teaching episodes' Delta X_i scattered about the zero, per
    camera and rim ((2, 2) px standard deviation; NaN for a rim no episode
    saw; None in files taught before it was recorded)."""

    def __post_init__(self):
        for name in ("offset_px", "slope_px_per_deg", *(("scatter_px",) if self.scatter_px is not None else ())):
            v = np.asarray(getattr(self, name), float)
            if v.shape == (2,):
                v = np.repeat(v[:, None], 2, axis=1)
            if v.shape != (2, 2):
                raise ValueError(f"TaughtZero.{name} must be (2, 2) (camera, rim) or (2,), got {v.shape}")
            object.__setattr__(self, name, v)

    def scatter_mm(self, G: np.ndarray) -> float | None:
        """The zero's scatter in the panel plane: the largest over cameras and
        rims of ``scatter_px`` times the camera's factor (1 / |G row|), in mm
        (None where no scatter was recorded or no rim was seen)."""
        if self.scatter_px is None or not np.isfinite(self.scatter_px).any():
            return None
        factor_mm = 1e3 / np.linalg.norm(np.asarray(G, float), axis=1)
        return float(np.nanmax(self.scatter_px * factor_mm[:, None]))

    def offset_at(self, yaw_deg: np.ndarray) -> np.ndarray:
        """The zero at each camera's view yaw: (camera, rim) px."""
        return self.offset_px + self.slope_px_per_deg * np.asarray(yaw_deg, float)[:, None]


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
                       lit_face: bool, parts=(), strongest: bool = False,
                       tol: Tolerances = REFERENCE_TOLERANCES) -> np.ndarray:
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
    taken instead: a dark band of the panel beside the plug and a bevel
    boundary can make a weaker pair of the drawn width off the silhouette.

    ``parts``: outlines of single boxes of the plug whose own pairs count too,
    against their own drawn edges (HDMI's flat end, 2.7 of its 4.45 mm, is
    lit where its bevel merges with the panel; a dark panel feature beside
    the flat end and the bevel's start give a silhouette-wide pair one bevel
    off, which the flat end's pairs outvote in the shift's inliers).
    """
    inset = tol.inset if lit_face else 0
    out = []
    vg = _rows(v0, v1)
    part_bounds = [dict(zip(vg, zip(*o.bounds(vg)))) for o in parts]
    for vv, ul, ur, uu, mm in _row_candidates(img, outline, v0, v1, margin + inset):
        w = ur - ul
        for k, pb in enumerate(part_bounds):
            bl, br = pb.get(vv, (np.nan, np.nan))
            wb = br - bl
            if np.isfinite(wb) and wb >= PART_MIN_FRAC * w and abs(wb - w) > tol.width:
                ij = _width_matched_pair(uu[np.abs(uu - bl) <= margin], uu[np.abs(uu - br) <= margin],
                                         wb, wb - tol.width, width_tol=tol.width)
                if ij is not None:
                    out += [(ij[0] - bl, vv, 2 + 2 * k), (ij[1] - br, vv, 3 + 2 * k)]
        il = (uu >= ul - margin) & (uu <= ul + margin + inset)
        ir = (uu <= ur + margin) & (uu >= ur - margin - inset)
        ij = _width_matched_pair(uu[il], uu[ir], w, SYMMETRIC_MIN_WIDTH * w if lit_face else w - tol.width,
                                 (mm[il], mm[ir]) if strongest else None, tol.width)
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
    2k + 1 are pair k's left and right). Where the found edges stand closer
    together than the drawn silhouette, per-edge residuals trimmed as one
    pool keep one side or the other from look to look and the shift jumps
    by the gap; a pair's centre does not see the width."""
    out = []
    for k in np.unique(points[:, 2] // 2):
        left = {v: u for u, v, e in points if e == 2 * k}
        right = {v: u for u, v, e in points if e == 2 * k + 1}
        out += [(0.5 * (left[v] + right[v]), v, k) for v in sorted(set(left) & set(right))]
    return np.array(out, float).reshape(-1, 3)


def check_one_plug(centres: np.ndarray, inliers: np.ndarray, trim_px: float = PLUG_TRIM_PX,
                   group_px: float = AMBIGUOUS_GROUP_PX) -> None:
    """Raise EdgeError where the pairs' centres (a view across the wide
    side) fall into two groups a plug part apart, the second with at least
    AMBIGUOUS_GROUP_FRAC of the inliers' rows: which one is the plug is then
    a guess, and a wrong guess puts E a plug part off."""
    if inliers.all():
        return
    rest, k, n2 = _densest_window(centres[~inliers, 0], trim_px)
    n_in = int(inliers.sum())
    off = float(np.median(rest[k:k + n2]) - np.mean(centres[inliers, 0]))
    if n2 >= max(MIN_PLUG_ROWS, AMBIGUOUS_GROUP_FRAC * n_in) and abs(off) > group_px:
        raise EdgeError(f"two plug edge pair groups {off:+.1f} px apart ({n_in} and {n2} rows)")


def edge_slope(points: np.ndarray) -> float:
    """The plug edges' slope du/dv against the drawing: the Theil-Sen median
    of the slopes between points of the same edge (``points[:, 2]``). A side
    whose found edge steps part-way up (RJ45's side face standing in for the
    silhouette above its latch) tilts a least-squares line through all
    points; within-edge pairs across the step are a minority, so their
    median keeps the plug's tilt, and a tilted plug's ends still count
    (unlike the shift's inliers)."""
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
                        mag: tuple[np.ndarray, np.ndarray] | None = None,
                        width_tol: float = WIDTH_TOL_PX) -> tuple[float, float] | None:
    """The (left, right) peaks whose separation is nearest ``w``, between
    ``w_min`` and w + ``width_tol``, or with their responses ``mag`` the pair
    whose weaker edge is strongest; None if there is none."""
    if not len(cl) or not len(cr):
        return None
    sep = cr[None, :] - cl[:, None]
    ok = (sep >= w_min) & (sep <= w + width_tol)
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
                        margin: int, width_tol: float = WIDTH_TOL_PX) -> tuple[np.ndarray, np.ndarray]:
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
            sep = np.where(sep <= ur - ul + width_tol, sep, -np.inf)
            i, j = np.unravel_index(np.argmax(sep), sep.shape)
            if np.isfinite(sep[i, j]):
                pl.append((cl[i] - ul, vv))
                pr.append((cr[j] - ur, vv))
        elif len(cl):
            pl.append((cl.min() - ul, vv))
        elif len(cr):
            pr.append((cr.max() - ur, vv))
    return np.array(pl).reshape(-1, 2), np.array(pr).reshape(-1, 2)


RIM_SLOPE_TRIM_PX = 0.6
"""Residuals kept about a rim's shift for its slope (px)."""
MIN_RIM_SLOPE_ROWS = 16
"""Fewest rows for a rim's slope."""


def rim_slope(points: np.ndarray, trim_px: float = RIM_SLOPE_TRIM_PX) -> tuple[float, float, int]:
    """A rim's residuals' slope du/dv against the drawn rim (the drawing's
    rim turned by the socket's yaw error shows as a slope), its standard
    error and the rows used: Theil-Sen over the rim's points, then least
    squares on those within ``trim_px`` of that line (rows where the
    chamfer's inner edge stood in for the rim drop out); (NaN, NaN, n)
    with fewer than MIN_RIM_SLOPE_ROWS rows."""
    d, v = points[:, 0], points[:, 1]
    if len(v) < MIN_RIM_SLOPE_ROWS or np.ptp(v) < MIN_RIM_SLOPE_ROWS - 1:
        return float("nan"), float("nan"), int(len(v))
    i, j = np.triu_indices(len(v), 1)
    ok = v[j] != v[i]
    m = float(np.median((d[j] - d[i])[ok] / (v[j] - v[i])[ok]))
    c = float(np.median(d - m * v))
    inl = np.abs(d - (m * v + c)) <= trim_px
    if inl.sum() < MIN_RIM_SLOPE_ROWS:
        return float("nan"), float("nan"), int(inl.sum())
    vv, dd = v[inl], d[inl]
    A = np.column_stack([vv - vv.mean(), np.ones(len(vv))])
    (m, c), *_ = np.linalg.lstsq(A, dd, rcond=None)
    res = dd - A @ np.array([m, c])
    se = float(np.sqrt(max(np.sum(res**2) / max(len(vv) - 2, 1), 1e-4) / np.sum((vv - vv.mean()) ** 2)))
    return float(m), se, int(len(vv))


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
    tol = Tolerances.of(cam)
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
            pts = plug_centre_points(img, plug, plug.v_top + 1, plug.v_bottom - 1, tol.plug_margin, lit_face, parts,
                                     strongest=symmetric, tol=tol)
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
        # scatter.
        if symmetric:
            check_one_plug(centres, inl, group_px=tol.ambiguous_group)
        shift_p = _shift_line(centres[inl, 0])
        ang = float(np.degrees(np.arctan(edge_slope(pts))))
    except EdgeError as e:
        raise EdgeError(f"plug edges: {e}") from None
    # Opening rows below the plug (it hides the far part of the opening).
    s_v0, s_v1 = max(opening.v_top, plug.v_bottom + tol.row_gap), opening.v_bottom - 1
    try:
        # Each rim's trimmed mean; the opening's shift is their mean (one rim
        # alone where the other shows no contrast: the two-camera paper's single reference
        # line, section 4).
        sides, rims = [], [float("nan"), float("nan")]
        slopes = [(float("nan"), float("nan"), 0)] * 2
        for side, pts_s in enumerate(opening_side_points(img, opening, s_v0, s_v1, tol.opening_margin, tol.width)):
            try:
                inner_px = inner.bounds(pts_s[:, 1])[side] - opening.bounds(pts_s[:, 1])[side]
                sides.append(rim_offset(pts_s, np.nan_to_num(inner_px), 2))
                rims[side] = sides[-1].b
                slopes[side] = rim_slope(pts_s)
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
                           float(plug_shift), float(sock_shift), (float(rims[0]), float(rims[1])), tuple(slopes))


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
    rim must not stand for the opening with the other alone: the rims'
    found edges stand at different depths of their chamfers, so without
    the rims' own zeros either one alone is off the opening's centre."""
    d = rim_dx(meas) - (0.0 if zero_px is None else np.asarray(zero_px, float))
    if np.isnan(d).all(axis=1).any():
        raise ValueError("pooled_dx: no acquisition found a rim")
    return np.nanmean(d, axis=1)


def most_edge_points(half: float, step: float, measure, near_frac: float = 1.0) -> tuple[np.ndarray | None, object]:
    """Over the square grid of ``step`` within ``half`` each way, the node
    (2,) at which ``measure(node)`` -> (edge points, what it measured) finds
    the most edge points, and what it measured there; nodes where it raises
    EdgeError are passed over ((None, None) where every node does). With
    ``near_frac`` < 1, of the nodes with at least that fraction of the most
    points the one nearest the grid's centre is taken (the drawing as the
    prior: a neighbouring port's edges can hold as many points a port
    away). The search of `find_opening` and of the stereo calibration's
    image shift."""
    found = []
    g = np.arange(-half, half + 1e-9, step)
    for du in g:
        for dv in g:
            node = np.array([du, dv])
            try:
                n, out = measure(node)
            except EdgeError:
                continue
            found.append((n, node, out))
    if not found:
        return None, None
    most = max(n for n, _, _ in found)
    if near_frac >= 1.0:
        _, node, out = next(f for f in found if f[0] == most)
    else:
        _, node, out = min((f for f in found if f[0] >= near_frac * most), key=lambda f: float(np.hypot(*f[1])))
    return node, out


def find_opening(acq: list[np.ndarray], cams: list[MonoCamera], X_WT: np.ndarray, X_Ws: np.ndarray,
                 spec: ConnectorSpec, visible_mm=PLUG_VISIBLE_MM, search_mm: float = OPENING_SEARCH_MM,
                 step_mm: float = OPENING_SEARCH_STEP_MM) -> np.ndarray | None:
    """The socket pose to draw the opening's windows at when the coarse pose
    ``X_Ws`` puts them where no rim is: ``X_Ws`` moved in its own x-y plane
    over a grid of ``step_mm`` within ``search_mm``, and the node at which
    every camera of the acquisition ``acq`` measures the plug and the opening
    with the most edge points (None where no node does). Delta X_i is the
    plug's shift against the opening's, both drawn from the same pose, so a
    measurement at the node found is the plug against the opening the
    cameras see."""
    def measure(node_mm):
        X = X_Ws @ make_pose(p=np.array([node_mm[0] * 1e-3, node_mm[1] * 1e-3, 0.0]))
        return sum(measure_view(img, cam, X_WT, X, spec, vis).n_points for img, cam, vis in zip(acq, cams, visible_mm)), X

    return most_edge_points(search_mm, step_mm, measure)[1]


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
    est = estimate_from_views(meas, cams, X_WT, spec, G, zero, t0)
    est.yaw = socket_yaw(meas, cams, X_Ws, spec)
    return est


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
