"""Socket detector (Zhang et al. III-A): data set schema, checkpoint I/O, scoring,
and the shipped checkpoint on fresh renders of the cell."""

import json

import numpy as np
import pytest
import torch

from tasks import make_env
from vfi.perception.detector import (
    DEFAULT_DETECTOR,
    Detection,
    DetectorError,
    SocketDetector,
    SocketNet,
    box_iou,
    load_detector,
    save_detector,
)
from vfi.perception.detector_data import DatasetError, LabelledImage, SocketLabel, load_dataset, save_labels
from vfi.perception.detector_train import score_detections

TYPES = ["rj45", "hdmi", "usb-a"]
META = dict(types=TYPES, input_size=[640, 480], widths=[8, 16, 16], stride=8, train_command="test",
            dataset_sha256="0" * 64, train_seeds=[0, 1])


def _write(tmp_path, images, meta=None):
    save_labels(str(tmp_path), meta or dict(types=TYPES, image_size=[640, 480]), images)


def _img(**kw):
    im = dict(file="00000.png", split="train", episode_seed=3,
              sockets=[dict(box=[10.0, 20.0, 40.0, 35.0], type="hdmi", truncated=False)])
    im.update(kw)
    return im


def test_dataset_round_trip(tmp_path):
    _write(tmp_path, [_img(), _img(file="00001.png", split="val", sockets=[])])
    d = load_dataset(str(tmp_path))
    assert d.types == tuple(TYPES) and d.image_size == (640, 480)
    assert d.split("train")[0].sockets[0] == SocketLabel((10.0, 20.0, 40.0, 35.0), "hdmi", False)
    assert len(d.split("val")) == 1 and len(d.digest) == 64


@pytest.mark.parametrize("image, needle", [
    (_img(split="holdout"), "split"),
    (_img(file="../x.png"), "file"),
    (_img(episode_seed="3"), "episode_seed"),
    (_img(sockets=[dict(box=[10, 20, 5, 35], type="hdmi", truncated=False)]), "box"),
    (_img(sockets=[dict(box=[10, 20, 700, 35], type="hdmi", truncated=False)]), "outside"),
    (_img(sockets=[dict(box=[10, 20, 30], type="hdmi", truncated=False)]), "4 finite numbers"),
    (_img(sockets=[dict(box=[10, 20, 30, 40], type="vga", truncated=False)]), "'vga'"),
    (_img(sockets=[dict(box=[10, 20, 30, 40], type="hdmi")]), "truncated"),
])
def test_malformed_labels_name_the_problem(tmp_path, image, needle):
    _write(tmp_path, [image])
    with pytest.raises(DatasetError, match="images\\[0\\]") as e:
        load_dataset(str(tmp_path))
    assert needle in str(e.value)


