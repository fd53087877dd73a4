"""Zhang et al.'s pose experiments (IV-D-1): the Table I orientation grid, the
position test, and the ablations on the same frames. Estimate only, no
insertion: the arm is put at the detection pose directly.

Records go through :mod:`vfi.results` (one per frame, every variant's
errors in it, fsynced as they go); a re-run with the same configuration
resumes.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from vfi.errors import InputError
from vfi.geometry import inv, pose_error
from vfi.paths import DEFAULT_CALIB_DIR, calib_path
from vfi.perception.socket_pose import PoseOptions
from vfi.provenance import ROOT, code_version, parse_calib_dir
from vfi.results import ResultsWriter, read_records
from vfi.seeds import DEVELOPMENT, check_evaluation_seeds


@dataclass
class EvalPose:
    """Table I grid (alpha, beta, gamma), position test and ablations of
    Zhang et al.'s pose pipeline on the cell's wrist camera."""

    sockets: list[str] = field(default_factory=lambda: ["rj45", "hdmi"])
    """Socket types to evaluate."""
    angles: list[float] = field(default_factory=lambda: [-10.0, -5.0, 0.0, 5.0, 10.0])
    """Values of each of alpha, beta, gamma (deg): the grid is their cube."""
    trials: int = 10
    """Frames per grid cell (panel position offsets drawn per frame)."""
    positions: int = 100
    """Frames of the position test (random panel positions, zero rotation)."""
    ablation: bool = False
    """Also run the ablation variants on every frame."""
    boxes: str = "detector"
    """Box source: ``detector`` (the shipped detector) or ``truth`` (the true
    box projected from the socket's outline: isolates the pose stages)."""
    calib_dir: str = DEFAULT_CALIB_DIR
    """Directory with wrist.json (checked before the run); 'none' for the
    data-sheet camera (the ablation)."""
    seed: int = DEVELOPMENT.start
    """Seed of the position offsets; frame n uses episode seed + n (not a
    training seed, vfi.seeds)."""
    out: str = "out/eval_pose"
    """Output directory (records.jsonl, table_I.md, heat map, figures)."""


VARIANTS = {
    "espcn": dict(),
    "bicubic": dict(superres="bicubic"),
    "no_sr": dict(superres="none"),
    "no_ransac": dict(ransac=False),
    "no_hole_filling": dict(hole_filling=False),
    "centre_box": dict(centre="box"),
}
"""Ablation variants (PoseOptions changes). Besides these, ``nominal_camera``
(data-sheet K, CAD mount) and ``true_camera`` (the cell's true K and mount: a
perfect calibration, the reference) change the camera parameters, and
``truth_box`` replaces the detector's box by the projected true outline."""


def _frames(a: EvalPose, rng: np.random.Generator):
    """(kind, socket, abg, dxyz, key) of every frame, in a fixed order."""
    for sock in a.sockets:
        for abg in itertools.product(a.angles, repeat=3):
            for k in range(a.trials):
                d = (rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.005, 0.005))
                yield "grid", sock, abg, d, f"grid/{sock}/{abg[0]:g},{abg[1]:g},{abg[2]:g}/{k}"
        for k in range(a.positions):
            d = (rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.005, 0.005))
            yield "position", sock, (0.0, 0.0, 0.0), d, f"position/{sock}/{k}"


