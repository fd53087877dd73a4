"""The force dataset: one record per probing press, JSON Lines through
``vfi.eval.results`` (appendable, resumable; every record carries the
collection's metadata under ``config``).

A record holds the press's features (``ProbeReading.features``), whether it
seated, the joint state, and the plug's offset from the opening at the press
(plug minus opening, socket frame: x, y in mm, yaw about the socket axis in
degrees) twice: ``label_vision``, what the vision system measured (the
two-camera look at the hover plus the displacement the arm made since; the yaw
from the commanded rotation about the taught seat, which no camera measures),
and ``label_truth``, the simulator's, kept for analysis and for the
``--labels truth`` ablation only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.eval.results import ResultsError, read_records

SCHEMA = "vfi.force_dataset"
VERSION = 1
N_FEATURES = 8
LABELS = ("vision", "truth")


@dataclass
class ForceData:
    """The stalled presses of one or more dataset files, as arrays."""

    X: np.ndarray
    """(n, N_FEATURES) features."""
    Y: np.ndarray
    """(n, 3) labels of the chosen source: offset x, y (mm), yaw (deg)."""
    Y_truth: np.ndarray
    """(n, 3) the truth's labels (analysis only)."""
    episode: np.ndarray
    """(n,) episode seed of each press (splits keep episodes whole)."""
    labels: str
    meta: dict
    """The collection's metadata (the first file's ``config``)."""


def _check_record(rec: dict, path: str) -> None:
    cfg = rec.get("config", {})
    if cfg.get("schema") != SCHEMA or cfg.get("version") != VERSION:
        raise ResultsError(f"{path}: not a {SCHEMA} v{VERSION} file (schema {cfg.get('schema')!r}, "
                           f"version {cfg.get('version')!r})")
    for key, n in (("features", N_FEATURES), ("label_vision", 3), ("label_truth", 3)):
        v = rec.get(key)
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and np.isfinite(x) for x in v)):
            raise ResultsError(f"{path}: record {rec.get('key')!r}: {key} must be {n} finite numbers")


def load_force_data(paths: list[str], labels: str = "vision") -> ForceData:
    """Stalled presses of ``paths`` (seated and failed presses carry no
    correction); a foreign or corrupt file, files of different collection
    settings, or no presses at all are clear errors."""
    if labels not in LABELS:
        raise ValueError(f"--labels {labels!r}: expected one of {', '.join(LABELS)}")
    rows, meta = [], None
    for p in paths:
        recs = read_records(p, required=("config", "key"))
        if not recs:
            raise ResultsError(f"{p}: no force samples")
        for r in recs:
            _check_record(r, p)
        m = {k: v for k, v in recs[0]["config"].items() if k not in ("seeds", "command", "code_version")}
        if meta is None:
            meta = recs[0]["config"]
        elif m != {k: v for k, v in meta.items() if k not in ("seeds", "command", "code_version")}:
            raise ResultsError(f"{p}: collected with other settings than {paths[0]}")
        rows += [r for r in recs if not r["seated"] and r["failure"] is None]
    if not rows:
        raise ResultsError("no stalled press in " + ", ".join(paths))
    return ForceData(X=np.array([r["features"] for r in rows], float), Y=np.array([r[f"label_{labels}"] for r in rows], float),
                     Y_truth=np.array([r["label_truth"] for r in rows], float),
                     episode=np.array([r["episode"] for r in rows]), labels=labels, meta=meta)


def split_by_episode(episode: np.ndarray, val_frac: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) with whole episodes on each side."""
    eps = np.unique(episode)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(val_frac * len(eps))))
    if len(eps) < 2:
        raise ValueError(f"need presses from at least 2 episodes for a validation split, got {len(eps)}")
    val_eps = set(rng.choice(eps, size=min(n_val, len(eps) - 1), replace=False).tolist())
    val = np.array([e in val_eps for e in episode])
    return ~val, val
