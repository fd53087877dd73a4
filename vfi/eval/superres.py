"""`vfi train superres`: the ESPCN x4 of Zhang et al.'s yaw step from pairs of wrist renders."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tasks import make_env
from vfi.config import check_range
from vfi.seeds import check_training_seeds


@dataclass
class TrainSuperres:
    """Train the ESPCN x4 of the yaw step on pairs of wrist renders (normal
    render with sensor noise -> real 4x-focal render of the same window) and
    report PSNR against bicubic on held-out episodes."""

    pairs: int = 48
    """Training pairs (one per episode)."""
    test_pairs: int = 12
    """Held-out pairs (episodes seeded apart from the training ones)."""
    epochs: int = 60
    """Training epochs."""
    seed: int = 0
    """Seed of the episodes, patches and initial weights."""
    out: str = "checkpoints/espcn_x4.pt"
    """Checkpoint to write."""


def run_train_superres(a: TrainSuperres) -> dict:
    import torch
    from tqdm import tqdm

    from tasks.truth_views import superres_pairs
    from vfi.perception.superres import psnr, save_espcn, train_espcn, upscale

    torch.set_num_threads(1)
    for name, v in (("--pairs", a.pairs), ("--test-pairs", a.test_pairs), ("--epochs", a.epochs)):
        check_range(name, v, 1, 10_000)
    check_training_seeds(a.seed, a.pairs)
    check_training_seeds(a.seed + 50_000, a.test_pairs, "--seed (held-out pairs at seed + 50000)")
    env = make_env("hdmi")
    rng = np.random.default_rng(a.seed)
    lo, hi = superres_pairs(env, tqdm(range(a.seed, a.seed + a.pairs), desc="render train"), rng)
    lo_t, hi_t = superres_pairs(env, tqdm(range(a.seed + 50_000, a.seed + 50_000 + a.test_pairs),
                                                    desc="render test"), rng)
    env.close()
    t = time.time()
    model, losses = train_espcn(lo, hi, epochs=a.epochs, seed=a.seed, progress=lambda r: tqdm(r, desc="train"))
    t_train = time.time() - t
    p_sr = [psnr(upscale(model, x), y) for x, y in zip(lo_t, hi_t)]
    p_bi = [psnr(upscale(None, x, "bicubic"), y) for x, y in zip(lo_t, hi_t)]
    meta = dict(pairs=a.pairs, epochs=a.epochs, seed=a.seed, psnr_test_espcn_db=float(np.mean(p_sr)),
                psnr_test_bicubic_db=float(np.mean(p_bi)), command=f"vfi train superres --pairs {a.pairs} "
                f"--test-pairs {a.test_pairs} --epochs {a.epochs} --seed {a.seed} --out {a.out}")
    save_espcn(model, a.out, meta)
    return dict(command="train superres", out=a.out, train_s=round(t_train, 1), final_loss=round(losses[-1], 6),
                psnr_test_espcn_db=round(float(np.mean(p_sr)), 2), psnr_test_bicubic_db=round(float(np.mean(p_bi)), 2),
                test_pairs=a.test_pairs)