def run_eval_pose(a: EvalPose, progress: bool = True) -> dict:
    from tqdm import tqdm

    from policies.vision import WRIST_FILE, detection_pose, wrist_camera
    from tasks import make_env
    from tasks.interface import CellArm
    from tasks.truth_views import true_socket_boxes
    from vfi.cell_calibration import CellCalibration
    from vfi.config import CellConfig, check_range
    from vfi.connectors import get_spec
    from vfi.control.motion import move_linear
    from vfi.eval.trial import episode_context
    from vfi.perception.socket_pose import estimate_socket_pose, world_pose
    from vfi.perception.superres import load_espcn

    if a.boxes not in ("detector", "truth"):
        raise InputError(f"--boxes {a.boxes!r}: expected detector or truth")
    for s in a.sockets:
        get_spec(s)
    for name, v in (("--trials", a.trials), ("--positions", a.positions)):
        check_range(name, v, 0, 10_000)
    if not a.angles or not all(math.isfinite(x) and abs(x) <= 15 for x in a.angles):
        raise InputError(f"--angles {a.angles}: give one or more finite angles within [-15, 15] degrees")
    frames = list(_frames(a, np.random.default_rng(a.seed)))
    split = check_evaluation_seeds(a.seed, max(1, len(frames)))
    calib_dir = calib_path(parse_calib_dir(a.calib_dir))
    cal = CellCalibration.read(calib_dir, (WRIST_FILE,), CellConfig().hardware())
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        raise InputError(f"--out {a.out!r} is a file; give a directory")
    path = os.path.join(a.out, "records.jsonl")
    config = dict({k: v for k, v in asdict(a).items() if k not in ("out", "calib_dir")}, calib_dir=calib_dir,
                  calibration=cal.files, seed_split=split, code_version=code_version())
    K_cal, X_HC_cal, cam_source = wrist_camera(cal)
    sr = load_espcn()
    envs, qdet = {}, {}
    with ResultsWriter(path, config, key="key") as out:
        for n, (kind, sock, abg, dxyz, key) in enumerate(tqdm(frames, desc="eval pose", disable=not progress)):
            if key in out.done:
                continue
            if sock not in envs:
                envs[sock] = make_env(sock, CellConfig())
            u = envs[sock]
            opts = dict(panel_pose=dict(dxyz=dxyz, abg_deg=abg))
            if sock not in qdet:
                u.reset(seed=a.seed, options=opts)
                arm = CellArm(u)
                move_linear(arm, detection_pose(episode_context(u, arm, None, cal), X_HC_cal))
                qdet[sock] = arm.observe().q.copy()
            u.reset(seed=a.seed + n, options=dict(opts, qpos=qdet[sock]))
            arm = CellArm(u)
            ctx = episode_context(u, arm, None, cal)
            obs = arm.observe(("wrist",))
            fr = obs.cameras["wrist"]
            X_Ws_true = u.target_socket_pose
            rec = dict(key=key, kind=kind, socket=sock, abg_deg=list(abg), dxyz=list(dxyz), camera=cam_source,
                       ports=list(u.layout.types), variants={})
            cams = {"calibrated": (K_cal, X_HC_cal)}
            variants = {"espcn": ("calibrated", PoseOptions(), a.boxes)}
            if a.ablation:
                variants.update({k: ("calibrated", PoseOptions(**v), a.boxes) for k, v in VARIANTS.items() if k != "espcn"})
                variants["nominal_camera"] = ("nominal", PoseOptions(), a.boxes)
                variants["true_camera"] = ("true", PoseOptions(), a.boxes)
                if a.boxes == "detector":
                    variants["truth_box"] = ("calibrated", PoseOptions(), "truth")
                cams["nominal"] = wrist_camera(CellCalibration.nominal())[:2]
                cams["true"] = (u.true_intrinsics_opencv("wrist"), inv(_fk(obs.q)) @ u.true_camera_pose("wrist"))
            for name, (cam, po, boxes) in variants.items():
                K, X_HC = cams[cam]
                if boxes == "detector":
                    X_Ws, failure, dt, stages = _policy(po, sr).estimate(ctx, fr, obs.q, K, X_HC, np.random.default_rng(n))
                    rec["variants"][name] = _score(u, X_Ws, failure, dt, stages)
                    continue
                box = true_socket_boxes(u)[u.target_index][1]
                t0 = time.perf_counter()
                est = estimate_socket_pose(fr.image, fr.depth, K, box, options=po, sr_model=sr,
                                           x_ref_C=_x_ref(u.cell, obs.q, X_HC), rng=np.random.default_rng(n),
                                           opening_centre_s=np.array(u.connector.opening_centre))
                X_Ws = None if est.X_Cs is None else world_pose(_fk(obs.q), X_HC, est.X_Cs)
                rec["variants"][name] = _score(u, X_Ws, est.failure, time.perf_counter() - t0, est.stage_s, X_Ws_true)
            out.append(rec)
    for e in envs.values():
        e.close()
    return write_pose_report(read_records(path, required=("config", "key")), a.out, a.angles)


