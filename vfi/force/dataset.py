"""The force dataset: one record per probing press, JSON Lines through
``vfi.results`` (appendable, resumable; every record carries the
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

from vfi.control.probe import PROBE_DESIGNS, check_design, feature_columns, n_features
from vfi.errors import InputError
from vfi.results import ResultsError, read_records

SCHEMA = "vfi.force_dataset"
VERSION = 2
"""v2 names its probe design (``config.probe``); a v1 file is the straight press."""
READABLE_VERSIONS = (1, 2)
LABELS = ("vision", "truth")


def file_probe(cfg: dict) -> str:
    """The probe design a file was collected with (v1 files: the straight press)."""
    return "straight" if cfg.get("version") == 1 else cfg.get("probe")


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
    probe: str
    """The probe design the features are of."""
    splits: dict
    """Seed range (train / development / test) of every file, by path."""
    probe_s_median: float | None = None
    """Median simulated time of the design's presses per probe (s; None where
    the files do not time each press)."""


def _check_record(rec: dict, path: str) -> None:
    cfg = rec.get("config", {})
    if not isinstance(cfg, dict) or cfg.get("schema") != SCHEMA or cfg.get("version") not in READABLE_VERSIONS:
        got = (cfg.get("schema"), cfg.get("version")) if isinstance(cfg, dict) else (cfg, None)
        raise ResultsError(f"{path}: not a {SCHEMA} v{VERSION} file (schema {got[0]!r}, version {got[1]!r})")
    probe = file_probe(cfg)
    if probe not in PROBE_DESIGNS:
        raise ResultsError(f"{path}: unknown probe design {probe!r} (expected one of {', '.join(PROBE_DESIGNS)})")
    if rec.get("seated") or rec.get("failure") is not None:
        return  # no correction is drawn from a press that went in or failed
    for key, n in (("features", n_features(probe)), ("label_vision", 3), ("label_truth", 3)):
        v = rec.get(key)
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and np.isfinite(x) for x in v)):
            raise ResultsError(f"{path}: record {rec.get('key')!r}: {key} must be {n} finite numbers")


_NOT_SETTINGS = ("seeds", "command", "code_version", "probe", "version", "presses", "max_offset_mm", "max_yaw_deg",
                 "near_frac", "near_mm")
"""Config keys that may differ between files trained on together: the probe
design (each file gives the presses the requested design names) and how the
starts were drawn (a set of near starts beside a uniform one); the cell, its
calibration, the socket type and the force limit may not."""


def load_force_data(paths: list[str], labels: str = "vision", probe: str | None = None) -> ForceData:
    """Stalled presses of ``paths`` (seated and failed presses carry no
    correction), with the features of ``probe`` (default: the first file's
    design; a file collected with ``all`` serves every design); a foreign or
    corrupt file, files of different collection settings, a design a file's
    presses do not include, or no presses at all are clear errors."""
    if labels not in LABELS:
        raise InputError(f"--labels {labels!r}: expected one of {', '.join(LABELS)}")
    if probe is not None:
        check_design(probe)
    X, rows, meta, splits, times = [], [], None, {}, []
    for p in paths:
        recs = read_records(p, required=("config", "key"))
        if not recs:
            raise ResultsError(f"{p}: no force samples")
        for r in recs:
            _check_record(r, p)
        cfg = recs[0]["config"]
        splits[p] = cfg.get("seeds", {}).get("split")
        if meta is None:
            meta = cfg
            probe = probe or file_probe(cfg)
        elif {k: v for k, v in cfg.items() if k not in _NOT_SETTINGS} != {k: v for k, v in meta.items() if k not in _NOT_SETTINGS}:
            raise ResultsError(f"{p}: collected with other settings than {paths[0]}")
        try:
            cols = feature_columns(file_probe(cfg), probe)
        except ValueError as e:
            raise ResultsError(f"{p}: {e}") from None
        stalled = [r for r in recs if not r["seated"] and r["failure"] is None]
        X += [np.asarray(r["features"], float)[cols] for r in stalled]
        times += [_design_s(r, file_probe(cfg), probe) for r in stalled]
        rows += stalled
    if not rows:
        raise ResultsError("no stalled press in " + ", ".join(paths))
    return ForceData(X=np.array(X), probe=probe, splits=splits, probe_s_median=_median(times),
                     Y=np.array([r[f"label_{labels}"] for r in rows], float),
                     Y_truth=np.array([r["label_truth"] for r in rows], float),
                     episode=np.array([r["episode"] for r in rows]), labels=labels, meta=meta)


def _design_s(rec: dict, source: str, design: str) -> float | None:
    """Simulated time of ``design``'s presses within a probe of ``source``."""
    t = rec.get("press_s")
    if not isinstance(t, list) or len(t) != 1 + len(PROBE_DESIGNS[source]):
        return None
    return t[0] + sum(t[1 + PROBE_DESIGNS[source].index(k)] for k in PROBE_DESIGNS[design])


def _median(v: list) -> float | None:
    v = [x for x in v if isinstance(x, (int, float))]
    return round(float(np.median(v)), 3) if v else None


def subset_episodes(d: ForceData, n: int) -> ForceData:
    """The presses of the first ``n`` episodes (by seed) of ``d``."""
    from dataclasses import replace

    keep = np.isin(d.episode, np.unique(d.episode)[:n])
    return replace(d, X=d.X[keep], Y=d.Y[keep], Y_truth=d.Y_truth[keep], episode=d.episode[keep])


def split_by_episode(episode: np.ndarray, val_frac: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) with whole episodes on each side."""
    eps = np.unique(episode)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(val_frac * len(eps))))
    if len(eps) < 2:
        raise InputError(f"need presses from at least 2 episodes for a validation split, got {len(eps)}")
    val_eps = set(rng.choice(eps, size=min(n_val, len(eps) - 1), replace=False).tolist())
    val = np.array([e in val_eps for e in episode])
    return ~val, val
