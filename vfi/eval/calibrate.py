"""`vfi calibrate {ft,intrinsics,hand-eye,stereo}`: the routines of `calibration/`
run in the cell, their files written with provenance (the cell's hardware
seed, code version, command, date), and their errors against the cell's
truth (the CMM reference)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import numpy as np

from tasks import make_env
from vfi.config import check_range, parse_perturb
from vfi.connectors import CONNECTORS, get_spec
from vfi.errors import InputError
from vfi.provenance import provenance
from vfi.results import write_records
from vfi.seeds import check_training_seeds


@dataclass
class CalibrateFt:
    """F/T bias and payload from static poses; written to DIR/ft.json and
    compared with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held during calibration (part of the payload)."""
    seed: int = 0
    """Episode seed."""
    poses: int = 12
    """Static poses."""
    out: str = "out/calib"
    """Output directory."""


def run_calibrate_ft(a: CalibrateFt) -> dict:
    from calibration.ft import run_ft_calibration
    from tasks.interface import CellArm

    _check(a.socket, a.seed, 1, a.out, {"--poses": (a.poses, 6, 200)})
    env = make_env(a.socket)
    env.reset(seed=a.seed)
    u = env
    cal = run_ft_calibration(CellArm(u), a.poses, seed=a.seed)
    path = cal.save(os.path.join(a.out, "ft.json"), _provenance(u))
    truth = u.ft_payload_truth()
    env.close()
    return dict(command="calibrate ft", file=path, mass_kg=round(cal.mass, 4), mass_true_kg=round(truth["mass"], 4),
                com_err_mm=round(float(np.linalg.norm(cal.com_F - truth["com_F"])) * 1e3, 3),
                bias_force_err_n=round(float(np.linalg.norm(cal.bias[:3] - truth["bias"][:3])), 3),
                bias_torque_err_nm=round(float(np.linalg.norm(cal.bias[3:] - truth["bias"][3:])), 4),
                residual_force_rms_n=round(cal.residual_force_rms, 3))


@dataclass
class CalibrateIntrinsics:
    """Wrist-camera intrinsics: the robot shows the camera the chessboard from
    many poses, OpenCV calibrates (Zhang); written to DIR/wrist_intrinsics.json
    and compared with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held (it hangs outside the camera's view)."""
    seed: int = 0
    """Episode seed (lighting, board placement) and seed of the view poses."""
    views: int = 25
    """Board views to collect."""
    out: str = "out/calib"
    """Output directory."""


@dataclass
class CalibrateHandEye:
    """Hand-eye X_HC from a fresh set of board views (FK gripper poses,
    solvePnP board poses), every OpenCV method compared, then a joint
    reprojection refinement; writes DIR/wrist.json (K, distortion, X_HC: what
    the wrist pipeline loads) and compares with the cell's true values."""

    socket: str = "hdmi"
    """Plug type held (it hangs outside the camera's view)."""
    seed: int = 1
    """Episode seed and seed of the view poses (differs from the intrinsics run's)."""
    views: int = 25
    """Board views to collect."""
    intrinsics: str | None = None
    """Intrinsics file from ``vfi calibrate intrinsics`` (default DIR/wrist_intrinsics.json)."""
    method: str = "park"
    """Closed-form hand-eye solver whose result is refined and written (all are reported)."""
    refine: bool = True
    """Refine K, distortion and X_HC jointly by reprojection over all views."""
    out: str = "out/calib"
    """Output directory."""


def _provenance(env) -> dict:
    """The file's provenance: the cell it was taught on, code, command, date."""
    return provenance(env.cell.hardware())


def _check(socket: str, seed: int, episodes: int, out: str, counts: dict[str, tuple[int, int, int]]) -> None:
    """Options checked before the cell is built: the socket type, teaching
    seeds outside the test range, ``counts`` {option: (value, low, high)}
    and the output directory."""
    get_spec(socket)
    check_training_seeds(seed, episodes)
    for name, (v, lo, hi) in counts.items():
        check_range(name, v, lo, hi)
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"--out {out!r} is a file; give a directory")


def _board_views(socket: str, seed: int, n: int, desc: str):
    """Board views collected by the robot in the calibration scene, with the
    corners found in each; returns (views, corners or None, env)."""
    from tqdm import tqdm

    from calibration.wrist import collect_board_views, find_board_corners
    from tasks.interface import CellArm
    from vfi.control.robot_model import PandaModel
    from vfi.hardware import calib_board_pose_nominal

    env = make_env(socket)
    env.reset(seed=seed, options=dict(calib_board=True))
    u = env
    arm = CellArm(u)
    with tqdm(total=n, desc=desc) as bar:
        views = collect_board_views(arm, PandaModel(), calib_board_pose_nominal(), n, seed=seed, progress=bar.update)
    return views, [find_board_corners(v.image) for v in views], env


