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
from vfi.perception.approach_model import MonoCamera, fixed_views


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
            imgs, cams_w = fixed_views(env.render_cameras(("mono1", "mono2")), cams)
            t0 = time.perf_counter()
            est = approach_estimate([imgs], cams_w, X_WT, X_Ws, env.connector, G, zero)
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
