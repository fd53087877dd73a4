"""`vfi eval approach`: the two-camera paper's tests (section 6) in the cell.

The rig (``tasks.approach_rig``) places the plug at known offsets and records
vision against the truth; the figures are pure functions of its records:
accuracy as the largest distance of samples from the least-squares line,
repeatability over the repeated acquisitions at one position, inclination
error, and the paper's Fig. 6 (pixels against millimetres) as a PNG. The
capture test runs Zhang et al.'s coarse pose and the approach step as the
policy does and scores where the plug hangs at hand-over.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Literal

import numpy as np

from tasks import make_env
from vfi.cell_calibration import CellCalibration
from vfi.config import check_range, parse_perturb
from vfi.connectors import get_spec
from vfi.errors import InputError
from vfi.eval.stats import wilson_interval
from vfi.paths import APPROACH_DZ, DEFAULT_CALIB_DIR, calib_path
from vfi.provenance import code_version, parse_calib_dir
from vfi.results import ResultsWriter, write_records
from vfi.seeds import DEVELOPMENT, check_evaluation_seeds


def _ok(records: list[dict]) -> list[dict]:
    return [r for r in records if r["failure"] is None and r["dx_px"]]


def _line_figures(E_true: np.ndarray, per_point: list[np.ndarray], pooled: np.ndarray, n_acq: int) -> dict:
    """One camera's linear fit of pixels (``pooled``, one per position) on the
    true 2-D offset (m): its factor and axis, the accuracy (max distance of
    a sample from the fit, in um) with all and with the first acquisition
    (``per_point[k]``: position k's acquisitions), the rms, and the
    repeatability (pooled std over single acquisitions, px)."""
    A = np.column_stack([E_true, np.ones(len(E_true))])
    coef, *_ = np.linalg.lstsq(A, pooled, rcond=None)
    factor = 1.0 / np.linalg.norm(coef[:2])
    res = pooled - A @ coef
    res_first = np.array([d[0] for d in per_point]) - A @ coef
    rep = np.sqrt(np.mean([np.var(d, ddof=1) for d in per_point if len(d) > 1])) if n_acq > 1 else None
    return dict(factor_um_per_px=round(factor * 1e6, 3), axis_deg=round(float(np.degrees(np.arctan2(coef[1], coef[0]))), 2),
                accuracy_um=round(float(np.abs(res).max() * factor * 1e6), 1),
                accuracy_single_um=round(float(np.abs(res_first).max() * factor * 1e6), 1),
                rms_um=round(float(np.sqrt(np.mean(res**2)) * factor * 1e6), 1),
                repeatability_px=None if rep is None else round(float(rep), 4))


def position_summary(records: list[dict]) -> dict:
    """Per camera: the linear fit of Delta X_i (all acquisitions, as the
    approach step pools them: ``dx_pooled_px``; older records, their mean) on
    the true 2-D offset (`_line_figures`); and the error of E (pooled).
    ``plug_only``: the same figures of the plug's reference line alone, as
    the two-camera paper measured them ("during tests the peg error has been considered
    only", section 4: the hole is still, and its own line is a second,
    separate measurement), where the records hold it (``plug_px``)."""
    ok = _ok(records)
    if len(ok) < 4:
        return dict(n=len(records), n_ok=len(ok), failures=[r["failure"] for r in records if r["failure"]][:5])
    E_true = np.array([r["true_E_mm"] for r in ok]) * 1e-3
    dx_all = [np.array(r["dx_px"]) for r in ok]
    dx_mean = np.array([r.get("dx_pooled_px", d.mean(axis=0)) for r, d in zip(ok, dx_all)])
    n_acq = int(min(len(d) for d in dx_all))
    out = dict(n=len(records), n_ok=len(ok), acquisitions=n_acq)
    for i in range(2):
        out[f"camera{i + 1}"] = _line_figures(E_true, [d[:, i] for d in dx_all], dx_mean[:, i], n_acq)
    if all(r.get("plug_px") for r in ok):
        plug = [np.array(r["plug_px"]) for r in ok]
        out["plug_only"] = {f"camera{i + 1}": _line_figures(E_true, [p[:, i] for p in plug],
                                                             np.array([p[:, i].mean() for p in plug]), n_acq)
                            for i in range(2)}
    E_est = np.array([r.get("E_pooled_mm", np.mean(r["E_mm"], axis=0)) for r in ok]) * 1e-3
    err = E_est - E_true
    out["E_error_um"] = dict(mean=[round(float(v), 1) for v in err.mean(axis=0) * 1e6],
                             max_abs=[round(float(v), 1) for v in np.abs(err).max(axis=0) * 1e6],
                             std=[round(float(v), 1) for v in err.std(axis=0) * 1e6])
    pair_ms = np.concatenate([r["pair_ms"] for r in ok])
    out["pair_ms_median"] = round(float(np.median(pair_ms)), 2)
    return out


def inclination_summary(records: list[dict]) -> dict:
    """Mean error (norm of estimated minus true tilt, mean of acquisitions)
    and repeatability (pooled std of the tilt over acquisitions), degrees;
    both from both views (the two-camera paper used one view: ~12 deg mean, 2-3 deg)."""
    ok = _ok(records)
    if not ok:
        return dict(n=len(records), n_ok=0)
    est = [np.array(r["incl_deg"]) for r in ok]
    true = np.array([r["true_incl_deg"] for r in ok])
    err = np.linalg.norm(np.array([e.mean(axis=0) for e in est]) - true, axis=1)
    err_single = np.linalg.norm(np.array([e[0] for e in est]) - true, axis=1)
    rep = np.sqrt(np.mean([np.var(e, axis=0, ddof=1).sum() for e in est if len(e) > 1])) if len(est[0]) > 1 else None
    return dict(n=len(records), n_ok=len(ok), true_tilt_deg=round(float(np.linalg.norm(true.mean(axis=0))), 2),
                mean_error_deg=round(float(err.mean()), 3), max_error_deg=round(float(err.max()), 3),
                mean_error_single_deg=round(float(err_single.mean()), 3),
                repeatability_deg=None if rep is None else round(float(rep), 3))


def plot_fig6(records: list[dict], path: str) -> str:
    """The two-camera paper Fig. 6: each camera's Delta X_i (px) against the true X_w and
    Y_w offsets (mm) of the samples, with the fitted line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = _ok(records)
    E = np.array([r["true_E_mm"] for r in ok])
    dx = np.array([np.mean(r["dx_px"], axis=0) for r in ok])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for i, ax in enumerate(axes):
        for j, (lab, mk) in enumerate((("X_w", "o"), ("Y_w", "x"))):
            ax.plot(dx[:, i], E[:, j], mk, ms=4, label=f"{lab} (mm)")
        k = np.argmax(np.abs(np.corrcoef(dx[:, i], E.T)[0, 1:]))
        c = np.polyfit(dx[:, i], E[:, k], 1)
        xs = np.linspace(dx[:, i].min(), dx[:, i].max(), 2)
        ax.plot(xs, np.polyval(c, xs), "k-", lw=1, label=f"fit: {c[0] * 1e3:.1f} um/px")
        ax.set_xlabel(f"camera {i + 1}: Delta X_{i + 1} (px)")
        ax.set_ylabel("plug offset (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"The two-camera paper Fig. 6 in the cell: {len(ok)} positions, +-2 mm work area")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass
class EvalApproach:
    """The two-camera paper's tests (section 5-6) in the cell: the position test (plug at
    positions over a +-2 mm work area around the insertion position, finer
    near the centre, several acquisitions each; Fig. 6 as a PNG, accuracy,
    repeatability), the inclination test (positions at constant plug
    inclination), both with the panel square to the cameras as in the paper,
    and the capture test of the approach step."""

    socket: str = "rj45"
    """Plug/socket type."""
    seed: int = DEVELOPMENT.start
    """Episode seed of the rig (and of the work-area positions); first seed of
    the capture test's trials. Not a training seed (vfi.seeds)."""
    points: int = 72
    """Positions of the position test (the paper: 72); 0 skips it."""
    incl_points: int = 194
    """Positions of the inclination test (the paper: 194); 0 skips it."""
    incl_deg: float = 3.0
    """Constant in-hand inclination of the plug in the inclination test (degrees, at most 5)."""
    acquisitions: int = 3
    """Image pairs per position (the paper: three)."""
    half_range_mm: float = 2.0
    """Half-width of the work area (mm, in (0, 3])."""
    capture_trials: int = 0
    """Trials of the capture test (default randomization, Zhang et al.'s coarse
    pose, in-hand offset up to capture_grasp_mm); 0 skips it."""
    capture_grasp_mm: float = 1.5
    """Largest in-hand plug offset of the capture test (mm, at most 3)."""
    capture_grasp: Literal["disc", "pads"] = "disc"
    """In-hand offset of the capture test: uniform in a disc in the plug's
    cross-section, or along the finger pads only (the plug's long side; a
    parallel gripper centres the plug between its jaws)."""
    capture_acquisitions: int = 1
    """Image pairs per look in the capture test."""
    calib_dir: str = DEFAULT_CALIB_DIR
    """Calibration files: stereo.json for every test, wrist.json too for the
    capture test; 'none' for the drawing's G and the data-sheet wrist camera."""
    out: str = "out/approach"
    """Output directory."""


def _check(a: EvalApproach) -> tuple[str | None, dict, str]:
    """Every option checked before anything is built: (calib dir, hashes, seed range)."""
    get_spec(a.socket)
    for name, v, lo, hi in (("--points", a.points, 0, 10_000), ("--incl-points", a.incl_points, 0, 10_000),
                            ("--capture-trials", a.capture_trials, 0, 100_000), ("--acquisitions", a.acquisitions, 1, 20),
                            ("--capture-acquisitions", a.capture_acquisitions, 1, 20)):
        check_range(name, v, lo, hi)
    for name, v, hi in (("--half-range-mm", a.half_range_mm, 3.0), ("--incl-deg", a.incl_deg, 5.0),
                        ("--capture-grasp-mm", a.capture_grasp_mm, 3.0)):
        if not (np.isfinite(v) and 0 <= v <= hi) or (name == "--half-range-mm" and v == 0):
            raise InputError(f"{name} {v}: must be within {'(0' if name == '--half-range-mm' else '[0'}, {hi}]")
    split = check_evaluation_seeds(a.seed, max(1, a.capture_trials))
    calib_dir = calib_path(parse_calib_dir(a.calib_dir))
    files = ("stereo.json",) + (("wrist.json",) if a.capture_trials else ())
    cal = CellCalibration.read(calib_dir, files, parse_perturb([]).hardware())
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        raise InputError(f"--out {a.out!r} is a file; give a directory")
    return calib_dir, cal, split


def _run_rig(a: EvalApproach, calibration: CellCalibration, n: int, grasp_error: dict, name: str) -> list[dict]:
    from tqdm import tqdm

    from tasks.approach_rig import measure_at_offsets, work_area_offsets
    from vfi.perception.approach_model import nominal_mono_cameras

    cal = calibration.stereo
    env = make_env(a.socket, parse_perturb(["panel_rot_range_deg=0"]))
    env.reset(seed=a.seed, options=dict(panel_pose=dict(dxyz=(0.0, 0.0, 0.0), abg_deg=(0.0, 0.0, 0.0)),
                                        grasp_error=grasp_error))
    cams = nominal_mono_cameras(env.cell.panel_xyz)
    offsets = work_area_offsets(n, a.half_range_mm * 1e-3, np.random.default_rng([a.seed, len(name)]))
    with tqdm(total=n, desc=name) as bar:
        recs = measure_at_offsets(env, cams, offsets, a.acquisitions, APPROACH_DZ, None if cal is None else cal.G,
                                  None if cal is None else cal.zero(a.socket), bar)
    env.close()
    write_records(os.path.join(a.out, f"{name}.jsonl"), recs)
    return recs


def run_eval_approach(a: EvalApproach) -> dict:
    import json

    calib_dir, cal, split = _check(a)
    os.makedirs(a.out, exist_ok=True)
    res = dict(command="eval approach", socket=a.socket, seed=a.seed, seed_split=split, calib_dir=calib_dir,
               calibration=cal.files)
    if a.points:
        pos = _run_rig(a, cal, a.points, dict(dxy=(0.0, 0.0), rotvec=(0.0, 0.0, 0.0)), "position")
        res["position"] = position_summary(pos)
        res["fig6"] = plot_fig6(pos, os.path.join(a.out, "fig6.png")) if res["position"].get("n_ok", 0) >= 4 else None
    if a.incl_points:
        t = np.radians(a.incl_deg) / np.sqrt(2)
        inc = _run_rig(a, cal, a.incl_points, dict(dxy=(0.0, 0.0), rotvec=(t, t, 0.0)), "inclination")
        res["inclination"] = inclination_summary(inc)
    if a.capture_trials:
        res["capture"] = _run_capture(a, calib_dir, cal)
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(res, f, indent=1)
    return res


def _run_capture(a: EvalApproach, calib_dir: str | None, calibration: CellCalibration) -> dict:
    from tqdm import tqdm

    config = dict(socket=a.socket, grasp=a.capture_grasp, grasp_mm=a.capture_grasp_mm,
                  acquisitions=a.capture_acquisitions, calib_dir=calib_dir, calibration=calibration.files,
                  code_version=code_version())
    seeds = range(a.seed, a.seed + a.capture_trials)
    with ResultsWriter(os.path.join(a.out, "capture.jsonl"), config, key="seed") as out:
        todo = [s for s in seeds if s not in out.done]
        env = make_env(a.socket) if todo else None
        for seed in tqdm(todo, desc="capture"):
            out.append(capture_trial(env, seed, a.capture_grasp_mm, a.capture_acquisitions, 3, calibration,
                                     grasp=a.capture_grasp))
        if env is not None:
            env.close()
        rs = [out.done[s] for s in seeds]
    return capture_summary(rs, get_spec(a.socket).capture_range)


def capture_summary(rs: list[dict], capture_range) -> dict:
    """Captured count with its Wilson interval, the residual's 95th
    percentile, how often the coarse pose alone was in range, failures, and
    the fixed cameras' yaw reading (`vfi.perception.approach_yaw`) against
    the truth: its error's median and 95th percentile, the coarse pose's
    own yaw error's, the share within two of its sigmas."""
    k = sum(r["captured"] for r in rs)
    lo, hi = wilson_interval(k, len(rs))
    res = np.abs([r["residual_mm"] for r in rs if r["residual_mm"] is not None])
    coarse = np.abs([r["coarse_residual_mm"] for r in rs if r["coarse_residual_mm"] is not None])
    fails: dict[str, int] = {}
    for r in rs:
        if r["failure"]:
            fails[r["failure"][:60]] = fails.get(r["failure"][:60], 0) + 1
    yaw = [(r["yaw_deg"] - r["true_yaw_deg"], r["yaw_sigma_deg"]) for r in rs if r.get("yaw_deg") is not None]
    yaw_err = np.abs([e for e, _ in yaw])
    yaw_fig = None if not yaw else dict(
        n=len(yaw), err_p50_deg=round(float(np.median(yaw_err)), 3), err_p95_deg=round(float(np.percentile(yaw_err, 95)), 3),
        coarse_err_p95_deg=round(float(np.percentile(np.abs([r["true_yaw_deg"] for r in rs
                                                             if r.get("yaw_deg") is not None]), 95)), 3),
        within_2_sigma=round(float(np.mean([abs(e) <= 2 * s for e, s in yaw])), 3))
    return dict(n=len(rs), captured=k, rate=k / len(rs), ci95=[round(lo, 4), round(hi, 4)], yaw=yaw_fig,
                residual_p95_mm=[round(float(v), 3) for v in np.percentile(res, 95, axis=0)] if len(res) else None,
                coarse_in_range=int(np.sum(np.all(coarse < np.array(capture_range) * 1e3, axis=1))) if len(coarse) else 0,
                looks_mean=round(float(np.mean([r["looks"] for r in rs])), 2), failures=fails)


def capture_trial(env, seed: int, grasp_mm: float, acquisitions: int, max_iters: int,
                  calibration: CellCalibration, grasp: str = "disc") -> dict:
    """One trial of the approach step's acceptance test: default randomization,
    an in-hand offset (which the wrist camera cannot see) uniform in a disc of
    ``grasp_mm`` or, with ``grasp="pads"``, uniform along the finger pads (the
    plug's x) within ``grasp_mm``; Zhang et al.'s coarse pose, the approach step;
    scored by where the plug hangs at hand-over against the true opening of
    the port of the type nearest the coarse pose."""
    from policies.approach import approach_step, fixed_cameras
    from policies.vision import VisionOnlyPolicy
    from tasks.interface import CellArm
    from vfi.eval.trial import episode_context

    if grasp not in ("disc", "pads"):
        raise ValueError(f"unknown in-hand offset model {grasp!r}; known: disc, pads")
    rng = np.random.default_rng([seed, 5])
    r, a = grasp_mm * 1e-3 * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
    if grasp == "pads":
        # The same draw's offset, all of it along the pads (sign from the angle).
        a = 0.0 if np.cos(a) >= 0 else np.pi
        r = grasp_mm * 1e-3 * abs(2 * rng.random() - 1)
    env.reset(seed=seed, options=dict(grasp_error=dict(dxy=(r * np.cos(a), r * np.sin(a)), rotvec=(0.0, 0.0, 0.0))))
    arm = CellArm(env)
    ctx = episode_context(env, arm, None, calibration)
    X_Ws, _, failure, _ = VisionOnlyPolicy().locate(ctx)
    rec = dict(seed=seed, grasp=grasp, acquisitions=acquisitions, grasp_mm=float(r * 1e3),
               coarse_failure=failure, failure=None, looks=0, captured=False,
               residual_mm=None, coarse_residual_mm=None)
    if X_Ws is None:
        rec["failure"] = f"coarse: {failure}"
        return rec
    X_TP = np.linalg.inv(env.X_HP_nominal) @ env.X_HP_true
    # Scored against the port of the target type the coarse pose went for:
    # the cell's success is a seat in any port of the type (the leftmost may
    # have been missed by the detector and another taken).
    ports = [X for t, X in zip(env.layout.types, env.socket_poses()) if t == env.connector.name]
    X_true = min(ports, key=lambda X: np.linalg.norm(X[:3, 3] - X_Ws[:3, 3]))
    cap = np.array(env.connector.capture_range)

    def residual(X_WT):
        return (np.linalg.inv(X_true) @ X_WT @ X_TP)[:2, 3]

    from vfi.control.motion import pre_insertion_pose

    rec["coarse_residual_mm"] = [float(v * 1e3) for v in residual(pre_insertion_pose(X_Ws, APPROACH_DZ))]
    cams, G, zero = fixed_cameras(ctx)
    res = approach_step(ctx, X_Ws, cams, G, zero, acquisitions, max_iters)
    rec["looks"] = len(res.estimates)
    rec["E_mm"] = [[float(v * 1e3) for v in e.E_W] for e in res.estimates if e.E_W is not None]
    rec["failure"] = res.failure
    if not res.measured:
        return rec
    rr = residual(res.X_WT_final)
    rec["residual_mm"] = [float(v * 1e3) for v in rr]
    rec["captured"] = bool(np.all(np.abs(rr) < cap))
    rec["approach_ms"] = float(res.wall_s * 1e3)
    # The fixed cameras' reading of the socket's yaw against the coarse pose
    # (the rims' slopes), against the truth's.
    y = res.estimates[-1].yaw
    R = (np.linalg.inv(X_Ws) @ X_true)[:3, :3]
    rec["true_yaw_deg"] = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
    rec["yaw_deg"] = None if y is None or y.yaw_deg is None else float(y.yaw_deg)
    rec["yaw_sigma_deg"] = None if rec["yaw_deg"] is None else float(y.sigma_deg)
    return rec
