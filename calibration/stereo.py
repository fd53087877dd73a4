"""The two-camera paper "vision system calibration" with the robot as the measuring system.

The weak-perspective problem is linear (section 6, items 1 and 6): each
camera's offset Delta X_i (pixels) is a linear function of the plug's
horizontal displacement. The robot moves the plug by known displacements d_k
around its hover pose, the two cameras measure Delta X_i,k, and least squares
gives, per camera, the row g_i of G (pixels per metre) and an offset:

    Delta X_i,k = g_i . d_k + c_i

|g_i|^-1 is the paper's conversion factor (m/px), g_i / |g_i| the direction of
the camera's image axis in the panel plane. The displacements start from the
taught position (the plug lifted straight out of the seated port, so on the
socket's axis to within the clearance): c_i is then what the camera reads at
zero error, the bias of the drawing-referenced offset for this socket type,
and is subtracted at run time; it is taught in randomized episodes, per
rim of the opening, as a line in the plug's yaw in each camera's view
(`taught_zero`). The plug's axis is then the socket's, so the
edges' image angles read there are likewise the zero of the inclination.
Sees images and the robot's kinematics only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vfi.calib_io import CalibrationError, load_json, save_json
from vfi.perception.approach_measure import TaughtZero

SCHEMA = "vfi.stereo_calibration"
ZERO_FIELDS = {"offsets_px": "offset_px", "angle_offsets_deg": "angle_deg",
               "offset_slopes_px_per_deg": "slope_px_per_deg"}
"""The file's per-type fields and the `TaughtZero` attribute each holds."""
SCATTER_FIELD = "offset_scatter_px"
"""The per-type field of `TaughtZero.scatter_px` (NaN, a rim no teaching
episode saw, is written as null; files before it have none)."""


