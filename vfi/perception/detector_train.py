"""Training and scoring of the socket detector (Zhang et al. III-A) on a data set
written by ``vfi dataset detector``.

Training: CenterNet losses (penalty-reduced focal loss on per-type Gaussian
centre heat maps; L1 on log box size and centre offset at the centre cell) on
random crops with scale, flip and photometric jitter; Adam with a cosine
schedule; the checkpoint of best validation mAP@0.5 is kept.

Scoring: VOC-style all-point average precision at IoU 0.5 per type, their
mean, and type accuracy (class-agnostic IoU >= 0.5 matches whose type is
right). Truncated labels (cut by the border or occluded) are ignored: they
count neither as misses nor, when matched, as false positives.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from vfi.perception.detector import STRIDE, Detection, SocketDetector, SocketNet, box_iou, n_parameters
from vfi.perception.detector_data import Dataset, DatasetError, LabelledImage


@dataclass(frozen=True)
class TrainConfig:
    iters: int = 3600
    """Optimizer steps."""
    batch: int = 8
    """Crops per step."""
    crop_wh: tuple[int, int] = (256, 192)
    """Training crop (multiples of 16)."""
    lr: float = 3e-3
    """Peak Adam learning rate (cosine decay to 2 %)."""
    weight_decay: float = 1e-4
    scale_range: tuple[float, float] = (0.8, 1.25)
    """Random zoom of the crop."""
    val_every: int = 150
    """Validate (and keep the best checkpoint) every this many steps."""
    widths: tuple[int, int, int] = (32, 64, 96)
    """Network channels at strides 4, 8, 16."""


def _sigma(w_cells: float, h_cells: float) -> tuple[float, float]:
    return max(0.6, w_cells / 5), max(0.6, h_cells / 5)


def make_targets(boxes: np.ndarray, cls: np.ndarray, out_hw: tuple[int, int], n_types: int):
    """Heat maps (n_types, h, w), regression targets (4, h, w) and their mask
    (h, w) for boxes (N, 4) in crop pixels."""
    h, w = out_hw
    heat = np.zeros((n_types, h, w), np.float32)
    reg = np.zeros((4, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    for b, c in zip(boxes, cls):
        cx, cy = (b[0] + b[2]) / 2 / STRIDE, (b[1] + b[3]) / 2 / STRIDE
        bw, bh = (b[2] - b[0]) / STRIDE, (b[3] - b[1]) / STRIDE
        ix, iy = int(cx), int(cy)
        if not (0 <= ix < w and 0 <= iy < h) or bw <= 0 or bh <= 0:
            continue
        sx, sy = _sigma(bw, bh)
        g = np.exp(-((xs - ix) ** 2) / (2 * sx**2) - ((ys - iy) ** 2) / (2 * sy**2))
        heat[c] = np.maximum(heat[c], g)
        reg[:, iy, ix] = (math.log(bw), math.log(bh), cx - ix, cy - iy)
        mask[iy, ix] = 1.0
    return heat, reg, mask


def _focal(logits: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced pixel-wise focal loss."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = gt.ge(0.999).float()
    pos_loss = -torch.log(p) * (1 - p) ** 2 * pos
    neg_loss = -torch.log(1 - p) * p**2 * (1 - gt) ** 4 * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


def detection_loss(out: torch.Tensor, heat: torch.Tensor, reg: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    n = heat.shape[1]
    m = mask[:, None]
    l_reg = (F.l1_loss(out[:, n:], reg, reduction="none") * m).sum() / m.sum().clamp(min=1.0)
    return _focal(out[:, :n], heat) + l_reg


class _Sampler:
    """Random training crops with their targets."""

    def __init__(self, images: list[np.ndarray], labels: list[LabelledImage], types: tuple[str, ...],
                 cfg: TrainConfig, rng: np.random.Generator):
        self.images, self.labels, self.types, self.cfg, self.rng = images, labels, types, cfg, rng

    def crop(self):
        rng, cfg = self.rng, self.cfg
        k = int(rng.integers(len(self.images)))
        img, lab = self.images[k], self.labels[k]
        H, W = img.shape[:2]
        cw, ch = cfg.crop_wh
        s = rng.uniform(*cfg.scale_range)
        sw, sh = cw / s, ch / s
        if lab.sockets and rng.random() < 0.85:
            b = lab.sockets[int(rng.integers(len(lab.sockets)))].box
            cx = (b[0] + b[2]) / 2 + rng.uniform(-0.4, 0.4) * sw
            cy = (b[1] + b[3]) / 2 + rng.uniform(-0.4, 0.4) * sh
        else:
            cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        x0, y0 = float(np.clip(cx - sw / 2, -0.1 * sw, W - 0.9 * sw)), float(np.clip(cy - sh / 2, -0.1 * sh, H - 0.9 * sh))
        A = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]])
        flip = rng.random() < 0.5
        if flip:
            A = np.array([[-1, 0, cw], [0, 1, 0]]) @ np.vstack([A, [0, 0, 1]])
        crop = cv2.warpAffine(img, A, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        crop = crop.astype(np.float32)
        crop = crop * rng.uniform(0.75, 1.25, 3) + rng.uniform(-25, 25)
        crop = crop + rng.normal(0, rng.uniform(0, 4), crop.shape)
        crop = np.clip(crop, 0, 255).astype(np.float32)
        boxes, cls, ignore = [], [], []
        for sk in lab.sockets:
            p = np.array([[sk.box[0], sk.box[1], 1], [sk.box[2], sk.box[3], 1]]) @ A.T
            u0, u1 = sorted(p[:, 0])
            v0, v1 = sorted(p[:, 1])
            full = (u1 - u0) * (v1 - v0)
            c = [max(u0, 0), max(v0, 0), min(u1, cw), min(v1, ch)]
            if c[2] <= c[0] or c[3] <= c[1]:
                continue
            if sk.truncated or (c[2] - c[0]) * (c[3] - c[1]) < 0.6 * full:
                ignore.append(c)
            else:
                boxes.append(c)
                cls.append(self.types.index(sk.socket_type))
        heat, reg, mask = make_targets(np.array(boxes).reshape(-1, 4), np.array(cls, int), (ch // STRIDE, cw // STRIDE),
                                       len(self.types))
        for c in ignore:  # (1 - 0.99)^4: no penalty around partly visible sockets
            region = heat[:, int(c[1] // STRIDE):math.ceil(c[3] / STRIDE), int(c[0] // STRIDE):math.ceil(c[2] / STRIDE)]
            np.maximum(region, 0.99, out=region)
        return crop, heat, reg, mask

    def batch(self):
        items = [self.crop() for _ in range(self.cfg.batch)]
        x = torch.from_numpy(np.stack([it[0] for it in items])).permute(0, 3, 1, 2).div_(255.0).sub_(0.5)
        return (x, *(torch.from_numpy(np.stack([it[i] for it in items])) for i in (1, 2, 3)))


def average_precision(scores: list[float], tp: list[bool], n_gt: int) -> float:
    """VOC all-point interpolated AP."""
    if n_gt == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores, float), kind="stable")
    hits = np.asarray(tp, bool)[order]
    tps, fps = np.cumsum(hits), np.cumsum(~hits)
    mrec = np.r_[0.0, tps / n_gt, 1.0]
    mpre = np.r_[0.0, tps / np.maximum(tps + fps, 1), 0.0]
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    i = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def score_detections(per_image: list[tuple[list[Detection], LabelledImage]], types: tuple[str, ...],
                     iou_thr: float = 0.5, confusion_score: float = 0.3) -> dict:
    """mAP@iou_thr (per type and mean), type accuracy and the confusion
    table over images. ``confusion[true][seen]`` counts each labelled socket
    by what a policy would take it for: the type of the highest-scoring
    detection at ``confusion_score`` or above (the detector's default
    threshold) that overlaps it by ``iou_thr``, or ``missed``."""
    scores = {t: [] for t in types}
    hits = {t: [] for t in types}
    n_gt = {t: 0 for t in types}
    confusion = {t: dict.fromkeys((*types, "missed"), 0) for t in types}
    typed_ok = typed_n = 0
    for dets, lab in per_image:
        gt = [s for s in lab.sockets if not s.truncated]
        ign = [s for s in lab.sockets if s.truncated]
        for t in types:
            g = [s for s in gt if s.socket_type == t]
            n_gt[t] += len(g)
            d = sorted([x for x in dets if x.socket_type == t], key=lambda x: -x.score)
            iou = box_iou(np.array([x.box for x in d]), np.array([s.box for s in g]))
            iou_ign = box_iou(np.array([x.box for x in d]), np.array([s.box for s in ign]))
            used = np.zeros(len(g), bool)
            for i, x in enumerate(d):
                j = int(np.argmax(iou[i])) if len(g) else -1
                if j >= 0 and iou[i, j] >= iou_thr and not used[j]:
                    used[j] = True
                    scores[t].append(x.score)
                    hits[t].append(True)
                elif len(ign) and iou_ign[i].max() >= iou_thr:
                    continue
                else:
                    scores[t].append(x.score)
                    hits[t].append(False)
        iou = box_iou(np.array([s.box for s in gt]), np.array([x.box for x in dets]))
        for i, s in enumerate(gt):
            over = [j for j, x in enumerate(dets) if x.score >= confusion_score and iou[i, j] >= iou_thr]
            seen = dets[max(over, key=lambda j: dets[j].score)].socket_type if over else "missed"
            if s.socket_type in confusion:
                confusion[s.socket_type][seen] += 1
        # Type accuracy: each labelled socket's best class-agnostic match.
        if gt and dets:
            for i, s in enumerate(gt):
                j = int(np.argmax(iou[i]))
                if iou[i, j] >= iou_thr:
                    typed_n += 1
                    typed_ok += dets[j].socket_type == s.socket_type
    ap = {t: average_precision(scores[t], hits[t], n_gt[t]) for t in types}
    valid = [v for v in ap.values() if not math.isnan(v)]
    return dict(map50=float(np.mean(valid)) if valid else float("nan"), ap50=ap, n_gt=n_gt,
                type_accuracy=typed_ok / typed_n if typed_n else float("nan"), n_matched=typed_n, confusion=confusion)


def evaluate(det: SocketDetector, data: Dataset, split: str | None = None, images: list[np.ndarray] | None = None,
             score_threshold: float = 0.05) -> dict:
    labs = data.images if split is None else data.split(split)
    imgs = images if images is not None else [data.load_rgb(im) for im in labs]
    per = [(det.detect(img, score_threshold), lab) for img, lab in zip(imgs, labs)]
    return score_detections(per, data.types)


def train_detector(data: Dataset, cfg: TrainConfig, seed: int, train_command: str, progress=None) -> tuple[SocketDetector, dict]:
    """Train from scratch; returns the best-validation detector and a log."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    tr, va = data.split("train"), data.split("val")
    if not tr:
        raise DatasetError(f"data set {data.root!r} has no training images")
    tr_imgs = [data.load_rgb(im) for im in tr]
    va_imgs = [data.load_rgb(im) for im in va]
    net = SocketNet(len(data.types), cfg.widths)
    meta = dict(types=list(data.types), input_size=list(data.image_size), widths=list(cfg.widths), stride=STRIDE,
                train_command=train_command, dataset_sha256=data.digest,
                train_seeds=sorted({im.episode_seed for im in data.images}),
                train_config={k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()}, seed=seed,
                n_train=len(tr), n_val=len(va))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: min(1.0, (i + 1) / 100) * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * i / cfg.iters))))
    sampler = _Sampler(tr_imgs, tr, data.types, cfg, rng)
    best, best_state, log = -1.0, None, []
    t0 = time.time()
    it = range(cfg.iters) if progress is None else progress(range(cfg.iters))
    for i in it:
        net.train()
        x, heat, reg, mask = sampler.batch()
        loss = detection_loss(net(x), heat, reg, mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if (i + 1) % cfg.val_every == 0 or i + 1 == cfg.iters:
            det = SocketDetector(net, meta)
            m = evaluate(det, data, "val", va_imgs) if va else dict(map50=float("nan"))
            log.append(dict(iter=i + 1, loss=round(float(loss.detach()), 4), val_map50=m["map50"], t_s=round(time.time() - t0, 1)))
            if not va or m["map50"] > best:
                best = m["map50"]
                best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    net.load_state_dict(best_state)
    meta["train_time_s"] = round(time.time() - t0, 1)
    meta["best_val_map50"] = best
    meta["n_parameters"] = n_parameters(net)
    return SocketDetector(net, meta), dict(log=log, train_time_s=meta["train_time_s"], best_val_map50=best)
