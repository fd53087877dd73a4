"""Socket detector f_d(O_rgb, theta) of Zhang et al. (III-A): boxes and types of all
sockets in a wrist RGB image.

No pretrained weights can be downloaded, so the network is a compact
CenterNet-style fully-convolutional net trained from scratch on renders of the
cell (:mod:`vfi.perception.detector_train`): strided conv blocks to stride 8
with one stride-16 context block fused back, then per-type centre heat maps,
box size and sub-cell offset heads. Inference is a pure function of the image.

Checkpoints are ``torch.save`` of a plain dict (tensors, strings, numbers) and
are read with ``torch.load(weights_only=True)`` and validated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from vfi.calib_io import check_fields, check_schema
from vfi.errors import InputError
from vfi.paths import DETECTOR_CHECKPOINT, model_file

CHECKPOINT_SCHEMA = "vfi-socket-detector"
DEFAULT_DETECTOR = Path(DETECTOR_CHECKPOINT)
DEFAULT_WIDTHS = (32, 64, 96)
"""Channels at strides 4, 8, 16."""
STRIDE = 8
NMS_IOU = 0.5


@dataclass(frozen=True)
class Detection:
    box: tuple[float, float, float, float]
    """u0, v0, u1, v1 in pixels of the input image."""
    socket_type: str
    """'rj45' | 'hdmi' | 'usb-a'."""
    score: float
    """Peak of the type's centre heat map, in (0, 1)."""


class DetectorError(InputError):
    """A detector checkpoint is missing, corrupt or of the wrong kind."""


def _conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class _DWBlock(nn.Module):
    """Residual depthwise-separable 3x3 block."""

    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, 1, 1, groups=c, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True),
            nn.Conv2d(c, c, 1, bias=False), nn.BatchNorm2d(c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.body(x))