@dataclass(frozen=True)
class StereoCalibration:
    G: np.ndarray
    """Pixels of Delta X_i per metre of horizontal plug displacement (2 x 2,
    rows: cameras, columns: world x, y)."""
    residual_px: np.ndarray
    """Largest distance of a sample from the fitted plane, per camera (px)."""
    rms_px: np.ndarray
    """RMS residual per camera (px)."""
    zeros: dict[str, TaughtZero]
    """Per socket type, what was taught at its zero error (`TaughtZero`):
    each camera's and rim's Delta X_i as a line in the view yaw, and the
    plug edges' image-angle zero (the inclination's)."""
    n_samples: int
    socket_type: str
    """The type whose displacements gave G."""
    image_shift_px: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    """Per camera, where its image of the taught hover lies against the
    drawing's (du, dv px): the mounts' error, which the windows the drawing
    predicts are moved by (`teach_image_shift`)."""

    def zero(self, socket_type: str) -> TaughtZero | None:
        """What was taught for ``socket_type`` (None if it was not)."""
        return self.zeros.get(socket_type)

    def zero_fields(self) -> dict[str, dict[str, np.ndarray]]:
        """The zeros as the file lays them out: field -> socket type -> per
        camera (the scatter only for the types it was recorded for)."""
        out = {f: {t: np.asarray(getattr(z, a), float) for t, z in self.zeros.items()} for f, a in ZERO_FIELDS.items()}
        out[SCATTER_FIELD] = {t: np.asarray(z.scatter_px, float) for t, z in self.zeros.items() if z.scatter_px is not None}
        return out

    @property
    def factor_m_per_px(self) -> np.ndarray:
        """The two-camera paper's conversion factor per camera (m/px)."""
        return 1.0 / np.linalg.norm(self.G, axis=1)

    @property
    def axis_deg(self) -> np.ndarray:
        """Direction of each camera's image u axis in the world horizontal plane (deg from world x)."""
        return np.degrees(np.arctan2(self.G[:, 1], self.G[:, 0]))

    @property
    def accuracy_m(self) -> np.ndarray:
        """The paper's accuracy: largest distance from the fitted line, in metres."""
        return self.residual_px * self.factor_m_per_px

    def save(self, path: str, provenance: dict | None = None) -> str:
        return save_json(path, SCHEMA, dict(
            G=[float(v) for v in self.G.ravel()], residual_px=[float(v) for v in self.residual_px],
            rms_px=[float(v) for v in self.rms_px],
            **{f: {t: np.where(np.isfinite(v), v, None).tolist() for t, v in per_type.items()}
               for f, per_type in self.zero_fields().items()},
            n_samples=int(self.n_samples), socket_type=self.socket_type,
            image_shift_px=[[float(v) for v in r] for r in self.image_shift_px],
            factor_m_per_px=[float(v) for v in self.factor_m_per_px],
            axis_deg=[float(v) for v in self.axis_deg]), provenance=provenance)

    @classmethod
    def load(cls, path: str) -> StereoCalibration:
        d = load_json(path, SCHEMA, {"G": (float, 4), "residual_px": (float, 2), "rms_px": (float, 2),
                                     "n_samples": (int, None), "socket_type": (str, None)})
        offsets = _per_type_pairs(path, d, "offsets_px", per_rim=True)
        angles = _per_type_pairs(path, d, "angle_offsets_deg")
        # Files taught before the yaw term was fitted have no slopes: zero.
        slopes = (_per_type_pairs(path, d, "offset_slopes_px_per_deg", per_rim=True)
                  if "offset_slopes_px_per_deg" in d else {})
        G = np.array(d["G"], float).reshape(2, 2)
        if abs(np.linalg.det(G)) < 1e3:
            raise CalibrationError(f"{path!r}: G is singular (the two cameras see the same axis): {d['G']}")
        scatter = _scatter(path, d.get(SCATTER_FIELD, {}))
        zeros = {t: TaughtZero(v, slopes.get(t, np.zeros(2)), angles.get(t, np.zeros(2)), scatter.get(t))
                 for t, v in offsets.items()}
        # Files taught before the mounts' shift was taught have none: zero.
        shift = np.zeros((2, 2))
        if "image_shift_px" in d:
            try:
                shift = np.array(d["image_shift_px"], float).reshape(2, 2)
            except (TypeError, ValueError) as e:
                raise CalibrationError(f"{path!r}: image_shift_px must be 2 x 2 numbers: {d['image_shift_px']!r}") from e
            if not np.all(np.isfinite(shift)) or np.abs(shift).max() > MAX_IMAGE_SHIFT_PX:
                raise CalibrationError(f"{path!r}: image_shift_px {d['image_shift_px']} is not within "
                                       f"+-{MAX_IMAGE_SHIFT_PX} px")
        return cls(G, np.array(d["residual_px"]), np.array(d["rms_px"]), zeros, d["n_samples"], d["socket_type"], shift)

    def cameras(self, cams: list) -> list:
        """The drawing's cameras (`MonoCamera`) with the taught image shifts."""
        return [c.shifted(s) for c, s in zip(cams, self.image_shift_px)]


def _scatter(path: str, v) -> dict[str, np.ndarray]:
    """The file's `SCATTER_FIELD`: socket type -> 2 x 2 numbers >= 0 or null."""
    def ok(c):
        return c is None or isinstance(c, (int, float)) and not isinstance(c, bool) and np.isfinite(c) and c >= 0

    if not isinstance(v, dict) or not all(isinstance(k, str) and isinstance(x, list) and len(x) == 2 and
                                          all(isinstance(r, list) and len(r) == 2 and all(map(ok, r)) for r in x)
                                          for k, x in v.items()):
        raise CalibrationError(f"{path!r}: field {SCATTER_FIELD!r} must map socket types to 2 x 2 numbers >= 0 "
                               f"(or null), got {v!r}")
    return {k: np.array([[np.nan if c is None else c for c in r] for r in x], float) for k, x in v.items()}


