"""The detector's data set on disk: PNG images + one schema-checked labels.json.

labels.json::

    {"schema": "vfi-detector-dataset", "version": 1,
     "meta": {"types": [...], "image_size": [W, H], ...},
     "images": [{"file": "00000.png", "split": "train"|"val"|"test", "episode_seed": int,
                 "sockets": [{"box": [u0, v0, u1, v1], "type": "hdmi", "truncated": false}, ...]}, ...]}

Boxes are pixels of the image (u right, v down, u1/v1 exclusive).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass

import cv2
import numpy as np

from vfi.calib_io import check_schema
from vfi.errors import InputError

DATASET_SCHEMA = "vfi-detector-dataset"
LABELS_FILE = "labels.json"
SPLITS = ("train", "val", "test")


class DatasetError(InputError):
    """A detector data set is missing, corrupt or malformed."""


@dataclass(frozen=True)
class SocketLabel:
    box: tuple[float, float, float, float]
    """u0, v0, u1, v1 (pixels)."""
    socket_type: str
    truncated: bool
    """Cut by the image border (ignored when scoring)."""


@dataclass(frozen=True)
class LabelledImage:
    path: str
    split: str
    episode_seed: int
    sockets: tuple[SocketLabel, ...]


@dataclass(frozen=True)
class Dataset:
    root: str
    types: tuple[str, ...]
    image_size: tuple[int, int]
    """(W, H)."""
    images: tuple[LabelledImage, ...]
    digest: str
    """sha256 of labels.json (recorded in checkpoints)."""

    def split(self, name: str) -> list[LabelledImage]:
        return [im for im in self.images if im.split == name]

    def load_rgb(self, im: LabelledImage) -> np.ndarray:
        img = cv2.imread(im.path, cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError(f"image {im.path!r} is missing or not a readable image")
        if img.shape[:2] != (self.image_size[1], self.image_size[0]):
            raise DatasetError(f"image {im.path!r} is {img.shape[1]}x{img.shape[0]}, labels say {self.image_size}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def save_labels(root: str, meta: dict, images: list[dict]) -> str:
    path = os.path.join(root, LABELS_FILE)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump({"schema": DATASET_SCHEMA, "version": 1, "meta": meta, "images": images}, f, indent=1)
    os.replace(tmp, path)
    return path


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def load_dataset(root: str) -> Dataset:
    """Read and validate ``root/labels.json``; DatasetError names the problem."""
    path = os.path.join(root, LABELS_FILE)
    if not os.path.exists(path):
        raise DatasetError(f"no data set at {root!r}: {path!r} does not exist")
    with open(path, "rb") as f:
        raw = f.read()
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path!r} is corrupt: {e}") from None
    check_schema(data, path, DATASET_SCHEMA, 1, {"meta": dict, "images": list}, error=DatasetError)
    meta = data["meta"]
    types = meta.get("types")
    if not isinstance(types, list) or not types or not all(isinstance(t, str) for t in types) or len(set(types)) != len(types):
        raise DatasetError(f"{path!r}: meta.types must be a list of distinct type names, got {types!r}")
    size = meta.get("image_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise DatasetError(f"{path!r}: meta.image_size must be [W, H] positive integers, got {size!r}")
    imgs = data["images"]
    if not imgs:
        raise DatasetError(f"{path!r}: 'images' must be a non-empty list")
    out = []
    for k, im in enumerate(imgs):
        where = f"{path!r}: images[{k}]"
        if not isinstance(im, dict):
            raise DatasetError(f"{where} must be an object")
        f = im.get("file")
        if not isinstance(f, str) or not f or os.path.isabs(f) or ".." in f.split("/"):
            raise DatasetError(f"{where}.file must be a relative file name, got {f!r}")
        if im.get("split") not in SPLITS:
            raise DatasetError(f"{where}.split must be one of {SPLITS}, got {im.get('split')!r}")
        if not isinstance(im.get("episode_seed"), int) or isinstance(im.get("episode_seed"), bool):
            raise DatasetError(f"{where}.episode_seed must be an integer, got {im.get('episode_seed')!r}")
        socks = im.get("sockets")
        if not isinstance(socks, list):
            raise DatasetError(f"{where}.sockets must be a list")
        labels = []
        for j, s in enumerate(socks):
            sw = f"{where}.sockets[{j}]"
            if not isinstance(s, dict):
                raise DatasetError(f"{sw} must be an object")
            b = s.get("box")
            if not (isinstance(b, list) and len(b) == 4 and all(_num(v) for v in b)):
                raise DatasetError(f"{sw}.box must be 4 finite numbers [u0, v0, u1, v1], got {b!r}")
            if not (0 <= b[0] < b[2] <= size[0] and 0 <= b[1] < b[3] <= size[1]):
                raise DatasetError(f"{sw}.box {b!r} is empty or outside the {size[0]}x{size[1]} image")
            if s.get("type") not in types:
                raise DatasetError(f"{sw}.type {s.get('type')!r} is not one of meta.types {types}")
            if not isinstance(s.get("truncated"), bool):
                raise DatasetError(f"{sw}.truncated must be true or false, got {s.get('truncated')!r}")
            labels.append(SocketLabel(tuple(float(v) for v in b), s["type"], s["truncated"]))
        out.append(LabelledImage(os.path.join(root, f), im["split"], im["episode_seed"], tuple(labels)))
    return Dataset(root, tuple(types), (size[0], size[1]), tuple(out), hashlib.sha256(raw).hexdigest())
