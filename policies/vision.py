"""Zhang et al.'s vision-only policy: detect at the known detection pose, estimate
the target socket's 6-D pose from one wrist RGB-D frame, go to the
pre-insertion pose and insert with impedance control, no search (III, IV-A).

If no socket of the target type is detected, the camera follows Zhang et al.'s
rectangular search trajectory above the panel, re-detecting at each corner.

Each candidate's pose is checked before it is taken: it must be one of the
panel's ports as the fixture drawing places them (tilt and position within
the fixture's tolerances), and, for HDMI and USB-A, whose opening outline
the yaw step reads, the drawing its size matches must be the target type's.
A detection of the other of these two whose outline measures as the target
is taken too (they look alike to the small detector).

A yaw the pose step flags as unreliable (its own check, no truth) is
re-imaged from a second view above the socket before the approach (issue 24,
section 2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from policies import steps
from policies.base import EpisodeContext, Policy, PolicyOutcome
from vfi.cell_calibration import CellCalibration
from vfi.connectors import CONNECTORS
from vfi.control.motion import camera_above_pose, move_linear, rectangular_search_path
from vfi.control.robot_model import PandaModel
from vfi.geometry import R_to_euler_xyz, inv, project
from vfi.hardware import DETECT_HEIGHT, nominal_grasp
from vfi.paths import DETECTOR_CHECKPOINT, ESPCN_CHECKPOINT, WRIST_FILE
from vfi.perception.socket_pose import PoseOptions, estimate_socket_pose, outline_type, world_pose

CHECKPOINTS = (DETECTOR_CHECKPOINT, ESPCN_CHECKPOINT)
"""The shipped detector and super-resolution weights the policy loads."""
SECOND_LOOK_HEIGHT = 0.22
"""Camera height (m) of the second look, straight above the first look's
socket: of five second views measured (0.22 m above; 0.25 m above, 3 cm
aside along x or y, or rolled 8 deg either way) the closest gave the
smallest yaw errors (docs/socket_pose.md)."""
SECOND_LOOK_RADIUS = 0.004
"""A second look's detection is the first look's socket when its box centre
lies within this distance (m, on the face) of where that socket projects."""
SEARCH_W, SEARCH_H, SEARCH_ROWS = 0.08, 0.06, 3
"""Rectangular search trajectory (Zhang et al., III-A) around the detection pose."""


_MODELS: dict = {}


def _shared(name: str, load):
    """The shipped model ``name``, loaded once per process: the policy host
    makes a fresh policy for every episode, and loading the detector and
    the super-resolution network (about 0.2 s) each time would cost a tenth
    of an episode. Both are only ever evaluated, never changed."""
    if name not in _MODELS:
        _MODELS[name] = load()
    return _MODELS[name]


def wrist_camera(calibration: CellCalibration):
    """(K, X_HC, source) of the wrist camera the runner read (``wrist.json``,
    or the data sheet and the CAD mount for ``--calib-dir none``); a
    RuntimeError if the policy did not declare ``wrist.json``."""
    if calibration.wrist is None:
        raise RuntimeError(f"the wrist camera's calibration was not read: declare {WRIST_FILE} in calib_files")
    w = calibration.wrist
    return w.K.copy(), w.X_HC.copy(), w.method


def detection_pose(ctx: EpisodeContext, X_HC: np.ndarray) -> np.ndarray:
    """Tool pose with the camera DETECT_HEIGHT above the nominal panel face,
    the hand's current orientation kept."""
    X_HT = nominal_grasp(ctx.spec)
    X_WH = ctx.arm.tool_pose() @ inv(X_HT)
    return camera_above_pose(ctx.cell.panel_xyz, DETECT_HEIGHT, X_WH[:3, :3], X_HC, X_HT)


def candidates(detections, socket_type: str) -> list:
    """Detections in the order they are tried for the target: those of the
    type left to right (Zhang et al.'s target is the leftmost port of the type;
    the port order runs along the camera's x at the detection pose), then
    the others left to right that the outline's size can re-type
    (:data:`OUTLINE_TYPES`, :func:`outline_type`)."""
    def x(d):
        return d.box[0] + d.box[2]

    others = [d for d in detections if d.socket_type != socket_type
              and socket_type in OUTLINE_TYPES and d.socket_type in OUTLINE_TYPES]
    return sorted((d for d in detections if d.socket_type == socket_type), key=x) + sorted(others, key=x)


FIXTURE_MARGIN = 0.005
"""Slack (m) of the fixture check beyond the randomization ranges."""
OUTLINE_TYPES = ("hdmi", "usb-a", "displayport")
"""Types whose opening outline the yaw step traces on the face, so that its
rectangle's size can check the detector's label between them (the two the
detector confuses). The RJ45's dark shell merges with its opening: its
rectangle (about 18 x 9 mm in the cell) is not the opening's."""


