"""The 3-layer feed-forward network of the two-camera paper's force stage:
standardised press features in, the correction out (lateral x, y in mm and yaw
in degrees, socket frame: minus the plug's offset from the opening), trained by
back-propagation with a validation split and early stopping; and the linear
and k-nearest-neighbour fits it is compared with.

Checkpoints are a torch file of tensors and plain values only, loaded with
``weights_only=True`` and schema-checked.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from vfi.calib_io import check_schema
from vfi.control.probe import N_STRAIGHT, PROBE_DESIGNS, n_features
from vfi.errors import InputError

CHECKPOINT_SCHEMA = "vfi.force_net"
CHECKPOINT_VERSION = 1


class ForceNetError(InputError):
    """A force-network checkpoint is missing, corrupt or foreign."""


@dataclass
class TrainConfig:
    hidden: int = 32
    """Units in each of the two hidden layers (input, two hidden, output: the
    paper's three layers of weights)."""
    lr: float = 3e-3
    weight_decay: float = 1e-4
    max_epochs: int = 2000
    patience: int = 150
    """Epochs without a better validation loss before stopping."""
    batch: int = 64


class ForceNet(nn.Module):
    def __init__(self, hidden: int = 32, n_in: int = N_STRAIGHT, n_out: int = 3):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                 nn.Linear(hidden, n_out))
        self.register_buffer("x_mean", torch.zeros(n_in))
        self.register_buffer("x_std", torch.ones(n_in))
        self.register_buffer("y_scale", torch.ones(n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.x_mean) / self.x_std) * self.y_scale


def _standardise(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m, s = X.mean(axis=0), X.std(axis=0)
    return m, np.where(s > 1e-9, s, 1.0)


def train_force_net(X: np.ndarray, Y: np.ndarray, train: np.ndarray, val: np.ndarray, seed: int,
                    cfg: TrainConfig | None = None) -> tuple[ForceNet, dict]:
    """Fit the correction ``-Y`` from ``X`` on the ``train`` rows, keep the
    weights of the best ``val`` loss; deterministic for ``seed`` on one thread."""
    cfg = cfg or TrainConfig()
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    net = ForceNet(cfg.hidden, X.shape[1], Y.shape[1])
    m, s = _standardise(X[train])
    net.x_mean.copy_(torch.as_tensor(m, dtype=torch.float32))
    net.x_std.copy_(torch.as_tensor(s, dtype=torch.float32))
    net.y_scale.copy_(torch.as_tensor(np.maximum(np.abs(Y[train]).std(axis=0), 1e-3), dtype=torch.float32))
    Xt, Yt = (torch.as_tensor(a, dtype=torch.float32) for a in (X[train], -Y[train]))
    Xv, Yv = (torch.as_tensor(a, dtype=torch.float32) for a in (X[val], -Y[val]))
    w = 1.0 / net.y_scale**2
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    best, best_state, since, curve = float("inf"), None, 0, []
    t0 = time.time()
    for epoch in range(cfg.max_epochs):
        net.train()
        perm = torch.randperm(len(Xt), generator=g)
        for i in range(0, len(Xt), cfg.batch):
            b = perm[i:i + cfg.batch]
            loss = (((net(Xt[b]) - Yt[b]) ** 2) * w).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            tl = float((((net(Xt) - Yt) ** 2) * w).mean())
            vl = float((((net(Xv) - Yv) ** 2) * w).mean())
        curve.append((epoch, tl, vl))
        if vl < best - 1e-6:
            best, since = vl, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            since += 1
            if since >= cfg.patience:
                break
    net.load_state_dict(best_state)
    net.eval()
    return net, dict(train_s=time.time() - t0, epochs=len(curve), best_val_loss=best, curve=curve)


def predict(net: ForceNet, X: np.ndarray) -> np.ndarray:
    """Corrections (n, 3) for features (n, the probe design's length)."""
    with torch.no_grad():
        return net(torch.as_tensor(np.atleast_2d(X), dtype=torch.float32)).numpy().astype(float)


def fit_baselines(X: np.ndarray, Y: np.ndarray, train: np.ndarray, k: int = 5) -> dict:
    """The same split fitted by ridge regression and by k nearest neighbours
    (standardised features), predicting the correction ``-Y``."""
    from sklearn.linear_model import Ridge
    from sklearn.neighbors import KNeighborsRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    out = {}
    k = min(k, int(np.sum(train)))
    for name, model in (("linear", Ridge(alpha=1.0)), ("knn", KNeighborsRegressor(n_neighbors=k))):
        out[name] = make_pipeline(StandardScaler(), model).fit(X[train], -Y[train])
    return out


def save_force_net(net: ForceNet, path: str, meta: dict) -> str:
    """Write the checkpoint atomically: a crash mid-write leaves the old file whole."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    hidden = net.net[0].out_features
    tmp = f"{path}.tmp{os.getpid()}"
    torch.save(dict(schema=CHECKPOINT_SCHEMA, version=CHECKPOINT_VERSION, hidden=hidden, n_in=net.net[0].in_features,
                    state_dict=net.state_dict(), meta=meta), tmp)
    os.replace(tmp, path)
    return path


def truth_labelled(path: str) -> bool:
    """Whether ``path`` is a force network trained on the simulator's truth
    labels (``vfi train force --labels truth``: an ablation, no cell has
    them), by its own record (``meta.labels``); False for any other file."""
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # not a torch file (or a foreign one): not a force network either
        return False
    return (isinstance(d, dict) and d.get("schema") == CHECKPOINT_SCHEMA and isinstance(d.get("meta"), dict)
            and d["meta"].get("labels") == "truth")


def checkpoint_probe(meta: dict) -> str:
    """The probe design a network reads (checkpoints before designs existed: the straight press)."""
    return meta.get("probe", "straight") if isinstance(meta, dict) else "straight"


def load_force_net(path: str) -> tuple[ForceNet, dict]:
    """A checkpoint of :func:`save_force_net` (weights only, schema-checked)."""
    if not os.path.isfile(path):
        raise ForceNetError(f"force-network checkpoint {path!r} does not exist")
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a foreign or corrupt file
        raise ForceNetError(f"{path!r} is not a readable force-network checkpoint: {type(e).__name__}") from None
    if not isinstance(d, dict):
        raise ForceNetError(f"{path!r} is not a force-network checkpoint")
    check_schema(d, path, CHECKPOINT_SCHEMA, CHECKPOINT_VERSION, ("hidden", "n_in", "state_dict", "meta"),
                 error=ForceNetError, what="a force-network checkpoint")
    probe = checkpoint_probe(d["meta"])
    if probe not in PROBE_DESIGNS:
        raise ForceNetError(f"{path!r}: unknown probe design {probe!r}")
    if d["n_in"] != n_features(probe):
        raise ForceNetError(f"{path!r}: {d['n_in']} inputs, this code's {probe!r} probe has {n_features(probe)}")
    net = ForceNet(int(d["hidden"]), int(d["n_in"]))
    try:
        net.load_state_dict(d["state_dict"])
    except (RuntimeError, KeyError) as e:
        raise ForceNetError(f"{path!r}: weights do not fit the network: {e}") from None
    net.eval()
    return net, d["meta"]
