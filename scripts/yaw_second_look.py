"""The yaw check and second look of issue 24, section 2, measured per episode.

Each episode (the trial's cell and seed, default perturbations): the
vision-only policy's first look (``locate`` without the second look), then
the second look from above the socket it found, taken for every episode so
that the thresholds can be judged on what the look would have given where
they do not flag. Against the truth (the nearest port of the type): yaw
error about the socket axis and lateral position error of each look.

    .venv/bin/python scripts/yaw_second_look.py --sockets hdmi usb-a rj45 --episodes 40 --seed 8000 \\
        --out out/yaw_check/8000.jsonl

prints the table of docs/socket_pose.md: first look (before), the policy
(the second look where the check flags: after) and the second look always.
Development seeds only (vfi.seeds).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

BIG_DEG, GOOD_DEG = 1.5, 1.0
"""A yaw error above BIG_DEG is one the check should flag; below GOOD_DEG one it should not."""


def _errors(env, X_Ws) -> tuple[float, float]:
    """(yaw error deg, lateral position error mm) against the nearest true port of the type."""
    from vfi.geometry import inv

    socks = [X for t, X in zip(env.layout.types, env.socket_poses()) if t == env.connector.name]
    X_true = min(socks, key=lambda X: np.linalg.norm(X[:3, 3] - X_Ws[:3, 3]))
    D = inv(X_true) @ X_Ws
    return float(np.degrees(np.arctan2(D[1, 0], D[0, 0]))), float(np.hypot(D[0, 3], D[1, 3]) * 1e3)


def run(sockets: list[str], episodes: int, seed: int, out: str, calib_dir: str) -> list[dict]:
    import torch

    from policies.vision import VisionOnlyPolicy, wrist_camera
    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.config import CellConfig
    from vfi.eval.trial import episode_context
    from vfi.paths import WRIST_FILE, calib_path
    from vfi.provenance import parse_calib_dir
    from vfi.seeds import check_evaluation_seeds

    if check_evaluation_seeds(seed, episodes) != "development":
        raise SystemExit("thresholds are looked at on development seeds only")
    torch.set_num_threads(1)
    pol = VisionOnlyPolicy(second_look=False)
    pol._load()
    cal = CellCalibration.read(calib_path(parse_calib_dir(calib_dir)), (WRIST_FILE,), CellConfig().hardware())
    K, X_HC, _ = wrist_camera(cal)
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    recs = []
    with open(out, "w") as fh:
        for sock in sockets:
            env = make_env(sock, CellConfig())
            for s in range(seed, seed + episodes):
                env.reset(seed=s)
                ctx = episode_context(env, CellArm(env), pol, cal)
                t0 = time.perf_counter()
                X1, t_det, failure, extra = pol.locate(ctx)
                rec = dict(socket=sock, seed=s, failure=failure, first_wall_s=time.perf_counter() - t0, t_detect_s=t_det)
                if X1 is not None:
                    t0 = time.perf_counter()
                    X2, dt = pol.look_again(ctx, X1, K, X_HC, np.random.default_rng(s), extra)
                    rec.update({k: v for k, v in extra.items() if k not in ("stage_s", "camera")},
                               first=_errors(env, X1), second=_errors(env, X2) if extra["second_look"] == "taken" else None,
                               second_wall_s=time.perf_counter() - t0, second_t_detect_s=dt)
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                recs.append(rec)
            env.close()
    return recs


def _row(name: str, rs: list[dict]) -> str:
    ok = [r for r in rs if r.get("first") is not None]
    e0 = np.abs([r["first"][0] for r in ok])
    flag = np.array([r["yaw_flag"] for r in ok])
    e2 = np.abs([(r["second"] or r["first"])[0] for r in ok])
    e1 = np.where(flag, e2, e0)
    big, good = e0 > BIG_DEG, e0 < GOOD_DEG

    def dist(e):
        return f"{np.median(e):.2f} / {np.percentile(e, 95):.2f} / {e.max():.2f}"

    sec = [r for r in ok if r["yaw_flag"]]
    wall = np.mean([r["second_wall_s"] for r in sec]) if sec else math.nan
    move = np.mean([r["second_look_move_s"] for r in sec]) if sec else math.nan
    det = np.mean([r["second_t_detect_s"] for r in sec]) * 1e3 if sec else math.nan
    return (f"| {name} | {len(ok)} ({len(rs) - len(ok)} failed) | {flag.sum()} | {flag[big].sum()}/{big.sum()} | "
            f"{flag[good].sum()}/{good.sum()} | {dist(e0)} | **{dist(e1)}** | {dist(e2)} | {(e0 > BIG_DEG).sum()} → "
            f"{(e1 > BIG_DEG).sum()} | {np.mean([r['first_wall_s'] for r in ok]):.2f} s | {wall:.2f} s ({move:.2f} s robot, "
            f"{det:.0f} ms detect + pose) |")


def table(recs: list[dict]) -> str:
    head = ("| type | episodes | flagged | flagged of yaw err > 1.5° | flagged of < 1.0° | first look: |yaw err| "
            "median / p95 / max (°) | policy (second look where flagged) | second look always | > 1.5° before → after "
            "| first look wall | second look wall, flagged |\n|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [_row(s, [r for r in recs if r["socket"] == s]) for s in dict.fromkeys(r["socket"] for r in recs)]
    return "\n".join([head, *rows, _row("all", recs)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sockets", nargs="+", default=["hdmi", "usb-a", "rj45"])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=8000)
    ap.add_argument("--calib-dir", default="calibration/data")
    ap.add_argument("--out", default="out/yaw_check/records.jsonl")
    ap.add_argument("--table-only", action="store_true", help="print the table of an existing --out")
    a = ap.parse_args()
    if a.table_only:
        with open(a.out) as fh:
            recs = [json.loads(line) for line in fh]
    else:
        recs = run(a.sockets, a.episodes, a.seed, a.out, a.calib_dir)
    print(table(recs))


if __name__ == "__main__":
    main()