_POLICIES: dict = {}
_MODEL: list = []


def _policy(po: PoseOptions, sr):
    from policies.vision import VisionOnlyPolicy

    if po not in _POLICIES:
        _POLICIES[po] = VisionOnlyPolicy(po, sr_model=sr if po.superres == "espcn" else None)
        _POLICIES[po]._load()
    return _POLICIES[po]


def _fk(q):
    from vfi.control.robot_model import PandaModel

    if not _MODEL:
        _MODEL.append(PandaModel())
    return _MODEL[0].frame_pose(q, "panda_hand")


def _x_ref(cell, q, X_HC):
    return inv(_fk(q) @ X_HC)[:3, :3] @ cell.X_W_panel_nominal()[:3, 0]


def _score(env, X_Ws, failure, t_s, stages, X_true=None) -> dict:
    """eq. 8 against the target (truth boxes) or the nearest true port of the type."""
    out = dict(failure=failure, t_s=t_s, stage_s=stages, eps_pos_mm=None, eps_ori_deg=None)
    if X_Ws is None:
        return out
    cands = [X_true] if X_true is not None else [
        X for t, X in zip(env.layout.types, env.socket_poses()) if t == env.connector.name]
    e_pos, e_ori = min((pose_error(X_Ws, X) for X in cands), key=lambda e: e[0])
    out.update(eps_pos_mm=e_pos * 1e3, eps_ori_deg=math.degrees(e_ori))
    return out


def _stats(v: list) -> dict:
    v = [x for x in v if x is not None]
    if not v:
        return dict(n=0)
    return dict(n=len(v), mean=round(float(np.mean(v)), 3), median=round(float(np.median(v)), 3),
                std=round(float(np.std(v)), 3), p95=round(float(np.percentile(v, 95)), 3), max=round(float(np.max(v)), 3))


PAPER_TABLE_I = os.path.join(ROOT, "docs", "pose", "paper_table_I.json")
"""Zhang et al.'s Table I (mean eps_ori per cell, transcribed), shown beside ours."""

GROSS_MM, GROSS_DEG = 5.0, 10.0
"""An estimate this far off is a gross error (a wrong port or a lost box), not accuracy."""


def _gross(x: dict) -> bool:
    return x["eps_pos_mm"] is not None and (x["eps_pos_mm"] > GROSS_MM or x["eps_ori_deg"] > GROSS_DEG)


def _beside_paper(sock: str, variant: str, M: np.ndarray, A: list[float], label: dict) -> list[str]:
    """Our Table I cells beside the paper's ("ours / paper"), for the
    detector boxes on the paper's grid; nothing if the grid differs."""
    if variant != "espcn" or A != [10.0, 5.0, 0.0, -5.0, -10.0] or not os.path.exists(PAPER_TABLE_I):
        return []
    with open(PAPER_TABLE_I) as fh:
        paper = json.load(fh)["table"].get(sock)
    if paper is None:
        return []
    P = np.array(paper, float)
    lines = [f"## {sock}, {label[variant]} beside Zhang et al.'s Table I: ours / paper (deg); "
             f"means {np.nanmean(M):.2f} / {P.mean():.2f}", "",
             "| beta \\ alpha, gamma | " + " | ".join(f"a{al:g} g{g:g}" for al, g in itertools.product(A, A)) + " |",
             "|---" * (1 + len(A) ** 2) + "|"]
    for i, b in enumerate(A):
        lines.append(f"| {b:g} | " + " | ".join(f"{x:.2f} / {y:.2f}" for x, y in zip(M[i], P[i])) + " |")
    return lines + [""]