class SocketNet(nn.Module):
    """Output at stride 8: ``n_types`` heat-map logits, log box size (w, h in
    stride units), centre offset in the cell (x, y)."""

    def __init__(self, n_types: int, widths: tuple[int, int, int] = DEFAULT_WIDTHS):
        super().__init__()
        w4, w8, w16 = widths
        # A 4x4 stride-4 patch stem: full-resolution detail (HDMI bevels, the
        # USB tongue are 1-2 px) at a quarter of a 3x3 stem's cost.
        self.stem = nn.Sequential(nn.Conv2d(3, w4, 4, 4, bias=False), nn.BatchNorm2d(w4), nn.ReLU(inplace=True), _DWBlock(w4))
        self.s8 = nn.Sequential(_conv_bn(w4, w8, 2), _DWBlock(w8), _DWBlock(w8))
        self.s16 = nn.Sequential(_conv_bn(w8, w16, 2), _DWBlock(w16), _DWBlock(w16))
        self.lateral = nn.Sequential(nn.Conv2d(w16, w8, 1, bias=False), nn.BatchNorm2d(w8))
        self.fuse = nn.Sequential(_DWBlock(w8), _DWBlock(w8))
        self.out = nn.Conv2d(w8, n_types + 4, 1)
        nn.init.constant_(self.out.bias[:n_types], -2.19)  # CenterNet prior: sigmoid = 0.1
        self.n_types = n_types

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f8 = self.s8(self.stem(x))
        f16 = self.lateral(self.s16(f8))
        f = self.fuse(F.relu(f8 + F.interpolate(f16, size=f8.shape[-2:], mode="nearest")))
        return self.out(f)


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """uint8 (H, W, 3) -> float (1, 3, H, W) in [-0.5, 0.5]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float().div_(255.0).sub_(0.5)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix of boxes a (N, 4) and b (M, 4), [u0, v0, u1, v1]."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area = lambda x: np.prod(x[:, 2:] - x[:, :2], axis=1)  # noqa: E731
    return inter / np.maximum(area(a)[:, None] + area(b)[None] - inter, 1e-9)


def decode(out: torch.Tensor, types: tuple[str, ...], score_threshold: float, top_k: int = 40,
           image_wh: tuple[int, int] | None = None) -> list[Detection]:
    """Heat-map peaks (3x3 max) -> boxes, then one type per socket:
    class-agnostic NMS at IoU 0.5 keeps the best-scoring type."""
    n = len(types)
    heat = torch.sigmoid(out[0, :n])
    peaks = heat * (F.max_pool2d(heat[None], 3, 1, 1)[0] == heat)
    scores, idx = peaks.flatten().topk(min(top_k, peaks.numel()))
    keep = scores >= score_threshold
    scores, idx = scores[keep].numpy(), idx[keep].numpy()
    H, W = heat.shape[-2:]
    c, rem = np.divmod(idx, H * W)
    y, x = np.divmod(rem, W)
    reg = out[0, n:].numpy()
    wh = np.exp(np.clip(reg[:2, y, x], -5, 5)) * STRIDE
    cx = (x + reg[2, y, x]) * STRIDE
    cy = (y + reg[3, y, x]) * STRIDE
    boxes = np.stack([cx - wh[0] / 2, cy - wh[1] / 2, cx + wh[0] / 2, cy + wh[1] / 2], 1)
    if image_wh is not None:
        boxes = np.clip(boxes, 0, [image_wh[0], image_wh[1], image_wh[0], image_wh[1]])
    order = np.argsort(-scores)
    iou = box_iou(boxes, boxes)
    kept: list[int] = []
    for i in order:
        if all(iou[i, j] < NMS_IOU for j in kept):
            kept.append(int(i))
    return [Detection(tuple(float(v) for v in boxes[i]), types[c[i]], float(scores[i])) for i in kept]


class SocketDetector:
    """A trained :class:`SocketNet` with its types; ``detect`` is pure."""

    def __init__(self, net: SocketNet, meta: dict):
        from torch.fx.experimental.optimization import fuse

        self.net = net.eval()
        self._infer = fuse(self.net)  # batch norm folded into the convolutions
        self.meta = meta
        self.types: tuple[str, ...] = tuple(meta["types"])

    def raw(self, rgb: np.ndarray) -> torch.Tensor:
        """Network output for one image (padded to a multiple of 16; shape (1, n_types + 4, H/8, W/8))."""
        if not (isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3):
            got = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
            raise ValueError(f"detect expects an RGB uint8 image (H, W, 3), got {got}")
        H, W = rgb.shape[:2]
        if H < 32 or W < 32:
            raise ValueError(f"image {W}x{H} is too small for the detector")
        x = to_tensor(rgb)
        ph, pw = (-H) % 16, (-W) % 16
        if ph or pw:
            x = F.pad(x, (0, pw, 0, ph))
        with torch.inference_mode():
            return self._infer(x)

    def detect(self, rgb: np.ndarray, score_threshold: float = 0.3) -> list[Detection]:
        """All sockets in view (Zhang et al. f_d): boxes in pixels, type, score;
        one detection per socket (NMS across types), best first."""
        return decode(self.raw(rgb), self.types, score_threshold, image_wh=(rgb.shape[1], rgb.shape[0]))


def save_detector(det: SocketDetector, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    sd = {k: v.detach().clone() for k, v in det.net.state_dict().items()}
    torch.save({"schema": CHECKPOINT_SCHEMA, "version": 1, "state_dict": sd, "meta": det.meta}, tmp)
    tmp.replace(path)
    return path


_META_FIELDS = {"types": list, "input_size": list, "widths": list, "stride": int, "train_command": str,
                "dataset_sha256": str, "train_seeds": list}


def load_detector(path: str | Path = DEFAULT_DETECTOR) -> SocketDetector:
    """Read and validate a checkpoint written by :func:`save_detector` (the
    shipped one through ``--models``, :func:`vfi.paths.model_file`)."""
    path = Path(model_file(str(path)))
    if not path.is_file():
        raise DetectorError(f"detector checkpoint {str(path)!r} does not exist (train one: vfi train detector)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises pickle, zip and runtime errors on corrupt files
        raise DetectorError(f"detector checkpoint {str(path)!r} is corrupt or not a torch file: {e}") from None
    check_schema(ck, path, CHECKPOINT_SCHEMA, 1, {"meta": dict, "state_dict": dict}, error=DetectorError,
                 what=f"a {CHECKPOINT_SCHEMA} checkpoint")
    meta, sd = ck["meta"], ck["state_dict"]
    check_fields(meta, path, _META_FIELDS, error=DetectorError, prefix="meta.")
    types, widths = meta["types"], meta["widths"]
    if not types or not all(isinstance(t, str) for t in types):
        raise DetectorError(f"{str(path)!r}: meta.types must be type names, got {types!r}")
    if len(widths) != 3 or not all(isinstance(w, int) and 0 < w <= 512 for w in widths):
        raise DetectorError(f"{str(path)!r}: meta.widths must be 3 channel counts, got {widths!r}")
    if meta["stride"] != STRIDE:
        raise DetectorError(f"{str(path)!r}: stride {meta['stride']} is not this detector's {STRIDE}")
    net = SocketNet(len(types), tuple(widths))
    try:
        net.load_state_dict(sd, strict=True)
    except (RuntimeError, TypeError) as e:
        raise DetectorError(f"{str(path)!r}: weights do not fit the architecture in meta: {e}") from None
    if not all(torch.isfinite(v).all() for v in sd.values() if torch.is_tensor(v) and v.is_floating_point()):
        raise DetectorError(f"{str(path)!r}: weights contain NaN or inf")
    return SocketDetector(net, meta)


def n_parameters(net: nn.Module) -> int:
    return int(sum(p.numel() for p in net.parameters()))
