"""ESPCN x4 super-resolution (Shi et al. 2016, Zhang et al. ref. [20]) for the
socket crop of the yaw step (Zhang et al., Algorithm 1, line 6).

Layers as in the paper: conv 5x5 (64) -> conv 3x3 (32) -> conv 3x3 (r^2 C),
tanh activations, sub-pixel convolution (pixel shuffle). The network predicts
the residual over a bicubic upscale of its input (a global skip), so a short
CPU training starts from bicubic quality instead of from zero. Trained by the
project on pairs of renders (``vfi train superres``): the input is the wrist
camera's normal render with the sensor's noise, the target a real 4x-focal
render of the same view. Checkpoints are read with ``weights_only=True`` and
checked against the expected layer shapes.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from vfi.calib_io import check_schema
from vfi.errors import InputError
from vfi.paths import ESPCN_CHECKPOINT, model_file

SCALE = 4
DEFAULT_CHECKPOINT = ESPCN_CHECKPOINT
SCHEMA = "vfi-espcn-v1"


class SuperResError(InputError):
    """A super-resolution checkpoint is missing, corrupt or of the wrong kind."""


class ESPCN(nn.Module):
    def __init__(self, channels: int = 3, scale: int = SCALE):
        super().__init__()
        self.channels, self.scale = channels, scale
        self.conv1 = nn.Conv2d(channels, 64, 5, padding=2)
        self.conv2 = nn.Conv2d(64, 32, 3, padding=1)
        self.conv3 = nn.Conv2d(32, scale * scale * channels, 3, padding=1)
        self.shuffle = nn.PixelShuffle(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, C, H, W) in [0, 1] -> (N, C, rH, rW)."""
        base = F.interpolate(x, scale_factor=self.scale, mode="bicubic", align_corners=False)
        y = torch.tanh(self.conv1(x))
        y = torch.tanh(self.conv2(y))
        return base + self.shuffle(self.conv3(y))


def upscale(model: ESPCN | None, img: np.ndarray, method: str = "espcn") -> np.ndarray:
    """x4 upscale of a uint8 image (H, W, 3): ``espcn`` (the network),
    ``bicubic`` (OpenCV) or ``none`` (returned as is, scale 1)."""
    if method == "none":
        return img
    if method == "bicubic":
        import cv2

        return cv2.resize(img, (img.shape[1] * SCALE, img.shape[0] * SCALE), interpolation=cv2.INTER_CUBIC)
    if method != "espcn":
        raise ValueError(f"super-resolution {method!r}: expected espcn, bicubic or none")
    if model is None:
        raise ValueError("super-resolution 'espcn' needs a loaded ESPCN model")
    x = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        y = model(x)[0].permute(1, 2, 0).numpy()
    return np.clip(np.round(y * 255.0), 0, 255).astype(np.uint8)


def save_espcn(model: ESPCN, path: str, meta: dict | None = None) -> str:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    torch.save({"schema": SCHEMA, "channels": model.channels, "scale": model.scale,
                "state_dict": model.state_dict(), "meta": dict(meta or {})}, path)
    return path


def load_espcn(path: str = DEFAULT_CHECKPOINT) -> ESPCN:
    """Load a checkpoint written by :func:`save_espcn`; a clear
    :class:`SuperResError` when it is missing, corrupt or not an ESPCN x4
    (the shipped one through ``--models``, :func:`vfi.paths.model_file`)."""
    path = model_file(path)
    if not os.path.exists(path):
        raise SuperResError(f"super-resolution checkpoint {path!r} does not exist (make it with `vfi train superres`)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001  (torch raises many types on a corrupt file)
        raise SuperResError(f"super-resolution checkpoint {path!r} is corrupt: {e}") from None
    check_schema(ck, path, SCHEMA, None, ("scale", "channels", "state_dict"), error=SuperResError,
                 what=f"an ESPCN checkpoint ({SCHEMA})")
    if ck.get("scale") != SCALE or ck.get("channels") not in (1, 3):
        raise SuperResError(f"{path!r}: expected scale {SCALE} and 1 or 3 channels, got {ck.get('scale')}, {ck.get('channels')}")
    model = ESPCN(ck["channels"], ck["scale"])
    sd = ck.get("state_dict")
    want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in sd.items()} if isinstance(sd, dict) and all(
        isinstance(v, torch.Tensor) for v in sd.values()) else None
    if got != want:
        raise SuperResError(f"{path!r}: layer shapes do not match ESPCN x{SCALE}")
    model.load_state_dict(sd)
    model.eval()
    return model


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio of two uint8 images (dB)."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def train_espcn(lr: list[np.ndarray], hr: list[np.ndarray], epochs: int = 200, patch: int = 24, batch: int = 16,
                lr_rate: float = 1e-3, seed: int = 0, progress=None) -> tuple[ESPCN, list[float]]:
    """Train on (low-res uint8 (h, w, 3), high-res uint8 (4h, 4w, 3)) pairs
    with random aligned patches and an L2 loss; returns the model and the loss
    per epoch. ``progress`` wraps the epoch range (tqdm)."""
    if not lr or len(lr) != len(hr):
        raise ValueError("train_espcn: need equally many low- and high-resolution images")
    for a, b in zip(lr, hr):
        if b.shape[:2] != (a.shape[0] * SCALE, a.shape[1] * SCALE):
            raise ValueError(f"train_espcn: high-res {b.shape} is not {SCALE}x low-res {a.shape}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = ESPCN(3)
    opt = torch.optim.Adam(model.parameters(), lr=lr_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    X = [torch.from_numpy(a).permute(2, 0, 1).float() / 255.0 for a in lr]
    Y = [torch.from_numpy(b).permute(2, 0, 1).float() / 255.0 for b in hr]
    losses = []
    steps = max(1, len(X) // 2)
    for _ in (progress or (lambda r: r))(range(epochs)):
        tot = 0.0
        for _ in range(steps):
            xs, ys = [], []
            for _ in range(batch):
                i = int(rng.integers(len(X)))
                h, w = X[i].shape[1:]
                v0, u0 = int(rng.integers(h - patch + 1)), int(rng.integers(w - patch + 1))
                xs.append(X[i][:, v0:v0 + patch, u0:u0 + patch])
                ys.append(Y[i][:, SCALE * v0:SCALE * (v0 + patch), SCALE * u0:SCALE * (u0 + patch)])
            loss = F.mse_loss(model(torch.stack(xs)), torch.stack(ys))
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item()
        sched.step()
        losses.append(tot / steps)
    model.eval()
    return model, losses