def off_fixture(X_Ws: np.ndarray, cell, X_panel_s_cad: list[np.ndarray]) -> str | None:
    """Why a socket pose cannot be one of the panel's ports (None if it can):
    against the fixture drawing (nominal panel pose, the ports' CAD poses
    ``X_panel_s_cad``), its tilt and its distance from every port's nominal
    position must stay within the fixture's tolerances (``cell`` ranges,
    rotations moving a port by at most its lever arm times the angle).
    Rejects detections on the clutter around the panel."""
    d = inv(cell.X_W_panel_nominal()) @ X_Ws
    rot = np.radians(cell.panel_rot_range_deg) * np.sqrt(2)
    if np.arccos(np.clip(d[2, 2], -1.0, 1.0)) > rot + np.radians(5.0):
        return "off_fixture_tilt"
    for X_ps in X_panel_s_cad:
        c, arm = X_ps[:3, 3], np.linalg.norm(X_ps[:2, 3])
        lateral = np.linalg.norm(d[:2, 3] - c[:2]) <= cell.panel_pos_range * np.sqrt(2) + arm * rot + FIXTURE_MARGIN
        if lateral and abs(d[2, 3] - c[2]) <= cell.panel_z_range + arm * np.tan(rot) + FIXTURE_MARGIN:
            return None
    return "off_fixture_position" if X_panel_s_cad else None


def panel_yaw_deg(ctx: EpisodeContext, X_Ws: np.ndarray) -> float:
    """Yaw (deg) of a socket estimate about the nominal panel's normal: what
    the record shows of each look's yaw."""
    return float(np.degrees(R_to_euler_xyz(inv(ctx.cell.X_W_panel_nominal())[:3, :3] @ X_Ws[:3, :3])[2]))


@dataclass(frozen=True)
class VisionOnlyOptions:
    """``vision-only``'s options (``--policy-option KEY=VALUE``)."""

    second_look: bool = True
    """Re-image a yaw the pose step flags from a second view (false: Zhang
    et al.'s single look; docs/socket_pose.md)."""