def test_bad_data_set_files(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(str(tmp_path))
    (tmp_path / "labels.json").write_text("{not json")
    with pytest.raises(DatasetError, match="corrupt"):
        load_dataset(str(tmp_path))
    (tmp_path / "labels.json").write_text(json.dumps({"schema": "vfi-ft-calibration", "version": 1}))
    with pytest.raises(DatasetError, match="not a vfi-detector-dataset"):
        load_dataset(str(tmp_path))
    _write(tmp_path, [_img()], meta=dict(types=TYPES, image_size=[640]))
    with pytest.raises(DatasetError, match="image_size"):
        load_dataset(str(tmp_path))


def _detector(seed=0):
    torch.manual_seed(seed)
    net = SocketNet(3, (8, 16, 16))
    with torch.no_grad():  # non-trivial batch-norm statistics
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return SocketDetector(net, dict(META))


def test_checkpoint_round_trip_identical_outputs(tmp_path):
    det = _detector()
    path = save_detector(det, tmp_path / "d.pt")
    det2 = load_detector(path)
    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    a, b = det.raw(rgb), det2.raw(rgb)
    assert a.shape == (1, 7, 60, 80)
    assert torch.equal(a, b)
    assert det2.detect(rgb, 0.01) == det.detect(rgb, 0.01)
    assert not torch.equal(_detector(1).raw(rgb), a)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(DetectorError, match="does not exist"):
        load_detector(tmp_path / "missing.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(DetectorError, match="corrupt"):
        load_detector(bad)
    path = save_detector(_detector(), tmp_path / "d.pt")
    ck = torch.load(path, weights_only=True)
    torch.save(dict(ck, schema="something-else"), tmp_path / "s.pt")
    with pytest.raises(DetectorError, match="not a vfi-socket-detector"):
        load_detector(tmp_path / "s.pt")
    torch.save(dict(ck, meta=dict(ck["meta"], widths=[8, 16, 32])), tmp_path / "w.pt")
    with pytest.raises(DetectorError, match="do not fit"):
        load_detector(tmp_path / "w.pt")
    torch.save(dict(ck, meta={k: v for k, v in ck["meta"].items() if k != "types"}), tmp_path / "m.pt")
    with pytest.raises(DetectorError, match="meta.types"):
        load_detector(tmp_path / "m.pt")
    # A wrong image is the caller's bug, not a bad file: a plain ValueError.
    with pytest.raises(ValueError, match="RGB uint8") as e:
        _detector().detect(np.zeros((480, 640), np.uint8))
    assert not isinstance(e.value, DetectorError)


def test_scoring():
    lab = LabelledImage("x.png", "test", 0, (SocketLabel((0, 0, 30, 15), "hdmi", False),
                                            SocketLabel((50, 0, 80, 25), "rj45", False),
                                            SocketLabel((600, 0, 640, 15), "usb-a", True)))
    perfect = [Detection((0, 0, 30, 15), "hdmi", 0.9), Detection((51, 1, 80, 25), "rj45", 0.8),
               Detection((600, 0, 640, 15), "usb-a", 0.7)]  # matches a truncated label: ignored
    m = score_detections([(perfect, lab)], tuple(TYPES))
    assert m["map50"] == 1.0 and m["type_accuracy"] == 1.0 and m["n_gt"]["usb-a"] == 0
    swapped = [Detection((0, 0, 30, 15), "rj45", 0.9), Detection((50, 0, 80, 25), "hdmi", 0.8)]
    m = score_detections([(swapped, lab)], tuple(TYPES))
    assert m["map50"] == 0.0 and m["type_accuracy"] == 0.0
    # Each labelled socket counted by what the best detection took it for; the truncated one not at all.
    assert m["confusion"]["hdmi"] == dict(rj45=1, hdmi=0, **{"usb-a": 0}, missed=0)
    assert m["confusion"]["rj45"]["hdmi"] == 1 and sum(m["confusion"]["usb-a"].values()) == 0
    low = [Detection((0, 0, 30, 15), "hdmi", 0.2)]  # under the detector's threshold: missed
    assert score_detections([(low, lab)], tuple(TYPES))["confusion"]["hdmi"]["missed"] == 1
    half = [Detection((0, 0, 30, 15), "hdmi", 0.9), Detection((200, 0, 230, 15), "hdmi", 0.95)]
    m = score_detections([(half, lab)], tuple(TYPES))
    assert m["ap50"]["hdmi"] == pytest.approx(0.5) and m["ap50"]["rj45"] == 0.0


@pytest.mark.sim
def test_shipped_detector_on_fresh_renders():

    import tasks  # noqa: F401
    from tasks.datasets import detection_hand_pose, render_view
    from vfi.config import CellConfig
    from vfi.control.robot_model import PandaModel

    det = load_detector(DEFAULT_DETECTOR)
    assert DEFAULT_DETECTOR.stat().st_size < 2_000_000
    cell = CellConfig()
    model = PandaModel()
    env = make_env("rj45", cell)
    u = env.unwrapped
    try:
        for seed, dx in ((700001, 0.0), (700002, -0.065)):
            rgb, labels = render_view(u, model, seed, detection_hand_pose(cell, dx=dx))
            target = [lb for lb in labels if lb["port"] == u.target_index]
            assert len(target) == 1 and not target[0]["truncated"]
            dets = [d for d in det.detect(rgb) if d.socket_type == "rj45"]
            iou = box_iou(np.array([d.box for d in dets]), np.array([target[0]["box"]]))
            assert iou.size and iou.max() > 0.5, (dets, target)
        # Camera over bare table beside the panel: nothing to find.
        rgb, labels = render_view(u, model, 700003, detection_hand_pose(cell, dx=0.0, dy=0.3))
        assert labels == []
        assert det.detect(rgb) == []
    finally:
        env.close()
    assert det.detect(np.full((480, 640, 3), 128, np.uint8)) == []


def test_eval_refuses_training_seeds(tmp_path):
    import cv2

    from vfi.eval.detector import EvalDetector, run_eval_detector

    ck = save_detector(_detector(), tmp_path / "d.pt")  # trained on episode seeds 0 and 1
    cv2.imwrite(str(tmp_path / "00000.png"), np.zeros((480, 640, 3), np.uint8))
    _write(tmp_path, [_img(episode_seed=1, split="test")])
    with pytest.raises(ValueError, match="used in training"):
        run_eval_detector(EvalDetector(data=str(tmp_path), checkpoint=str(ck), out=str(tmp_path / "ev")))
    _write(tmp_path, [_img(episode_seed=5, split="test")])
    res = run_eval_detector(EvalDetector(data=str(tmp_path), checkpoint=str(ck), out=str(tmp_path / "ev")))
    assert res["n_images"] == 1 and res["n_sockets"]["hdmi"] == 1 and res["ms_per_image_median"] > 0
