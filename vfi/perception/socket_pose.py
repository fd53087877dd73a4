"""Zhang et al. (III-A, III-B, Algorithm 1): the 6-D pose of a detected socket
from one wrist RGB-D frame.

Stages, each a pure function of arrays (timed, with a failure reason when the
input cannot give a pose):

1. position (eq. 1-2): box centre, hole-filling filter on the depth, depth as
   the mean of randomly selected pixels in the box, back-projection by K^-1;
2. roll/pitch: point cloud of the face around the socket, RANSAC plane
   filter, PCA normal;
3. yaw: crop, x4 super-resolution, rectification to the front view by the
   warp of eq. 3-4 built from roll/pitch, grey + Gaussian blur + inverse
   binary threshold + contour, minimum-area rectangle angle; the <180 deg
   uncertainty assumption picks the rectangle's direction;
4. world pose (eq. 5): forward kinematics x hand-eye x camera pose.

Frames: C is the wrist camera (OpenCV axes), s the socket (origin at the
centre of the opening on the face, z out of the face, x along the long side).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from vfi.geometry import R_to_euler_xyz, backproject, make_pose, rot_x, rot_z
from vfi.perception.superres import upscale


class PoseEstimationError(ValueError):
    """A stage cannot produce a pose from its input (``stage``: ``reason``)."""

    def __init__(self, stage: str, reason: str):
        super().__init__(f"{stage}: {reason}")
        self.stage, self.reason = stage, reason


@dataclass(frozen=True)
class PoseOptions:
    """Switches of the pipeline (the ablations of issue 4)."""

    superres: str = "espcn"
    """Upscaling of the yaw crop: espcn, bicubic or none."""
    ransac: bool = True
    """RANSAC plane filter before the PCA normal (off: PCA on every point)."""
    hole_filling: bool = True
    """Hole-filling filter on the depth before the box mean (off: the valid
    pixels in the box only)."""
    centre: str = "contour"
    """Socket centre: ``box`` (eq. 1, the box centre) or ``contour`` (eq. 1's
    centre refined to the centre of the minimum-area rectangle found by the
    yaw step, on the fitted face plane, less the drawing's offset of that
    centre from the socket origin). The detector's boxes are off by 1-2 px;
    the rectangle is not."""
    depth_samples: int = 200
    """Randomly selected pixels averaged for the socket depth (eq. 2)."""
    plane_margin: float = 1.0
    """Point-cloud crop: the box grown on every side by this many box sizes."""
    ransac_threshold: float = 0.0015
    """RANSAC inlier distance along the optical axis (m)."""
    max_plane_points: int = 800
    """Points kept (randomly) for the plane fit."""
    yaw_max_spread_deg: float = 1.2
    """Yaw check: the most the two long sides' line fits may disagree (deg;
    chosen on development seeds, docs/socket_pose.md)."""
    yaw_max_aspect_error: float = 0.10
    """Yaw check: the most the rectangle's aspect may be off the drawing's
    (:attr:`PoseEstimate.aspect_error`; chosen with the spread's)."""


@dataclass
class PoseEstimate:
    """Result of :func:`estimate_socket_pose`."""

    X_Cs: np.ndarray | None
    """Socket pose in the camera frame, or None on failure."""
    failure: str | None = None
    """``stage:reason`` when no pose could be estimated."""
    stage_s: dict[str, float] = field(default_factory=dict)
    """Wall-clock time of each stage (s): position, plane, superres, yaw."""
    abg_C: tuple[float, float, float] | None = None
    """Roll, pitch, yaw (rad) of the socket relative to the fronto-parallel
    frame rot_x(pi) (socket z towards the camera, x along the camera x)."""
    n_plane_points: int = 0
    n_plane_inliers: int = 0
    opening_wh_m: tuple[float, float] | None = None
    """Long and short side of the yaw step's minimum-area rectangle on the
    face (m): the size of the opening's outline, to check against the
    drawing; None when the outline runs out of the front view (a dark shell
    as dark as the opening: no size to read)."""
    side_spread_deg: float | None = None
    """Angle between the line fits to the rectangle's two long sides (deg;
    90 when a side has too few points): parallel on the drawing."""
    aspect_error: float | None = None
    """The rectangle's aspect against the drawing's with the outline's
    uniform growth taken out (blur and threshold widen every side alike, by
    0.3-1 mm): (long - short side) less the drawing's, over the drawing's
    short side. None when no drawing was given or the outline is not closed."""
    yaw_score: float = 0.0
    """The worst of the yaw checks as a fraction of its threshold
    (:func:`yaw_check`): above 1 the yaw is flagged."""

    @property
    def yaw_unreliable(self) -> bool:
        """The pipeline's own doubt about its yaw: a check over its threshold."""
        return self.yaw_score > 1.0

    @property
    def t_s(self) -> float:
        return float(sum(self.stage_s.values()))


def _check_box(box, shape) -> tuple[int, int, int, int]:
    b = np.asarray(box, float)
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise PoseEstimationError("position", "bad_box")
    u0, v0 = int(np.floor(max(b[0], 0))), int(np.floor(max(b[1], 0)))
    u1, v1 = int(np.ceil(min(b[2], shape[1]))), int(np.ceil(min(b[3], shape[0])))
    if u1 - u0 < 2 or v1 - v0 < 2:
        raise PoseEstimationError("position", "empty_box")
    return u0, v0, u1, v1


def fill_depth_holes(depth: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """Hole-filling filter f_hf (Zhang et al., III-A): inpaint the pixels of
    ``holes`` (invalid depth and the socket's own opening) from the valid
    depth around them (OpenCV Navier-Stokes inpainting; Telea returns garbage
    on float depth in OpenCV 5.1)."""
    if np.all(holes):
        raise PoseEstimationError("position", "no_valid_depth")
    return cv2.inpaint(depth.astype(np.float32), holes.astype(np.uint8), 3, cv2.INPAINT_NS)


def socket_position(depth: np.ndarray, box, K: np.ndarray, rng: np.random.Generator, hole_filling: bool = True,
                    n_samples: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1-2: (pixel centre (u, v), p_C of the box centre on the face).

    With hole filling, the invalid pixels and the box itself (the opening:
    the socket's own hole in the face) are filled from the face around it
    before the random pixels are averaged; without it only the valid pixels
    inside the box are averaged."""
    u0, v0, u1, v1 = _check_box(box, depth.shape)
    uv = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])  # eq. 1
    if hole_filling:
        pad = max(u1 - u0, v1 - v0)
        a0, b0 = max(u0 - pad, 0), max(v0 - pad, 0)
        a1, b1 = min(u1 + pad, depth.shape[1]), min(v1 + pad, depth.shape[0])
        roi = depth[b0:b1, a0:a1]
        holes = roi <= 0
        holes[v0 - b0:v1 - b0, u0 - a0:u1 - a0] = True
        vals = fill_depth_holes(roi, holes)[v0 - b0:v1 - b0, u0 - a0:u1 - a0].ravel()
    else:
        vals = depth[v0:v1, u0:u1].ravel()
        vals = vals[vals > 0]
        if vals.size == 0:
            raise PoseEstimationError("position", "no_valid_depth")
    z = float(np.mean(vals[rng.integers(vals.size, size=n_samples)]))
    return uv, backproject(K, uv[None], np.array([z]))[0]  # eq. 2


def face_normal(depth: np.ndarray, K: np.ndarray, box, rng: np.random.Generator, ransac: bool = True,
                margin: float = 1.0, threshold: float = 0.0015, max_points: int = 1500) -> tuple[np.ndarray, int, int]:
    """Roll/pitch step (Algorithm 1, lines 1-4): the face normal n_C (unit,
    towards the camera) from the valid depth around the socket, with the
    number of points and of RANSAC inliers."""
    import sklearn
    from sklearn.decomposition import PCA
    from sklearn.linear_model import LinearRegression, RANSACRegressor

    u0, v0, u1, v1 = _check_box(box, depth.shape)
    g = int(np.ceil(margin * max(u1 - u0, v1 - v0)))
    a0, b0 = max(u0 - g, 0), max(v0 - g, 0)
    a1, b1 = min(u1 + g, depth.shape[1]), min(v1 + g, depth.shape[0])
    d = depth[b0:b1, a0:a1]
    vv, uu = np.nonzero(d > 0)
    if uu.size < 30:
        raise PoseEstimationError("plane", "too_few_depth_points")
    if uu.size > max_points:
        keep = rng.choice(uu.size, max_points, replace=False)
        uu, vv = uu[keep], vv[keep]
    X = backproject(K, np.c_[uu + a0, vv + b0].astype(float), d[vv, uu])
    inl = np.ones(len(X), bool)
    # The points are finite by construction: skip sklearn's input checks (half its run time here).
    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        if ransac:
            # The plane function z = a x + b y + c; RANSAC keeps the face (Zhang et al., III-B-1).
            r = RANSACRegressor(LinearRegression(), residual_threshold=threshold, max_trials=60,
                                random_state=int(rng.integers(2**31)))
            try:
                r.fit(X[:, :2], X[:, 2])
            except ValueError:
                raise PoseEstimationError("plane", "ransac_no_consensus") from None
            inl = r.inlier_mask_
            if inl.sum() < 30:
                raise PoseEstimationError("plane", "ransac_no_consensus")
        n = PCA(3).fit(X[inl]).components_[2]
    n = n if n[2] < 0 else -n
    return n / np.linalg.norm(n), int(len(X)), int(inl.sum())


def front_frame(n_C: np.ndarray) -> np.ndarray:
    """R_CF of the face frame F: z_F = n (towards the camera), x_F the camera
    x projected on the face. Yaw is measured about z_F from x_F."""
    x = np.array([1.0, 0.0, 0.0]) - n_C[0] * n_C
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n_C, x), n_C])


def front_warp(K_img: np.ndarray, R_CF: np.ndarray, p_Cs: np.ndarray, res: float, size: int) -> np.ndarray:
    """Eq. 3-4, ^F M^C = P T R_beta R_alpha restricted to the face plane: the
    homography from front-view pixels (``res`` m per pixel, ``size`` square,
    centred on p_Cs, x_F right and y_F up) to the pixels of an image with
    intrinsics ``K_img`` (P: the camera's projection; T: the translation to
    the socket; R: the roll/pitch rotation)."""
    c = (size - 1) / 2
    A = np.array([[res, 0, -c * res], [0, -res, c * res], [0, 0, 1]])
    return K_img @ np.column_stack([R_CF[:, 0], R_CF[:, 1], p_Cs]) @ A


def crop_intrinsics(K: np.ndarray, u0: int, v0: int, scale: int) -> np.ndarray:
    """Intrinsics of the crop starting at (u0, v0), upscaled by ``scale``
    (pixel centres: ``scale`` x ``scale`` new pixels cover one old pixel)."""
    Kc = np.array(K, float)
    Kc[:2] *= scale
    Kc[0, 2] = scale * (K[0, 2] - u0) + (scale - 1) / 2
    Kc[1, 2] = scale * (K[1, 2] - v0) + (scale - 1) / 2
    return Kc


def rect_yaw(front_grey: np.ndarray, res: float, gamma_ref: float = 0.0, min_feature: float = 6e-4,
             face_margin: int = 25) -> tuple[float, np.ndarray, tuple, float]:
    """Yaw step (Algorithm 1, line 9) on the front view (``res`` m per pixel):
    Gaussian blur, inverse binary threshold, the contour at the view centre,
    its minimum-area rectangle. Returns (gamma in (gamma_ref - 90,
    gamma_ref + 90] deg, in rad, y up), the rectangle centre (px), the
    rectangle and the angle (rad) between the two long sides' line fits
    (:func:`refine_long_side`). The long side is the socket x axis; of its two directions the
    one within 90 deg of ``gamma_ref`` is taken (Zhang et al.: orientation
    uncertainty below 180 deg).

    The binary image is inverted about the face: a pixel is 'not face' when it
    differs from the face's grey (the median of the view's border) by more
    than ``face_margin``, so the opening's outline on the face is what is
    traced, walls and chamfers seen through it included; an opening by
    ``min_feature`` (m) removes slivers thinner than that."""
    k = max(3, int(round(front_grey.shape[0] / 60)) * 2 + 1)
    g = cv2.GaussianBlur(front_grey, (k, k), 0)
    border = np.concatenate([g[0], g[-1], g[:, 0], g[:, -1]])
    dev = cv2.absdiff(g, np.full_like(g, int(np.median(border))))
    _, bw = cv2.threshold(dev, face_margin, 255, cv2.THRESH_BINARY)
    m = max(1, int(round(min_feature / res)))
    bw = cv2.morphologyEx(bw, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (m, m)))
    contours, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = ((front_grey.shape[1] - 1) / 2, (front_grey.shape[0] - 1) / 2)
    cands = [ct for ct in contours if cv2.contourArea(ct) >= 0.01 * front_grey.size]
    if not cands:
        raise PoseEstimationError("yaw", "no_contour")
    best = max(cands, key=lambda ct: cv2.pointPolygonTest(ct, c, True))
    if cv2.pointPolygonTest(best, c, True) < -0.1 * front_grey.shape[0]:
        raise PoseEstimationError("yaw", "no_contour_at_socket")
    rect = cv2.minAreaRect(best)
    theta, spread = refine_long_side(best[:, 0, :].astype(float), rect, max(2.0, min_feature / res / 2))
    gamma = -theta  # image v is down, y_F up
    gamma = gamma_ref + (gamma - gamma_ref + np.pi / 2) % np.pi - np.pi / 2
    return gamma, np.array(rect[0]), rect, spread


def refine_long_side(pts: np.ndarray, rect: tuple, band: float, iters: int = 4) -> tuple[float, float]:
    """Angle (image axes) of the rectangle's long sides refined by robust line
    fits (cv2.fitLine, Huber) to the contour points along each of them,
    re-selected around the fitted line each pass; the side with more support
    weighs more. minAreaRect alone tilts when a corner of the outline is
    missing (a wall as bright as the face seen through the opening); the
    straight parts of the sides do not. Returns (angle, spread): spread is
    the angle (rad) between the two sides' fits, which are parallel on the
    drawing (pi / 2, the most two lines can, when a side has too few points
    to fit): the yaw check."""
    (cx, cy), (w, h), _ = rect
    q = cv2.boxPoints(rect)
    e = q[1] - q[0] if np.linalg.norm(q[1] - q[0]) >= np.linalg.norm(q[2] - q[1]) else q[2] - q[1]
    th0 = float(np.arctan2(e[1], e[0]))
    half = min(w, h) / 2
    angles, counts = [], []
    for side in (1.0, -1.0):
        th, p0 = th0, np.array([cx, cy]) + side * half * np.array([-np.sin(th0), np.cos(th0)])
        n_sel = 0
        for _ in range(iters):
            nrm = np.array([-np.sin(th), np.cos(th)])
            sel = np.abs((pts - p0) @ nrm) < band
            n_sel = int(sel.sum())
            if n_sel < 8:
                break
            vx, vy, x0, y0 = cv2.fitLine(pts[sel].astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
            th = th0 + (float(np.arctan2(vy, vx)) - th0 + np.pi / 2) % np.pi - np.pi / 2
            p0 = np.array([x0, y0])
        if n_sel >= 8:
            angles.append(th)
            counts.append(n_sel)
    if not angles:
        return th0, np.pi / 2
    spread = abs((angles[0] - angles[-1] + np.pi / 2) % np.pi - np.pi / 2) if len(angles) == 2 else np.pi / 2
    return float(np.average(angles, weights=counts)), float(spread)


def estimate_socket_pose(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, box, *,
                         options: PoseOptions | None = None, sr_model=None, x_ref_C=(1.0, 0.0, 0.0),
                         opening_centre_s=(0.0, 0.0), opening_wh=None,
                         rng: np.random.Generator | None = None) -> PoseEstimate:
    """Algorithm 1 of Zhang et al. on one frame: X_Cs of the socket in ``box``
    (u0, v0, u1, v1), a box centred on the socket (the detector's boxes are
    the shell outline, symmetric about the socket origin); ``opening_centre_s``
    the centre of the opening's rectangle in the socket frame
    (`ConnectorSpec.opening_centre`); ``x_ref_C`` the expected
    direction of the socket x axis in C (the <180 deg prior); ``opening_wh``
    the drawing's opening (`ConnectorSpec.opening_wh`) when the outline the
    yaw step traces is the opening, for the yaw check's aspect (None: the
    check by the long sides alone). Never raises on bad data: a failure
    reason is returned instead."""
    rng = np.random.default_rng(0) if rng is None else rng
    options = PoseOptions() if options is None else options
    times: dict[str, float] = {}
    t = time.perf_counter()
    stage = "position"
    try:
        if depth.shape != rgb.shape[:2]:
            raise PoseEstimationError("position", "depth_rgb_shape_mismatch")
        uv, p_Cb = socket_position(depth, box, K, rng, options.hole_filling, options.depth_samples)
        times["position"] = time.perf_counter() - t
        t, stage = time.perf_counter(), "plane"
        n_C, n_pts, n_inl = face_normal(depth, K, box, rng, options.ransac, options.plane_margin,
                                        options.ransac_threshold, options.max_plane_points)
        R_CF = front_frame(n_C)
        times["plane"] = time.perf_counter() - t
        t, stage = time.perf_counter(), "superres"
        u0, v0, u1, v1 = _check_box(box, depth.shape)
        m = max(6, int(0.5 * max(u1 - u0, v1 - v0)))
        a0, b0 = max(u0 - m, 0), max(v0 - m, 0)
        crop = np.ascontiguousarray(rgb[b0:min(v1 + m, rgb.shape[0]), a0:min(u1 + m, rgb.shape[1])])
        up = upscale(sr_model, crop, options.superres)
        s = up.shape[0] // crop.shape[0]
        times["superres"] = time.perf_counter() - t
        t, stage = time.perf_counter(), "yaw"
        z = float(p_Cb[2])
        res = z / (s * K[0, 0])
        size = int(2 * np.ceil(0.85 * max(u1 - u0, v1 - v0) * s))
        H = front_warp(crop_intrinsics(K, a0, b0, s), R_CF, p_Cb, res, size)
        front = cv2.warpPerspective(up, H, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                    borderMode=cv2.BORDER_REPLICATE)
        xr = R_CF.T @ np.asarray(x_ref_C, float)
        gamma, c_px, rect, spread = rect_yaw(cv2.cvtColor(front, cv2.COLOR_RGB2GRAY), res, float(np.arctan2(xr[1], xr[0])))
        R_Cs = R_CF @ rot_z(gamma)
        if options.centre == "contour":
            c = (size - 1) / 2
            p_Cb = p_Cb + R_CF[:, 0] * (c_px[0] - c) * res - R_CF[:, 1] * (c_px[1] - c) * res
            p_Cb = p_Cb - R_Cs[:, :2] @ np.asarray(opening_centre_s, float)
        elif options.centre != "box":
            raise ValueError(f"PoseOptions.centre={options.centre!r}: expected box or contour")
        p_Cs = p_Cb
        times["yaw"] = time.perf_counter() - t
    except PoseEstimationError as e:
        times[stage] = time.perf_counter() - t
        return PoseEstimate(None, f"{e.stage}:{e.reason}", times)
    X_Cs = make_pose(R_Cs, p_Cs)
    if not np.all(np.isfinite(X_Cs)):
        return PoseEstimate(None, "yaw:non_finite_pose", times)
    abg = tuple(float(v) for v in R_to_euler_xyz(rot_x(np.pi).T @ R_Cs))
    corners = cv2.boxPoints(rect)
    closed = bool(np.all(corners >= 2) and np.all(corners <= size - 3))
    wh = (max(rect[1]) * res, min(rect[1]) * res) if closed else None
    spread_deg = float(np.degrees(spread))
    aspect_err = None
    if wh is not None and opening_wh is not None:
        aspect_err = ((wh[0] - wh[1]) - (max(opening_wh) - min(opening_wh))) / min(opening_wh)
    return PoseEstimate(X_Cs, None, times, abg, n_pts, n_inl, wh, spread_deg, aspect_err,
                        yaw_check(spread_deg, aspect_err, options))


def yaw_check(spread_deg: float, aspect_error: float | None, options: PoseOptions) -> float:
    """Score of the yaw step's reliability from its own image data, no truth:
    the larger of the long sides' disagreement and the aspect's error, each
    over its threshold (``PoseOptions.yaw_max_*``); above 1 the yaw is
    unreliable. The minimum-area rectangle's two long sides are parallel and
    its aspect is the drawing's when the outline is the opening's; a wall or
    chamfer seen through the opening that merges with the outline bends one
    side or stretches the rectangle, and turns it (issue 24, section 2)."""
    score = spread_deg / options.yaw_max_spread_deg
    if aspect_error is not None:
        score = max(score, abs(aspect_error) / options.yaw_max_aspect_error)
    return float(score)


def outline_type(wh_m: tuple[float, float], specs) -> str:
    """The type whose drawn opening (bounding rectangle, long and short side)
    is nearest the measured outline ``wh_m``: the check of the detector's
    label by the geometry the yaw step measures anyway (HDMI and USB-A look
    alike at the detector's resolution; 14.00 vs 12.50 mm wide)."""
    def dist(spec):
        w, h = sorted(spec.opening_wh, reverse=True)
        return np.hypot(wh_m[0] - w, wh_m[1] - h)

    return min(specs, key=dist).name


def world_pose(X_WH: np.ndarray, X_HC: np.ndarray, X_Cs: np.ndarray) -> np.ndarray:
    """Eq. 5: ^W T^s = ^W T^G(q) ^G T^C ^C T^s, with X_WH from forward
    kinematics of the joint positions (the hand frame is Zhang et al.'s G)."""
    return X_WH @ X_HC @ X_Cs
