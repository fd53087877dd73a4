"""The two-camera paper's accuracy tests (section 5): the rig that places the plug at
known offsets from the correct insertion position and measures the truth, as
the paper's X-Y table and CMM did. Reads simulator truth, so it lives in
``tasks/``; the vision it evaluates sees only images and the drawing."""

from __future__ import annotations

import time

import numpy as np

from tasks.interface import CellArm
from tasks.panel_insert import PanelInsertEnv
from vfi.control.motion import move_linear, pre_insertion_pose
from vfi.perception.approach_measure import TaughtZero, approach_estimate, estimate_from_views
from vfi.perception.approach_model import MonoCamera


def work_area_offsets(n: int, half_range: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` horizontal offsets in +-half_range per axis, denser near the
    centre (the paper's steps shrink towards the correct position)."""
    u = rng.uniform(-1, 1, (n, 2))
    return half_range * np.sign(u) * u**2


def plug_tip_error(env: PanelInsertEnv) -> np.ndarray:
    """CMM: plug tip minus target socket centre, world x, y (m)."""
    return (env.plug_pose()[:3, 3] - env.target_socket_pose[:3, 3])[:2]


def plug_inclination(env: PanelInsertEnv) -> np.ndarray:
    """CMM: tilt of the plug axis (tip to cable) about world x and y (rad)."""
    z = env.plug_pose()[:3, 2]
    return np.array([np.arctan2(-z[1], z[2]), np.arctan2(z[0], z[2])])


def measure_at_offsets(env: PanelInsertEnv, cams: list[MonoCamera], offsets: np.ndarray, acquisitions: int,
                       hover_dz: float, G: np.ndarray | None, zero: TaughtZero | None = None,
                       progress=None) -> list[dict]:
    """Hover the plug at each offset from the correct position, take
    ``acquisitions`` image pairs, and record vision against truth."""
    arm = CellArm(env)
    X_Ws = env.target_socket_pose
    X0 = pre_insertion_pose(X_Ws, hover_dz)
    out = []
    for o in offsets:
        X = X0.copy()
        X[:2, 3] += o
        move_linear(arm, X, speed=0.02)
        for _ in range(10):
            arm.step(X)
        X_WT = arm.tool_pose()
        rec = dict(offset_mm=[float(v * 1e3) for v in o], true_E_mm=[float(v * 1e3) for v in plug_tip_error(env)],
                   true_incl_deg=[float(np.degrees(v)) for v in plug_inclination(env)], dx_px=[], plug_px=[],
                   angle_deg=[], E_mm=[], incl_deg=[], pair_ms=[], failure=None)
        meas = []
        for _ in range(acquisitions):
            fr = env.render_cameras(("mono1", "mono2"))
            imgs = [fr["mono1"].image, fr["mono2"].image]
            t0 = time.perf_counter()
            est = approach_estimate([imgs], cams, X_WT, X_Ws, env.connector, G, zero)
            rec["pair_ms"].append((time.perf_counter() - t0) * 1e3)
            if est.failure:
                rec["failure"] = est.failure
                break
            meas.append(est.views)
            rec["dx_px"].append([v.dx_px for v in est.views])
            rec["plug_px"].append([v.plug_shift_px for v in est.views])
            rec["angle_deg"].append([v.plug_angle_deg for v in est.views])
            rec["E_mm"].append([float(v * 1e3) for v in est.E_W])
            rec["incl_deg"].append([float(np.degrees(v)) for v in est.inclination_W])
        if rec["failure"] is None:
            # The acquisitions together, as the approach step takes them
            # (each rim pooled over the acquisitions that found it).
            est = estimate_from_views(meas, cams, X_WT, env.connector, G, zero)
            rec["dx_pooled_px"] = [float(v) for v in est.dx_px]
            rec["E_pooled_mm"] = [float(v * 1e3) for v in est.E_W]
        out.append(rec)
        if progress is not None:
            progress.update(1)
    return out



def capture_trial(env: PanelInsertEnv, seed: int, grasp_mm: float, acquisitions: int, max_iters: int,
                  calib_dir: str | None, grasp: str = "disc") -> dict:
    """One trial of the approach step's acceptance test: default randomization,
    an in-hand offset (which the wrist camera cannot see) uniform in a disc of
    ``grasp_mm`` or, with ``grasp="pads"``, uniform along the finger pads (the
    plug's x) within ``grasp_mm``; the seed-000 coarse pose, the approach step;
    scored by where the plug hangs at hand-over against the true opening of
    the port of the type nearest the coarse pose."""
    from policies.approach import approach_step, load_stereo, nominal_cameras
    from policies.base import EpisodeContext
    from policies.vision import VisionOnlyPolicy
    from tasks.builders import port_poses_in_panel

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
    ctx = EpisodeContext(arm=arm, spec=env.connector, cell=env.cell,
                         X_panel_s_cad=port_poses_in_panel(env.layout),
                         port_types=list(env.layout.types), calib_dir=calib_dir)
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

    rec["coarse_residual_mm"] = [float(v * 1e3) for v in residual(pre_insertion_pose(X_Ws, 0.015))]
    G, zero = load_stereo(ctx)
    res = approach_step(ctx, X_Ws, nominal_cameras(ctx), G, zero, acquisitions, max_iters)
    rec["looks"] = len(res.estimates)
    rec["E_mm"] = [[float(v * 1e3) for v in e.E_W] for e in res.estimates if e.E_W is not None]
    rec["failure"] = res.failure
    if not res.measured:
        return rec
    rr = residual(res.X_WT_final)
    rec["residual_mm"] = [float(v * 1e3) for v in rr]
    rec["captured"] = bool(np.all(np.abs(rr) < cap))
    rec["approach_ms"] = float(res.wall_s * 1e3)
    return rec