def _per_type_pairs(path: str, d: dict, name: str, per_rim: bool = False) -> dict[str, np.ndarray]:
    """Field ``name`` of a calibration file: socket type -> 2 finite numbers,
    one per camera; with ``per_rim``, also 2 x 2 (camera, rim), as files
    taught with the rims' own zeros hold (older files: one per camera)."""
    def number(c):
        return isinstance(c, (int, float)) and not isinstance(c, bool) and np.isfinite(c)

    def pair(x):
        return isinstance(x, list) and len(x) == 2 and all(number(c) for c in x)

    v = d.get(name)
    if not isinstance(v, dict) or not all(
            isinstance(k, str) and (pair(x) or per_rim and isinstance(x, list) and len(x) == 2 and all(map(pair, x)))
            for k, x in v.items()):
        want = "2 finite numbers (or 2 x 2, camera and rim)" if per_rim else "2 finite numbers"
        raise CalibrationError(f"{path!r}: field {name!r} must map socket types to {want}, got {v!r}")
    return {k: np.array(x, float) for k, x in v.items()}


def fit_stereo(d_W: np.ndarray, dx_px: np.ndarray, socket_type: str, angle_deg: np.ndarray | None = None) -> StereoCalibration:
    """Least-squares G and offsets from displacements ``d_W`` (N, 2, m) and the
    offsets measured by both cameras ``dx_px`` (N, 2); ``angle_deg`` (N, 2),
    the plug edges' image angles at the same looks (a pure translation keeps
    the taught inclination, so their mean is its zero; none: zero)."""
    d_W, dx_px = np.asarray(d_W, float), np.asarray(dx_px, float)
    if d_W.ndim != 2 or d_W.shape[1] != 2 or dx_px.shape != d_W.shape:
        raise ValueError(f"displacements {d_W.shape} and offsets {dx_px.shape} must both be (N, 2)")
    angle_deg = np.zeros_like(dx_px) if angle_deg is None else np.asarray(angle_deg, float)
    if angle_deg.shape != dx_px.shape:
        raise ValueError(f"angles {angle_deg.shape} must be (N, 2) like the offsets")
    if len(d_W) < 4 or np.linalg.matrix_rank(d_W - d_W.mean(axis=0)) < 2:
        raise ValueError("need at least 4 displacements spanning both horizontal axes")
    A = np.column_stack([d_W, np.ones(len(d_W))])
    coef, *_ = np.linalg.lstsq(A, dx_px, rcond=None)
    res = dx_px - A @ coef
    zero = TaughtZero(coef[2], np.zeros(2), angle_deg.mean(axis=0))
    return StereoCalibration(coef[:2].T, np.abs(res).max(axis=0), np.sqrt((res**2).mean(axis=0)), {socket_type: zero},
                             len(d_W), socket_type)


MIN_YAW_SPAN_DEG = 2.0
"""Smallest spread of the teaching episodes' view yaws over which the
offsets' yaw slope is fitted; below it (one episode, a panel held square)
the slope is zero."""