def _K_errors(K: np.ndarray, K_true: np.ndarray) -> dict:
    return dict(fx_err_pct=round(100 * (K[0, 0] / K_true[0, 0] - 1), 4), fy_err_pct=round(100 * (K[1, 1] / K_true[1, 1] - 1), 4),
                cx_err_px=round(float(K[0, 2] - K_true[0, 2]), 3), cy_err_px=round(float(K[1, 2] - K_true[1, 2]), 3))


def _pose_errors(X: np.ndarray, X_true: np.ndarray) -> dict:
    from vfi.geometry import pose_error

    e_p, e_r = pose_error(X, X_true)
    return dict(trans_err_mm=round(e_p * 1e3, 4), rot_err_deg=round(float(np.degrees(e_r)), 4))


def run_calibrate_intrinsics(a: CalibrateIntrinsics) -> dict:
    from calibration.wrist import calibrate_intrinsics
    from vfi.hardware import WRIST_H, WRIST_K_NOMINAL, WRIST_W

    _check(a.socket, a.seed, 1, a.out, {"--views": (a.views, 5, 200)})
    views, corners, env = _board_views(a.socket, a.seed, a.views, "intrinsics views")
    found = [c for c in corners if c is not None]
    intr = calibrate_intrinsics(found, (WRIST_W, WRIST_H))
    path = intr.save(os.path.join(a.out, "wrist_intrinsics.json"), _provenance(env))
    K_true = env.true_intrinsics_opencv("wrist")
    env.close()
    return dict(command="calibrate intrinsics", file=path, views=len(views), views_with_board=len(found),
                rms_px=round(intr.rms, 4), K=np.round(intr.K, 3).tolist(), dist=np.round(intr.dist, 5).tolist(),
                **_K_errors(intr.K, K_true), nominal=_K_errors(WRIST_K_NOMINAL, K_true))


def run_calibrate_hand_eye(a: CalibrateHandEye) -> dict:
    from calibration.wrist import (
        HAND_EYE_METHODS,
        REFINED,
        Intrinsics,
        WristCalibration,
        board_pose,
        board_spread,
        calibrate_hand_eye,
        refine_wrist_calibration,
    )
    from vfi.hardware import X_HC_CAD

    _check(a.socket, a.seed, 1, a.out, {"--views": (a.views, 5, 200)})
    if a.method not in HAND_EYE_METHODS:
        raise InputError(f"unknown hand-eye method {a.method!r}; known: {', '.join(HAND_EYE_METHODS)}")
    intr = Intrinsics.load(a.intrinsics or os.path.join(a.out, "wrist_intrinsics.json"))
    views, corners, env = _board_views(a.socket, a.seed, a.views, "hand-eye views")
    u = env
    X_HC_true, K_true = u.true_X_HC(), u.true_intrinsics_opencv("wrist")
    prov = _provenance(u)
    env.close()
    X_WH = [v.X_WH for v, c in zip(views, corners) if c is not None]
    found = [c for c in corners if c is not None]
    X_CB = [board_pose(c, intr.K, intr.dist) for c in found]
    methods, X_HC = {}, {}
    for m in HAND_EYE_METHODS:
        X_HC[m] = calibrate_hand_eye(X_WH, X_CB, m)
        sp, sr = board_spread(X_WH, X_CB, X_HC[m])
        methods[m] = dict(**_pose_errors(X_HC[m], X_HC_true), board_spread_mm=round(sp * 1e3, 4),
                          board_spread_deg=round(float(np.degrees(sr)), 4))
    K, dist, X, rms = intr.K, intr.dist, X_HC[a.method], intr.rms
    res = dict(command="calibrate hand-eye", views=len(views), views_with_board=len(found), method=a.method,
               refined=a.refine, methods=methods)
    if a.refine:
        r = refine_wrist_calibration(found, X_WH, K, dist, X)
        K, dist, X, rms = r.K, r.dist, r.X_HC, r.rms
        res["refined_errors"] = dict(**_pose_errors(X, X_HC_true), rms_px=round(rms, 4), **_K_errors(K, K_true))
    path = WristCalibration(K, dist, X, intr.image_size, rms, a.method + REFINED * a.refine, len(found)).save(
        os.path.join(a.out, "wrist.json"), prov)
    return dict(file=path, **res, **_pose_errors(X, X_HC_true), **_K_errors(K, K_true),
                nominal=_pose_errors(X_HC_CAD, X_HC_true))