def write_pose_report(recs: list[dict], out: str, angles: list[float]) -> dict:
    """Table-I-shaped markdown table, heat map, Fig. 5 error distribution,
    position test and ablation tables; returns the headline figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    socks = sorted({r["socket"] for r in recs})
    A = sorted(angles, reverse=True)
    lines, heat, summary = ["# Zhang et al. pose experiments", ""], {}, {}
    shown = [v for v in ("espcn", "truth_box") if any(v in r["variants"] for r in recs)]
    label = dict(espcn="detector boxes", truth_box="true boxes (the pose stages alone)")
    for s in socks:
        grid = [r for r in recs if r["socket"] == s and r["kind"] == "grid"]
        pos = [r for r in recs if r["socket"] == s and r["kind"] == "position"]
        fail = sum(r["variants"]["espcn"]["failure"] is not None for r in grid + pos)
        summary[s] = dict(grid_eps_ori_deg=_stats([r["variants"]["espcn"]["eps_ori_deg"] for r in grid]),
                          grid_eps_pos_mm=_stats([r["variants"]["espcn"]["eps_pos_mm"] for r in grid]),
                          position_eps_pos_mm=_stats([r["variants"]["espcn"]["eps_pos_mm"] for r in pos]),
                          position_eps_ori_deg=_stats([r["variants"]["espcn"]["eps_ori_deg"] for r in pos]),
                          t_detect_s=_stats([r["variants"]["espcn"]["t_s"] for r in grid + pos]),
                          failures=fail, gross=sum(_gross(r["variants"]["espcn"]) for r in grid + pos),
                          frames=len(grid) + len(pos))
        for v in shown:
            M = np.full((len(A), len(A) * len(A)), np.nan)
            G = np.zeros(M.shape, bool)
            for i, b in enumerate(A):
                for j, (al, g) in enumerate(itertools.product(A, A)):
                    xs = [r["variants"][v] for r in grid if r["abg_deg"] == [al, b, g] and v in r["variants"]]
                    e = [x["eps_ori_deg"] for x in xs if x["eps_ori_deg"] is not None]
                    M[i, j] = np.mean(e) if e else np.nan
                    G[i, j] = any(_gross(x) for x in xs)
            heat[(s, v)] = M
            lines += [f"## {s}, {label[v]}: mean eps_ori (deg) per cell (Table I layout; * a gross error in the cell)", "",
                      "| beta \\ alpha, gamma | " + " | ".join(f"a{al:g} g{g:g}" for al, g in itertools.product(A, A)) + " |",
                      "|---" * (1 + len(A) ** 2) + "|"]
            for i, b in enumerate(A):
                lines.append(f"| {b:g} | " + " | ".join("-" if np.isnan(x) else f"{x:.2f}" + ("*" if gg else "")
                                                        for x, gg in zip(M[i], G[i])) + " |")
            lines.append("")
            lines += _beside_paper(s, v, M, A, label)
    variants = sorted({k for r in recs for k in r["variants"]})
    lines += ["## Summary and ablations (all frames: grid + position test)", "",
              f"Gross: eps_pos > {GROSS_MM:g} mm or eps_ori > {GROSS_DEG:g} deg; 'mean w/o gross' leaves them out.", "",
              "| socket | variant | frames | failures | gross | eps_pos mean / median / p95 (mm) | eps_pos mean w/o gross (mm) "
              "| eps_ori mean / median / p95 (deg) | eps_ori mean w/o gross (deg) | time mean (ms) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    abl = {}
    for s in socks:
        for v in variants:
            rs = [r["variants"][v] for r in recs if r["socket"] == s and v in r["variants"]]
            ep, eo = _stats([x["eps_pos_mm"] for x in rs]), _stats([x["eps_ori_deg"] for x in rs])
            ok = [x for x in rs if not _gross(x)]
            ep_ok, eo_ok = _stats([x["eps_pos_mm"] for x in ok]), _stats([x["eps_ori_deg"] for x in ok])
            nf, ng = sum(x["failure"] is not None for x in rs), sum(_gross(x) for x in rs)
            abl[f"{s}/{v}"] = dict(frames=len(rs), failures=nf, gross=ng, eps_pos_mean_mm=ep.get("mean"),
                                   eps_pos_median_mm=ep.get("median"), eps_ori_mean_deg=eo.get("mean"),
                                   eps_ori_median_deg=eo.get("median"), eps_pos_mean_no_gross_mm=ep_ok.get("mean"),
                                   eps_ori_mean_no_gross_deg=eo_ok.get("mean"))
            tm = 1e3 * np.mean([x["t_s"] for x in rs])
            lines.append(f"| {s} | {v} | {len(rs)} | {nf} | {ng} | {ep.get('mean', '-')} / {ep.get('median', '-')} / "
                         f"{ep.get('p95', '-')} | {ep_ok.get('mean', '-')} | {eo.get('mean', '-')} / {eo.get('median', '-')} / "
                         f"{eo.get('p95', '-')} | {eo_ok.get('mean', '-')} | {tm:.1f} |")
    md = os.path.join(out, "table_I.md")
    with open(md, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    fig, axs = plt.subplots(len(heat), 1, figsize=(14, 2.6 * len(heat)), squeeze=False)
    for ax, (s, v) in zip(axs[:, 0], heat):
        im = ax.imshow(heat[(s, v)], cmap="viridis", vmin=0, vmax=2.0)
        ax.set_yticks(range(len(A)), [f"{b:g}" for b in A])
        ax.set_xticks(range(len(A) ** 2), [f"{g:g}" for _, g in itertools.product(A, A)], fontsize=6)
        for j in range(1, len(A)):
            ax.axvline(j * len(A) - 0.5, color="w", lw=1)
        ax.set_title(f"{s}, {label[v]}: mean eps_ori (deg, colour clipped at 2); blocks alpha = "
                     f"{', '.join(f'{x:g}' for x in A)}; x: gamma; y: beta")
        fig.colorbar(im, ax=ax)
    heat_png = os.path.join(out, "table_I_heatmap.png")
    fig.tight_layout()
    fig.savefig(heat_png, dpi=110)
    plt.close(fig)
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True)
    for ax, (i, nm) in zip(axs, enumerate(("alpha", "beta", "gamma"))):
        for s in socks:
            grid = [r for r in recs if r["socket"] == s and r["kind"] == "grid"]
            for v, ls in zip(shown, ("-", "--")):
                m, sd = [], []
                for x in sorted(angles):
                    e = [r["variants"][v]["eps_ori_deg"] for r in grid if r["abg_deg"][i] == x and v in r["variants"]
                         and r["variants"][v]["eps_ori_deg"] is not None and not _gross(r["variants"][v])]
                    m.append(np.mean(e) if e else np.nan)
                    sd.append(np.std(e) if e else np.nan)
                ax.errorbar(sorted(angles), m, yerr=sd, capsize=3, marker="o", ls=ls, label=f"{s}, {label[v]}")
        ax.set_xlabel(f"{nm} (deg)")
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("eps_ori (deg), mean +- std")
    axs[0].legend(fontsize=7)
    fig.suptitle(f"Fig. 5: orientation error per angle (gross errors > {GROSS_MM:g} mm / {GROSS_DEG:g} deg left out)")
    fig5 = os.path.join(out, "fig5_error_per_angle.png")
    fig.tight_layout()
    fig.savefig(fig5, dpi=110)
    plt.close(fig)
    return dict(command="eval pose", out=out, markdown=md, heatmap=heat_png, fig5=fig5, summary=summary, ablation=abl)