def taught_zero(dx_px: np.ndarray, yaw_deg: np.ndarray, angle_deg: np.ndarray) -> TaughtZero:
    """One socket type's zero from its teaching episodes: ``dx_px``
    (episodes, camera, rim), each rim's Delta X_i (`rim_dx`; NaN where an
    episode did not find the rim), ``yaw_deg`` and ``angle_deg`` (episodes,
    camera). Each camera's and rim's offset is a Theil-Sen line in the view
    yaw (robust to an episode whose lighting moves an edge: the median of
    the pairwise slopes, the intercept the median of dx - slope * yaw); a
    rim no episode found takes its camera's other rim's zero. The angle
    zero is the median (a room light that lights a side face in a few
    episodes moves a camera's plug angle by degrees; docs/notebook.md)."""
    dx_px = np.asarray(dx_px, float)
    # Here, not at the module's top: scipy.stats takes seconds to import,
    # and every policy process imports this module to read stereo.json.
    from scipy.stats import theilslopes

    yaw_deg, angle_deg = (np.atleast_2d(np.asarray(v, float)) for v in (yaw_deg, angle_deg))
    n = len(dx_px)
    if not n or dx_px.shape != (n, 2, 2) or yaw_deg.shape != (n, 2) or angle_deg.shape != (n, 2):
        raise ValueError(f"taught_zero: offsets {dx_px.shape} must be (episodes, 2, 2), yaws {yaw_deg.shape} and "
                         f"angles {angle_deg.shape} (episodes, 2)")
    offset, slope = np.full((2, 2), np.nan), np.zeros((2, 2))
    for i in range(2):
        for k in range(2):
            ok = np.isfinite(dx_px[:, i, k])
            if not ok.any():
                continue
            if np.ptp(yaw_deg[ok, i]) >= MIN_YAW_SPAN_DEG:
                slope[i, k], offset[i, k] = theilslopes(dx_px[ok, i, k], yaw_deg[ok, i], method="joint")[:2]
            else:
                offset[i, k] = np.median(dx_px[ok, i, k])
        lost = np.isnan(offset[i])
        if lost.all():
            raise ValueError(f"taught_zero: camera {i + 1} found neither rim in any episode")
        offset[i, lost], slope[i, lost] = offset[i, ~lost][0], slope[i, ~lost][0]
    return TaughtZero(offset, slope, np.median(angle_deg, axis=0))


MAX_IMAGE_SHIFT_PX = 200.0
"""Largest image shift a file may hold (px): a mount 3 deg off the drawing at
the cameras' 1 m is ~165 px."""


SHIFT_NEAR_FRAC = 0.8
"""`teach_image_shift`'s coarse search takes the placement nearest the
drawing's among those with this fraction of the most edge points: on the
five-type panel an RJ45's neighbour gave camera 2 more points one port
(37 px) away than at the taught hover itself (docs/calibration.md)."""


def teach_image_shift(img: np.ndarray, cam, X_WT: np.ndarray, X_Ws: np.ndarray, spec, visible_mm: float,
                      search_px: float = 90.0) -> np.ndarray:
    """Where the camera's image of the taught hover lies against the drawing's
    (du, dv px). The edge windows the drawing predicts are a few pixels wide,
    so a mount off the drawing by more than a millimetre or a tenth of a
    degree puts the plug and the opening outside them. With the plug at the
    taught hover (on the socket's axis) the windows are moved over a 6 px grid
    within ``search_px`` (pixels at the reference framing,
    `REFERENCE_MM_PER_PX`; as many millimetres at any other), then finer
    grids about the best: the best is where
    the most edge points are found, the windows lying along the edges (a
    shift along the near-vertical edges still finds some of them, fewer). The
    opening's remaining shift across the image then refines du. Raises
    CalibrationError if nothing is found."""
    from vfi.perception.approach_measure import measure_view, most_edge_points
    from vfi.perception.approach_model import REFERENCE_MM_PER_PX

    def around(centre):
        def measure(node):
            m = measure_view(img, cam.shifted(centre + node), X_WT, X_Ws, spec, visible_mm)
            return m.n_points, m
        return measure

    # The grids are lengths on the part: at a finer pixel they span more pixels.
    k = max(1.0, REFERENCE_MM_PER_PX / cam.mm_per_px)
    d, _ = most_edge_points(search_px * k, 6.0 * k, around(np.zeros(2)), near_frac=SHIFT_NEAR_FRAC)
    if d is None:
        raise CalibrationError(f"stereo calibration: the plug and the opening are not within "
                               f"+-{search_px * k:.0f} px of where the drawing puts them (a camera mounted too far off)")
    if k > 1.5:
        node, _ = most_edge_points(5.0 * k, round(k), around(d))
        d = d + node
    node, m = most_edge_points(5.0, 1.0, around(d))
    return d + node + (m.opening_shift_px, 0.0)