@dataclass
class CalibrateStereo:
    """The two-camera paper's vision calibration with the robot as the measuring system:
    the robot is taught one port (plug seated, lifted straight out to the
    hover height), moves the plug by known displacements, and each camera's
    linear pixel->mm factor and image-axis direction are fitted; then each
    socket type's zero-error offset is taught the same way, in several
    episodes. Written to DIR/stereo.json and compared with the
    cell's true cameras."""

    socket: str = "rj45"
    """Plug/socket type whose port the displacements are made above."""
    offset_types: list[str] = field(default_factory=lambda: list(CONNECTORS))
    """Socket types whose zero-error offsets are taught."""
    seed: int = 0
    """Episode seed."""
    offset_episodes: int = 20
    """Randomized episodes (seeds seed, seed + 1, ...) each type's zero is
    taught in (`calibration.stereo.taught_zero`: the offsets as a line in the
    plug's view yaw, the plug-angle zero their median). Each episode's panel
    pose, lighting and port neighbours add their own to the offset, so the
    zero is a mean over many episodes (docs/calibration.md)."""
    half_range_mm: float = 2.0
    """Displacements on a square grid within +-this (mm)."""
    grid: int = 5
    """Grid points per axis."""
    acquisitions: int = 3
    """Image pairs averaged per displacement."""
    perturb: list[str] = field(default_factory=list)
    """The cell's conditions (``K=V``, the keys of `vfi trial --perturb`): a
    stereo calibration belongs to its cell, e.g. one whose fixed cameras are
    mounted off the drawing (``mono_mount_err``, ``mono_mount_rot_err_deg``).
    The panel's randomization keys are the routine's own."""
    out: str = "out/calib"
    """Output directory."""


_PANEL_PINS = ("panel_rot_range_deg=0", "panel_pos_range=0", "panel_z_range=0")
"""The panel at its drawing pose, for the displacement grid."""


def _taught_hover(socket: str, seed: int, drawing_pose: bool = True, perturb: tuple[str, ...] = ()):
    """An env of ``socket`` with the plug taught into the target port and
    lifted straight out to the approach height, as an integrator jogs it.
    ``drawing_pose``: the panel at its drawing pose and the socket pose the
    drawing's; otherwise the panel as the episode randomizes it and the
    socket pose where the robot seated the plug (its kinematics: the tool
    frame at the seat, raised by the insertion depth). Returns (env, arm,
    X_Ws, hover pose), or raises ValueError if the insertion failed."""
    from tasks.builders import socket_pose_in_panel
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert
    from vfi.control.motion import move_linear
    from vfi.geometry import make_pose
    from vfi.paths import APPROACH_DZ

    env = make_env(socket, parse_perturb([*perturb, *(_PANEL_PINS if drawing_pose else ())]))
    env.reset(seed=seed)
    u = env
    taught = scripted_insert(u)
    if not taught.success:
        env.close()
        raise ValueError(f"calibrate stereo: teaching the {socket} insertion position in episode {seed} failed "
                         f"({taught.reason})")
    arm = CellArm(u)
    X_seat = arm.tool_pose()
    X0 = X_seat.copy()
    X0[:3, 3] += X0[:3, 2] * (u.connector.insertion_depth + APPROACH_DZ)
    move_linear(arm, X0, speed=0.01)
    if drawing_pose:
        X_Ws = u.cell.X_W_panel_nominal() @ socket_pose_in_panel(u.layout, u.target_index)
    else:
        X_Ws = X_seat @ make_pose(p=np.array([0.0, 0.0, u.connector.insertion_depth]))
    return env, arm, X_Ws, X0


