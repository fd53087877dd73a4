"""`vfi dataset detector`, `vfi train detector`, `vfi eval detector` (Zhang et al. III-A)."""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import dataclass, field

import numpy as np

from vfi.config import check_range, parse_perturb
from vfi.errors import InputError
from vfi.provenance import command_line
from vfi.seeds import check_evaluation_seeds, check_training_seeds


@dataclass
class DatasetDetector:
    """Render the detector's data set from the cell (Zhang et al. III-A): wrist RGB
    images across the randomization and viewpoints around the detection pose,
    one box + type per socket in view; PNGs + labels.json in DIR."""

    n: int = 100
    """Images (Zhang et al.: 100, split 72 train / 18 val / 10 test)."""
    seed: int = 0
    """First episode seed; image i uses episode seed + i."""
    out: str = "out/detector_data"
    """Output directory."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE (see vfi.config.CellConfig)."""


def run_dataset_detector(a: DatasetDetector) -> dict:
    from tqdm import tqdm

    from tasks.datasets import render_dataset

    check_range("--n", a.n, 1, 100_000)
    check_training_seeds(a.seed, a.n)
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        raise InputError(f"--out {a.out!r} is a file; give a directory")
    res = render_dataset(a.out, a.n, a.seed, cell=parse_perturb(a.perturb), progress=lambda it: tqdm(it, desc="render"))
    return dict(command="dataset detector", out=a.out, seed=a.seed, **res)


def _fig(v: float) -> float | None:
    """A figure for the JSON line: 4 decimals, None where undefined (NaN)."""
    return None if v != v else round(v, 4)


@dataclass
class TrainDetector:
    """Train the socket detector from scratch on a data set from `vfi dataset
    detector` (train split; the best validation mAP@0.5 is kept) and write the
    checkpoint."""

    data: str = "out/detector_data"
    """Data set directory (labels.json + PNGs)."""
    out: str = "checkpoints/detector.pt"
    """Checkpoint path."""
    seed: int = 0
    """Initialisation and augmentation seed."""
    iters: int = 3600
    """Optimizer steps (batches of 8 crops)."""
    widths: tuple[int, int, int] = (32, 64, 96)
    """Network channels at strides 4, 8, 16."""
    threads: int = 1
    """Torch CPU threads (the machine is shared)."""


def run_train_detector(a: TrainDetector) -> dict:

    import torch
    from tqdm import tqdm

    from vfi.perception.detector import save_detector
    from vfi.perception.detector_data import load_dataset
    from vfi.perception.detector_train import TrainConfig, evaluate, train_detector

    torch.set_num_threads(a.threads)
    data = load_dataset(a.data)
    command = command_line()
    det, log = train_detector(data, TrainConfig(iters=a.iters, widths=a.widths), a.seed, command,
                              progress=lambda it: tqdm(it, desc="train"))
    path = save_detector(det, a.out)
    val = evaluate(det, data, "val")
    test = evaluate(det, data, "test") if data.split("test") else None
    return dict(command="train detector", out=str(path), data=a.data, seed=a.seed, n_train=len(data.split("train")),
                n_val=len(data.split("val")), n_test=len(data.split("test")), train_time_s=log["train_time_s"],
                val_map50=_fig(val["map50"]), val_type_accuracy=_fig(val["type_accuracy"]),
                test_map50=None if test is None else _fig(test["map50"]), size_bytes=os.path.getsize(path),
                curve=log["log"])


@dataclass
class EvalDetector:
    """Score a detector checkpoint on fresh renders (episode seeds not used in
    its training): mAP@0.5 per type and mean, type accuracy, and time per
    image on one core."""

    n: int = 200
    """Fresh images to render (or the size of --data if given)."""
    seed: int = 100000
    """First episode seed of the fresh renders (must not overlap training)."""
    out: str = "out/detector_eval"
    """Output directory (the renders, eval.json)."""
    checkpoint: str = "checkpoints/detector.pt"
    """Checkpoint to score."""
    data: str | None = None
    """Score on an existing data set instead of rendering (all its images)."""


def run_eval_detector(a: EvalDetector) -> dict:
    import torch
    from tqdm import tqdm

    from vfi.perception.detector import load_detector
    from vfi.perception.detector_data import load_dataset
    from vfi.perception.detector_train import score_detections

    if a.data is None:
        check_range("--n", a.n, 1, 100_000)
        check_evaluation_seeds(a.seed, a.n)
    torch.set_num_threads(1)
    det = load_detector(a.checkpoint)
    if a.data is None:
        from tasks.datasets import render_dataset

        render_dataset(a.out, a.n, a.seed, splits=(0.0, 0.0), progress=lambda it: tqdm(it, desc="render"))
    data = load_dataset(a.data or a.out)
    overlap = {im.episode_seed for im in data.images} & set(det.meta["train_seeds"])
    if overlap:
        raise InputError(f"{len(overlap)} evaluation episode seeds were used in training (e.g. {min(overlap)}): "
                         "choose fresh seeds with --seed")
    per, times = [], []
    for im in tqdm(data.images, desc="detect"):
        rgb = data.load_rgb(im)
        t = time.perf_counter()
        dets = det.detect(rgb, 0.05)
        times.append(time.perf_counter() - t)
        per.append((dets, im))
    m = score_detections(per, data.types)
    res = dict(command="eval detector", checkpoint=a.checkpoint, data=a.data or a.out, n_images=len(data.images),
               first_seed=min(im.episode_seed for im in data.images), map50=_fig(m["map50"]),
               ap50={k: _fig(v) for k, v in m["ap50"].items()}, type_accuracy=_fig(m["type_accuracy"]),
               n_sockets=m["n_gt"], confusion=m["confusion"], ms_per_image_median=round(1e3 * statistics.median(times), 1),
               ms_per_image_p90=round(1e3 * float(np.percentile(times, 90)), 1), threads=1)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(res, f, indent=1)
    return res