def calibration_displacements(half_range: float = 0.002, n: int = 5) -> np.ndarray:
    """A square grid of horizontal displacements (m) for the robot to make."""
    g = np.linspace(-half_range, half_range, n)
    return np.array([(x, y) for x in g for y in g])


def measure_offset(arm, cams, spec, X_Ws: np.ndarray, X0: np.ndarray, acquisitions: int = 3,
                   G: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each rim's Delta X_i ((camera, rim), `rim_dx`) and the plug's image
    angles with the plug at the taught hover pose (zero error), over
    ``acquisitions`` looks: the zero of this socket type's reference lines
    and of its inclination. ``X0``: the taught hover (tool pose). With the
    fitted ``G``, the micrometres by which the robot stopped short of it
    (its kinematics) are taken out."""
    d, _, rims, ang, failures = collect_stereo(arm, cams, spec, X_Ws, X0, np.zeros((1, 2)), acquisitions, min_ok=1)
    if not len(rims):
        raise CalibrationError(f"stereo calibration: no offset for {spec.name}: {failures[0]}")
    return (rims[0] if G is None else rims[0] - (np.asarray(G, float) @ d[0])[:, None]), ang[0]


def collect_stereo(arm, cams, spec, X_Ws: np.ndarray, X0: np.ndarray, displacements: np.ndarray,
                   acquisitions: int = 3, settle_steps: int = 10,
                   min_ok: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Move the plug by each known displacement from the taught hover pose
    ``X0`` (tool pose) and measure both cameras' Delta X_i against the
    drawing's socket pose ``X_Ws`` (over ``acquisitions`` images). Returns
    the displacements the robot reached (its own kinematics), the offsets
    (`pooled_dx`), each rim's (`rim_dx`), the plug edges' image angles, and
    the reasons of the displacements that could not be measured."""
    from vfi.control.motion import move_linear
    from vfi.perception.approach_measure import measure_view, pooled_dx, rim_dx
    from vfi.perception.approach_model import fixed_views
    from vfi.perception.edges import EdgeError

    d_out, dx_out, rim_out, ang_out, failures = [], [], [], [], []
    for d in displacements:
        X = X0.copy()
        X[:2, 3] += d
        move_linear(arm, X, speed=0.02)
        for _ in range(settle_steps):
            arm.step(X)
        X_WT = arm.tool_pose()
        vals, why = [], None
        for _ in range(acquisitions):
            imgs, cams_w = fixed_views(arm.observe(("mono1", "mono2")).cameras, cams)
            try:
                m = [measure_view(img, cam, X_WT, X_Ws, spec, vis) for img, cam, vis in zip(imgs, cams_w, _visible())]
                vals.append(m)
            except EdgeError as e:
                why = f"displacement {np.round(np.asarray(d) * 1e3, 3)} mm: {e}"
        # A look without edges is dropped and counted, never filled in.
        if vals:
            d_out.append(X_WT[:2, 3] - X0[:2, 3])
            dx_out.append(pooled_dx(vals))
            rim_out.append(rim_dx(vals))
            ang_out.append(np.mean([[v.plug_angle_deg for v in m] for m in vals], axis=0))
        else:
            failures.append(why)
    if len(d_out) < max(min_ok, 0.8 * len(displacements)):
        raise CalibrationError(f"stereo calibration: only {len(d_out)} of {len(displacements)} displacements measured; "
                               f"first failure: {failures[0] if failures else None}")
    move_linear(arm, X0, speed=0.02)
    return np.array(d_out), np.array(dx_out), np.array(rim_out), np.array(ang_out), failures


def _visible():
    from vfi.perception.approach_measure import PLUG_VISIBLE_MM

    return PLUG_VISIBLE_MM