class VisionOnlyPolicy(Policy):
    """Zhang et al.: detector -> 6-D pose -> pre-insertion pose -> compliant insertion."""

    name = "vision-only"
    uses_truth = False
    calib_files = (WRIST_FILE,)
    checkpoints = CHECKPOINTS
    Options = VisionOnlyOptions

    def __init__(self, options: PoseOptions | None = None, detector=None, sr_model=None, second_look: bool = True):
        self.options = options or PoseOptions()
        self._detector, self._sr = detector, sr_model
        self.second_look = second_look
        """Re-image a flagged yaw from a second view (off: the paper's single look)."""
        self._model = PandaModel()

    def _load(self):
        if self._detector is None:
            from vfi.perception.detector import load_detector

            self._detector = _shared("detector", load_detector)
        if self._sr is None and self.options.superres == "espcn":
            from vfi.perception.superres import load_espcn

            self._sr = _shared("espcn", load_espcn)

    def estimate(self, ctx: EpisodeContext, frame, q: np.ndarray, K: np.ndarray, X_HC: np.ndarray, rng):
        """Detect and estimate on one frame: (X_Ws or None, failure, seconds
        of detector + pose, per-stage seconds of the pose taken). The
        candidates are tried in :func:`candidates` order until one passes
        the checks; ``no_detection`` when none is of the type at all."""
        return self._estimate(ctx, frame, q, K, X_HC, rng)[:4]

    def _estimate(self, ctx: EpisodeContext, frame, q: np.ndarray, K: np.ndarray, X_HC: np.ndarray, rng,
                  near_W: np.ndarray | None = None):
        """:meth:`estimate`, and the :class:`PoseEstimate` taken (None when
        none is). With ``near_W`` (a world point: the socket a first look
        found) only the candidates whose box centre projects within
        :data:`SECOND_LOOK_RADIUS` of it are tried, nearest first."""
        t0 = time.perf_counter()
        dets = candidates(self._detector.detect(frame.image), ctx.spec.name)
        t_det = time.perf_counter() - t0
        X_WH = self._model.frame_pose(q, "panda_hand")
        if near_W is not None:
            X_CW = inv(X_WH @ X_HC)
            uv, z = project(K, X_CW, near_W)[0], float(X_CW[2, :3] @ near_W + X_CW[2, 3])
            off = {id(d): np.hypot((d.box[0] + d.box[2]) / 2 - uv[0], (d.box[1] + d.box[3]) / 2 - uv[1]) for d in dets}
            dets = sorted((d for d in dets if off[id(d)] <= SECOND_LOOK_RADIUS * K[0, 0] / z), key=lambda d: off[id(d)])
        # The expected socket x (the drawing's panel x) in C: the <180 deg prior.
        x_ref_C = (inv(X_WH @ X_HC)[:3, :3] @ ctx.cell.X_W_panel_nominal()[:3, 0])
        centre_s = np.array(ctx.spec.opening_centre)
        drawn_wh = ctx.spec.opening_wh if ctx.spec.name in OUTLINE_TYPES else None
        typed_by_outline = [CONNECTORS[t] for t in OUTLINE_TYPES] if ctx.spec.name in OUTLINE_TYPES else None
        failure, stages = "no_detection", dict(detector=t_det)
        for det in dets:
            labelled = det.socket_type == ctx.spec.name
            est = estimate_socket_pose(frame.image, frame.depth, K, det.box, options=self.options, sr_model=self._sr,
                                       x_ref_C=x_ref_C, opening_centre_s=centre_s, opening_wh=drawn_wh, rng=rng)
            stages = dict(detector=t_det, **est.stage_s)
            if est.X_Cs is None:
                failure = est.failure if labelled else failure
                continue
            X_Ws = world_pose(X_WH, X_HC, est.X_Cs)  # eq. 5
            why = off_fixture(X_Ws, ctx.cell, ctx.X_panel_s_cad)
            seen = None
            if est.opening_wh_m is not None and typed_by_outline:
                seen = outline_type(est.opening_wh_m, typed_by_outline)
            if why is None and seen is not None and seen != ctx.spec.name:
                why = f"outline_is_{seen}"
            if why is None and (labelled or seen == ctx.spec.name):
                return X_Ws, None, time.perf_counter() - t0, stages, est
            if labelled:
                failure = f"check:{why}"
        return None, failure, time.perf_counter() - t0, stages, None

    def locate(self, ctx: EpisodeContext) -> tuple[np.ndarray | None, float, str | None, dict]:
        """Detection pose, detect (Zhang et al.'s rectangular search while no
        target-type socket is seen), 6-D pose: (X_Ws or None, T_detect,
        failure, extra)."""
        self._load()
        K, X_HC, cam_source = wrist_camera(ctx.calibration)
        rng = np.random.default_rng(0)
        X_det = detection_pose(ctx, X_HC)
        t_detect, failure = 0.0, "no_detection"
        for k, X in enumerate([X_det, *rectangular_search_path(X_det, SEARCH_W, SEARCH_H, SEARCH_ROWS)]):
            r = move_linear(ctx.arm, X)
            if not r.ok:
                return None, t_detect, f"detection_move_{r.reason}", {}
            obs = ctx.arm.observe(("wrist",))
            X_Ws, failure, dt, stages, est = self._estimate(ctx, obs.cameras["wrist"], obs.q, K, X_HC, rng)
            t_detect, stops = t_detect + dt, k
            # Search on while nothing of the type is seen or all it saw failed the checks.
            if X_Ws is not None or not failure.startswith(("no_detection", "check:")):
                break
        if X_Ws is None:
            return None, t_detect, failure, dict(camera=cam_source)
        extra = dict(camera=cam_source, search_stops=stops, stage_s=stages, yaw_flag=est.yaw_unreliable,
                     yaw_score=est.yaw_score, yaw_spread_deg=est.side_spread_deg, aspect_error=est.aspect_error,
                     second_look=None, yaw_first_deg=panel_yaw_deg(ctx, X_Ws), yaw_second_deg=None)
        if est.yaw_unreliable and self.second_look:
            X_Ws, dt = self.look_again(ctx, X_Ws, K, X_HC, rng, extra)
            t_detect += dt
        return X_Ws, t_detect, None, extra

    def look_again(self, ctx: EpisodeContext, X_Ws: np.ndarray, K: np.ndarray, X_HC: np.ndarray, rng,
                   extra: dict) -> tuple[np.ndarray, float]:
        """Issue 24, section 2: the second look at a flagged yaw. The camera
        goes :data:`SECOND_LOOK_HEIGHT` straight above the first look's socket
        ``X_Ws`` (hand orientation kept), detects and estimates that socket
        again (:data:`SECOND_LOOK_RADIUS`, Algorithm 1 on the new frame) and
        takes that estimate, the whole pose (the centre refinement rests on
        the yaw): from the closer view the yaw errs less in general, and on
        development seeds taking it beat keeping the look with the lower
        yaw-check score (docs/socket_pose.md). The first estimate stays when
        the move or the second estimate fails. Returns (X_Ws taken, seconds
        of detector + pose); ``extra`` gets ``second_look`` (``taken`` or
        ``failed:<reason>``), ``yaw_second_deg``, ``yaw_score_second`` and
        ``second_look_move_s`` (the move's robot time)."""
        X_HT = nominal_grasp(ctx.spec)
        R_WH = (ctx.arm.tool_pose() @ inv(X_HT))[:3, :3]
        r = move_linear(ctx.arm, camera_above_pose(X_Ws[:3, 3], SECOND_LOOK_HEIGHT, R_WH, X_HC, X_HT))
        extra["second_look_move_s"] = r.t
        if not r.ok:
            extra["second_look"] = f"failed:move_{r.reason}"
            return X_Ws, 0.0
        obs = ctx.arm.observe(("wrist",))
        X2, failure, dt, stages, est2 = self._estimate(ctx, obs.cameras["wrist"], obs.q, K, X_HC, rng, near_W=X_Ws[:3, 3])
        if X2 is None:
            extra["second_look"] = f"failed:{failure}"
            return X_Ws, dt
        extra.update(second_look="taken", stage_s=stages, yaw_second_deg=panel_yaw_deg(ctx, X2),
                     yaw_score_second=est2.yaw_score)
        return X2, dt

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        est = steps.coarse_pose(ctx, self)
        if est.X_Ws is None:
            return steps.stopped(est)
        return steps.finish(steps.insert(ctx, est), est)