def run_calibrate_stereo(a: CalibrateStereo) -> dict:
    from calibration.stereo import (
        calibration_displacements,
        collect_stereo,
        fit_stereo,
        measure_offset,
        taught_zero,
        teach_image_shift,
    )
    from vfi.calib_io import CalibrationError
    from vfi.config import parse_perturb
    from vfi.perception.approach_measure import PLUG_VISIBLE_MM
    from vfi.perception.approach_model import fixed_views, nominal_mono_cameras, view_yaw_deg

    _check(a.socket, a.seed, a.offset_episodes, a.out, {"--offset-episodes": (a.offset_episodes, 1, 500),
                                                        "--grid": (a.grid, 2, 21), "--acquisitions": (a.acquisitions, 1, 20)})
    for t in a.offset_types:
        get_spec(t)
    if not (np.isfinite(a.half_range_mm) and 0 < a.half_range_mm <= 3):
        raise InputError(f"--half-range-mm {a.half_range_mm}: must be within (0, 3]")
    pinned = [p for p in a.perturb if p.split("=")[0] in {q.split("=")[0] for q in _PANEL_PINS}]
    if pinned:
        raise InputError(f"--perturb {pinned[0]}: the panel's randomization is the calibration's own "
                         "(drawing pose for the grid, the episodes' for the zeros)")
    parse_perturb(a.perturb)
    perturb = tuple(a.perturb)
    # The drawing's cameras: what the calibration is fitted against, whatever the mounts.
    cams = nominal_mono_cameras(parse_perturb([]).panel_xyz)
    env, arm, X_Ws, X0 = _taught_hover(a.socket, a.seed, perturb=perturb)
    u = env
    # First where each camera sees the taught hover against the drawing (its
    # mount's error); every window after is moved by it.
    imgs, cams_w = fixed_views(arm.observe(("mono1", "mono2")).cameras, cams)
    shift = np.array([teach_image_shift(img, cam, arm.tool_pose(), X_Ws, u.connector, vis)
                      for img, cam, vis in zip(imgs, cams_w, PLUG_VISIBLE_MM)])
    cams = [c.shifted(s) for c, s in zip(cams, shift)]
    d, dx, _, ang, failed = collect_stereo(arm, cams, u.connector, X_Ws, X0,
                                           calibration_displacements(a.half_range_mm * 1e-3, a.grid), a.acquisitions)
    cal = dataclasses.replace(fit_stereo(d, dx, a.socket, ang), image_shift_px=shift)
    G_true, prov = u.true_mono_G(), _provenance(u)
    env.close()
    skipped, spread, episodes = {}, {}, []
    for t in a.offset_types:
        # Taught on panels as the episodes randomize them, where the approach
        # step will work; an episode whose teaching fails is skipped and
        # reported, never filled in.
        skipped[t] = []
        for seed in range(a.seed, a.seed + a.offset_episodes):
            try:
                e, arm_t, X_Ws_t, X0_t = _taught_hover(t, seed, drawing_pose=False, perturb=perturb)
            except ValueError as err:
                skipped[t].append(str(err))
                continue
            try:
                dx_t, ang_t = measure_offset(arm_t, cams, e.connector, X_Ws_t, X0_t, a.acquisitions, cal.G)
                episodes.append(dict(socket=t, episode=seed, dx_px=np.where(np.isnan(dx_t), None, dx_t).tolist(),
                                     angle_deg=[float(v) for v in ang_t],
                                     view_yaw_deg=[view_yaw_deg(cam, X0_t) for cam in cams]))
            except CalibrationError as err:
                skipped[t].append(f"episode {seed}: {err}")
            finally:
                e.close()
        taught = [r for r in episodes if r["socket"] == t]
        if not taught:
            raise CalibrationError(f"calibrate stereo: no {t} offset could be taught: {skipped[t][0]}")
        z = taught_zero(*(np.array([r[k] for r in taught], float) for k in ("dx_px", "view_yaw_deg", "angle_deg")))
        # What is left of each episode's offset, per camera and rim, once the
        # yaw line is taken out: kept with the zero (the approach step's gate).
        spread[t] = np.nanstd([np.array(r["dx_px"], float) - z.offset_at(np.array(r["view_yaw_deg"]))
                               for r in taught], axis=0)
        cal.zeros[t] = dataclasses.replace(z, scatter_px=spread[t])
    path = cal.save(os.path.join(a.out, "stereo.json"), prov)
    write_records(os.path.join(a.out, "stereo_samples.jsonl"), [
        *(dict(d_mm=[float(v) * 1e3 for v in dk], dx_px=[float(v) for v in xk], angle_deg=[float(v) for v in ak])
          for dk, xk, ak in zip(d, dx, ang)),
        *(dict(failure=why) for why in failed), *episodes,
        *(dict(socket=t, failure=why) for t, whys in skipped.items() for why in whys)])
    f_true = 1.0 / np.linalg.norm(G_true, axis=1)
    zf = cal.zero_fields()
    return dict(command="calibrate stereo", file=path, samples=cal.n_samples, failed=len(failed),
                image_shift_px=np.round(shift, 1).tolist(),
                factor_um_per_px=[round(float(v) * 1e6, 3) for v in cal.factor_m_per_px],
                factor_true_um_per_px=[round(float(v) * 1e6, 3) for v in f_true],
                factor_err_pct=[round(float(v), 3) for v in (cal.factor_m_per_px / f_true - 1) * 100],
                axis_deg=[round(float(v), 2) for v in cal.axis_deg],
                axis_true_deg=[round(float(v), 2) for v in np.degrees(np.arctan2(G_true[:, 1], G_true[:, 0]))],
                offsets_px={k: np.round(v, 3).tolist() for k, v in zf["offsets_px"].items()},
                offset_episodes_skipped=skipped,
                offset_spread_px={k: np.round(v, 3).tolist() for k, v in spread.items()},
                offset_slopes_px_per_deg={k: np.round(v, 4).tolist() for k, v in zf["offset_slopes_px_per_deg"].items()},
                angle_offsets_deg={k: [round(float(x), 3) for x in v] for k, v in zf["angle_offsets_deg"].items()},
                residual_max_px=[round(float(v), 4) for v in cal.residual_px],
                residual_rms_px=[round(float(v), 4) for v in cal.rms_px],
                accuracy_um=[round(float(v) * 1e6, 1) for v in cal.accuracy_m])
