"""YOLO person training: augmentation geometry (datasets/yolo_augment.py), torch decode == numpy decode and the
YOLOv4 loss (models/yolo/loss.py), the task (training/yolo_task.py) and ``train.py ... trainer=smoke`` end to end."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import cv2
import numpy as np
import pytest
import torch

import configs
from configs.schema import YoloAugmentConfig, YoloLossConfig, YoloPersonConfig
from datasets.coco import CocoImageEntry, write_coco_json
from datasets.sample import Boxes2D
from datasets.yolo_augment import (YoloAugmenter, filter_boxes, hflip, hsv_jitter, letterbox_sample,
                                   mosaic)
from models.yolo import build_yolo
from models.yolo.loss import YoloLoss, decode_heads as decode_torch, init_head_biases
from runtime.yolo_post import YoloParams, decode_heads as decode_numpy

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------------ helpers


def synthetic_coco(folder: Path, n: int, seed: int, w: int = 160, h: int = 120) -> Path:
    """``n`` images of 1-3 coloured 'people' (body + head) on a textured background, one ignore region in every
    third image; written with the project's COCO writer. Returns the json path."""
    rng = np.random.default_rng(seed)
    entries = []
    for i in range(n):
        img = cv2.GaussianBlur(rng.integers(0, 120, (h, w, 3), dtype=np.uint8), (0, 0), 3)
        boxes, ignore = [], []
        for _ in range(int(rng.integers(1, 4))):
            bw, bh = int(rng.integers(10, 24)), int(rng.integers(28, 60))
            x, y = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
            colour = tuple(int(c) for c in rng.integers(150, 256, 3))
            cv2.rectangle(img, (x, y + bh // 4), (x + bw - 1, y + bh - 1), colour, -1)
            cv2.circle(img, (x + bw // 2, y + bh // 8), max(bh // 8, 2), (230, 190, 160), -1)
            boxes.append([x, y, x + bw, y + bh])
            ignore.append(False)
        if i % 3 == 0:
            boxes.append([0, 0, 12, 12])
            ignore.append(True)
        name = f"img/{i:04d}.png"
        (folder / "img").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        entries.append(CocoImageEntry(name, w, h, Boxes2D.create(boxes=boxes, ignore=ignore)))
    return write_coco_json(folder / "coco.json", entries)


def _mask_box(img: np.ndarray, colour: Tuple[int, int, int]) -> np.ndarray | None:
    """Continuous ``x1, y1, x2, y2`` of the pixels whose channels are on / off like the pure ``colour``."""
    on = np.array(colour) > 127
    m = np.all((img > 127) == on, axis=2)
    if m.sum() < 4:
        return None
    ys, xs = np.nonzero(m)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


COLOURS = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)]


def _rect_image(w: int, h: int, box: List[int], colour: Tuple[int, int, int]) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = colour
    return img


# ----------------------------------------------------------------------------------------------- augment


def test_letterbox_and_flip_keep_the_box_on_its_pixels() -> None:
    img = _rect_image(200, 100, [30, 20, 70, 60], (255, 255, 255))
    s, scale, pad = letterbox_sample(img, [[30, 20, 70, 60]], [[0, 0, 10, 10]], 128)
    assert s.image.shape == (128, 128, 3) and (scale, pad) == (0.64, (0, 32))
    np.testing.assert_allclose(s.boxes, [[19.2, 44.8, 44.8, 70.4]], atol=1e-4)
    np.testing.assert_allclose(_mask_box(s.image, (255, 255, 255)), s.boxes[0], atol=1.0)
    f = hflip(s)
    np.testing.assert_allclose(_mask_box(f.image, (255, 255, 255)), f.boxes[0], atol=1.0)
    np.testing.assert_allclose(f.ignore, [[128 - 6.4, 32, 128, 38.4]], atol=1e-4)  # ignore regions follow


@pytest.mark.parametrize("seed", range(12))
def test_mosaic_boxes_match_their_pixels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    images, boxes, ignores = [], [], []
    for k in range(4):
        w, h = int(rng.integers(80, 200)), int(rng.integers(80, 200))
        bw, bh = int(rng.integers(10, w // 2)), int(rng.integers(10, h // 2))
        x, y = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
        images.append(_rect_image(w, h, [x, y, x + bw, y + bh], COLOURS[k]))
        boxes.append(np.array([[x, y, x + bw, y + bh]], np.float32))
        ignores.append(np.zeros((0, 4), np.float32))
    out = mosaic(images, boxes, ignores, 128, rng, scale_range=(0.6, 1.2), min_box_px=2.0, min_visible_frac=0.25)
    assert out.image.shape == (128, 128, 3)
    for b in np.concatenate([out.boxes, out.ignore]):  # demoted boxes became ignore regions, still on their pixels
        if min(b[2] - b[0], b[3] - b[1]) < 2:  # a sliver at a quadrant edge: too thin to check on pixels
            continue
        cx, cy = int((b[0] + b[2]) / 2), int((b[1] + b[3]) / 2)
        colour = next(c for c in COLOURS if np.all((out.image[cy, cx] > 127) == (np.array(c) > 127)))
        np.testing.assert_allclose(_mask_box(out.image, colour), b, atol=1.5)
    every = np.concatenate([out.boxes, out.ignore])
    for c in COLOURS:  # every visible rectangle has its box
        m = _mask_box(out.image, c)
        if m is not None and min(m[2] - m[0], m[3] - m[1]) >= 3:
            assert np.any(np.all(np.abs(every - m) <= 1.5, axis=1)), (c, m, every)
    assert np.all(out.boxes[:, 2] - out.boxes[:, 0] >= 2) and np.all(out.boxes[:, 3] - out.boxes[:, 1] >= 2)


def test_augmenter_mosaic_flip_consistent_and_reproducible() -> None:
    cfg = YoloAugmentConfig(mosaic_prob=1.0, flip_prob=1.0, hsv_h=0.0, hsv_s=0.0, hsv_v=0.0)
    items = [{"image": _rect_image(160, 120, [40, 30, 80, 100], COLOURS[k]),
              "boxes": np.array([[40, 30, 80, 100]], np.float32), "ignore": np.zeros((0, 4), np.float32)}
             for k in range(4)]
    aug = YoloAugmenter(cfg, 128)
    calls: List[int] = []

    def load(i: int) -> Dict[str, np.ndarray]:  # a new colour per call (the mosaic may draw an index twice)
        calls.append(i)
        return items[(len(calls) - 1) % 4]

    out = aug(0, load, 4, np.random.default_rng(3))
    assert len(calls) == 4 and 0 in calls
    again = aug(0, load, 4, np.random.default_rng(3))
    np.testing.assert_array_equal(out.image, again.image)
    assert len(out.boxes) >= 1
    for b in np.concatenate([out.boxes, out.ignore]):
        if min(b[2] - b[0], b[3] - b[1]) < 2:
            continue
        cx, cy = int((b[0] + b[2]) / 2), int((b[1] + b[3]) / 2)
        colour = next(c for c in COLOURS if np.all((out.image[cy, cx] > 127) == (np.array(c) > 127)))
        np.testing.assert_allclose(_mask_box(out.image, colour), b, atol=1.5)


def test_filter_boxes_demotes_small_and_cropped_boxes_to_ignore() -> None:
    boxes = np.array([[0, 0, 10, 10], [0, 0, 1.5, 10], [0, 0, 10, 2]], np.float32)
    full = np.array([100, 15, 200], np.float32)
    kept, ignore = filter_boxes(boxes, full, np.array([[5, 5, 6, 6]], np.float32), min_box_px=2.0,
                                min_visible_frac=0.25)
    np.testing.assert_array_equal(kept, [[0, 0, 10, 10]])
    assert len(ignore) == 3  # the old one + the too thin one + the 10 % visible one


def test_hsv_jitter_changes_colour_not_geometry() -> None:
    img = _rect_image(64, 48, [10, 10, 30, 40], (200, 60, 60))
    out = hsv_jitter(img, np.random.default_rng(0), h_gain=0.015, s_gain=0.7, v_gain=0.4)
    assert out.shape == img.shape and out.dtype == np.uint8 and not np.array_equal(out, img)
    assert np.all(out[:10] == 0)  # black stays black


@pytest.mark.parametrize("bad, match", [(np.zeros((32, 32, 4), np.uint8), "4 channels"),
                                        (np.zeros((32, 32), np.uint8), "2 dimensions"),
                                        (np.zeros((32, 32, 3), np.float32), "uint8")])
def test_bad_images_are_refused(bad: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        letterbox_sample(bad, None, None, 64)
    ok = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match=f"mosaic image 2.*{match}"):
        mosaic([ok, ok, bad, ok], [None] * 4, [None] * 4, 64, np.random.default_rng(0), scale_range=(1, 1),
               min_box_px=2, min_visible_frac=0.25)


# --------------------------------------------------------------------------------------------- decode, loss


@pytest.mark.parametrize("variant", ["yolov4", "yolov4-tiny"])
def test_torch_decode_equals_numpy_decode(variant: str) -> None:
    params = YoloParams.for_variant(variant, num_classes=2, input_size=128)
    g = torch.Generator().manual_seed(0)
    outs = [torch.randn(2, len(m) * 7, 128 // s, 128 // s, generator=g) * 3
            for s, m in zip(params.strides, params.masks)]
    outs[0][0, 2, 0, 0] = 40.0  # above the exp clamp: both clamp the same way
    nb, ns = decode_numpy([o.numpy() for o in outs], params)
    tb, ts = decode_torch([o.double() for o in outs], params)
    np.testing.assert_allclose(tb.numpy(), nb, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(ts.numpy(), ns, rtol=1e-12, atol=1e-12)
    fb, fs = decode_torch(outs, params)  # float32, as in training
    np.testing.assert_allclose(fb.numpy(), nb, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(fs.numpy(), ns, atol=1e-6)


def test_anchor_assignment_best_and_above_iou_t() -> None:
    params = YoloParams.yolov4(input_size=128)
    loss = YoloLoss(params, YoloLossConfig())
    sel = loss.assign(torch.tensor([[36.0, 75.0], [3.0, 3.0]]))
    a = np.array(params.anchors)
    inter = np.minimum(36, a[:, 0]) * np.minimum(75, a[:, 1])
    iou = inter / (36 * 75 + a.prod(1) - inter)
    np.testing.assert_array_equal(sel[0].numpy(), (iou > 0.213) | (np.arange(9) == 3))
    assert sel[1].tolist() == [True] + [False] * 8  # tiny box: only its best anchor
    tiny = YoloLoss(YoloParams.yolov4_tiny(input_size=128), YoloLossConfig())
    s = tiny.assign(torch.tensor([[6.0, 8.0]]))  # best anchor 0 is unused by yolov4-tiny's masks
    assert not s[0, 0] and s[0].sum() == 1 and s[0, 1]


def _head_inputs(params: YoloParams, bsz: int = 1) -> List[torch.Tensor]:
    outs = []
    for s, m in zip(params.strides, params.masks):
        g = params.input_size // s
        o = torch.zeros(bsz, len(m), 5 + params.num_classes, g, g)
        o[:, :, 4] = -4.0
        outs.append(o.reshape(bsz, -1, g, g).requires_grad_(True))
    return outs


@pytest.mark.parametrize("neighbours", [False, True])
def test_neighbour_cells_add_the_two_nearest_cells(neighbours: bool) -> None:
    """A ground truth centred at (3.25, 3.75) cells of the stride-16 head is a positive (objectness target 1:
    negative gradient at logit -4) in its own cell (col 3, row 3) and, with ``neighbour_cells``, in the nearest
    horizontal (col 2) and vertical (row 4) neighbour; in no other cell."""
    params = YoloParams.yolov4_tiny(input_size=128, scale_x_y=(2.0, 2.0))
    crit = YoloLoss(params, YoloLossConfig(neighbour_cells=neighbours))
    gt = torch.tensor([[52.0 - 16, 60.0 - 24, 52.0 + 16, 60.0 + 24]])  # centre (52, 60) px, 32 x 48
    outs = _head_inputs(params)
    total, logs = crit(outs, [gt], [torch.zeros(1, dtype=torch.long)], [torch.zeros(0, 4)])
    total.backward()
    grad = outs[0].grad.view(1, 3, 6, 8, 8)[0, :, 4]  # (anchor, row, col) objectness gradients, stride 16
    positive = sorted({(int(r), int(c)) for _, r, c in torch.nonzero(grad < 0).tolist()})
    assert positive == ([(3, 2), (3, 3), (4, 3)] if neighbours else [(3, 3)])
    sel = crit.assign(gt[:, 2:] - gt[:, :2])[0]
    assigned = sum(int(sel[list(m)].sum()) for m in params.masks)  # (head, anchor) pairs; anchor 3 is on both
    assert float(logs["num_pos"]) == assigned * (3 if neighbours else 1)


def test_neighbour_cells_need_scale_x_y_2() -> None:
    with pytest.raises(ValueError, match="neighbour_cells.*scale_x_y"):
        YoloPersonConfig(variant="yolov4-tiny", loss=YoloLossConfig(neighbour_cells=True))
    cfg = YoloPersonConfig(variant="yolov4-tiny", scale_x_y=[2.0, 2.0], loss=YoloLossConfig(neighbour_cells=True))
    assert cfg.params_overrides()["scale_x_y"] == (2.0, 2.0)
    with pytest.raises(ValueError, match="scale_x_y"):
        YoloPersonConfig(variant="yolov4-tiny", scale_x_y=[2.0])


def test_ignore_thresh_and_ignore_regions_remove_objectness_loss() -> None:
    params = YoloParams.yolov4_tiny(input_size=128)
    gt = torch.tensor([[40.0, 40.0, 72.0, 72.0]])  # centre (56, 56): cell (3, 3) of the stride-16 head
    gt_wh = gt[:, 2:] - gt[:, :2]

    def obj_grad(ignore_thresh: float, ignore: torch.Tensor) -> torch.Tensor:
        outs = _head_inputs(params)
        crit = YoloLoss(params, YoloLossConfig(ignore_thresh=ignore_thresh))
        sel = crit.assign(gt_wh)[0]
        # head 0 (stride 16), anchors 1, 2, 3: a non-assigned anchor predicting the ground truth exactly
        a_local = next(i for i, a in enumerate(params.masks[0]) if not sel[a])
        aw, ah = params.anchors[params.masks[0][a_local]]
        k = params.scale_x_y[0]
        with torch.no_grad():
            o = outs[0].view(1, 3, 6, 8, 8)
            off = (0.5 + 0.5 * (k - 1)) / k  # sigmoid(t) * k - (k - 1) / 2 = 0.5
            o[0, a_local, 0, 3, 3] = o[0, a_local, 1, 3, 3] = float(np.log(off / (1 - off)))
            o[0, a_local, 2, 3, 3], o[0, a_local, 3, 3, 3] = float(np.log(32 / aw)), float(np.log(32 / ah))
        total, _ = crit(outs, [gt], [torch.zeros(1, dtype=torch.long)], [ignore])
        total.backward()
        return outs[0].grad.view(1, 3, 6, 8, 8)[0, a_local, 4, 3, 3], outs[0].grad.view(1, 3, 6, 8, 8)[0, :, 4, 0, 0]

    no_region = torch.zeros(0, 4)
    g_ign, _ = obj_grad(0.7, no_region)
    g_all, _ = obj_grad(1.0, no_region)
    assert g_ign == 0.0 and g_all > 0.0  # IoU 1 > ignore_thresh: no objectness loss for that prediction
    _, corner = obj_grad(0.7, torch.tensor([[0.0, 0.0, 16.0, 16.0]]))  # the top-left cell's boxes lie inside
    assert torch.all(corner == 0.0)
    _, corner = obj_grad(0.7, no_region)
    assert torch.all(corner > 0.0)


def test_loss_finite_and_falls_on_a_fixed_batch(tmp_path: Path) -> None:
    torch.manual_seed(0)
    params = YoloParams.yolov4_tiny(input_size=128)
    model = build_yolo("yolov4-tiny", 1)
    init_head_biases(model, params)
    aug = YoloAugmenter(YoloAugmentConfig(), 128)
    from datasets.coco import CocoPersonDataset

    ds = CocoPersonDataset(synthetic_coco(tmp_path, 2, seed=1))
    samples = [aug.letterbox_only(ds[i]) for i in range(2)]
    images = torch.stack([torch.from_numpy(s.image.transpose(2, 0, 1).copy()) for s in samples]).float() / 255
    boxes = [torch.from_numpy(s.boxes) for s in samples]
    labels = [torch.zeros(len(b), dtype=torch.long) for b in boxes]
    ignore = [torch.from_numpy(s.ignore) for s in samples]
    crit = YoloLoss(params, YoloLossConfig())
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(30):
        total, logs = crit(model(images), boxes, labels, ignore)
        assert torch.isfinite(total) and all(torch.isfinite(v) for v in logs.values())
        opt.zero_grad()
        total.backward()
        opt.step()
        losses.append(float(total.detach()))
    assert logs["num_pos"] > 0
    assert losses[-1] < 0.5 * losses[0], losses


def test_loss_without_ground_truth_is_finite_and_reaches_every_head() -> None:
    params = YoloParams.yolov4_tiny(input_size=64)
    outs = _head_inputs(params, bsz=2)
    total, logs = YoloLoss(params, YoloLossConfig())(outs, [torch.zeros(0, 4)] * 2,
                                                     [torch.zeros(0, dtype=torch.long)] * 2, [torch.zeros(0, 4)] * 2)
    total.backward()
    assert torch.isfinite(total) and float(logs["num_pos"]) == 0.0
    assert all(o.grad is not None for o in outs)


# ----------------------------------------------------------------------------------------------------- task


def _task_cfg(tmp_path: Path, *extra: str):
    train = synthetic_coco(tmp_path / "train", 6, seed=2)
    val = synthetic_coco(tmp_path / "val", 3, seed=3)
    return configs.to_dataclass(configs.compose_config([
        "detector=yolo_person_tiny", f"detector.train_json={train}", f"detector.val_json={val}",
        "detector.input_size=128", *extra]))


def test_task_data_loss_evaluate_and_images(tmp_path: Path) -> None:
    from torch.utils.data import DataLoader

    from training.task import DeviceLoader
    from training.yolo_task import YoloPersonTask

    task = YoloPersonTask(_task_cfg(tmp_path))
    model = task.build_model()
    train = task.train_dataset()
    np.random.seed(0)
    item = train[0]
    assert item["image"].shape == (3, 128, 128) and item["image"].dtype == torch.uint8
    batch = task.collate([train[i] for i in range(2)])
    total, logs = task.loss(model, batch)
    assert torch.isfinite(total) and {"loss_box", "loss_obj", "loss_cls", "num_pos"} <= set(logs)
    groups = task.parameter_groups(model)
    assert groups[1]["weight_decay"] == 0.0 and all(p.ndim == 1 for p in groups[1]["params"])
    val = task.val_dataset()
    loader = DeviceLoader(DataLoader(val, batch_size=2, collate_fn=task.collate), task, torch.device("cpu"))
    model.eval()
    with torch.no_grad():
        metrics = task.evaluate(model, loader)
        images = task.images_for_tensorboard(model, next(iter(loader)))
    assert {"AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "primary"} <= set(metrics)
    assert metrics["primary"] == metrics["AP50"] and 0.0 <= metrics["AP50"] <= 1.0
    assert images and all(i.dtype == np.uint8 and i.ndim == 3 and i.shape[2] == 3 for i in images.values())


def test_task_bad_inputs(tmp_path: Path) -> None:
    from training.yolo_task import YoloPersonTask, predict

    task = YoloPersonTask(_task_cfg(tmp_path))
    model = task.build_model().eval()
    with pytest.raises(ValueError, match="empty image list"):
        predict(model, [], task.params)
    with pytest.raises(ValueError, match="3 channels"):
        predict(model, [np.zeros((40, 40, 4), np.uint8)], task.params)
    with pytest.raises(ValueError, match="empty batch"):
        task.collate([])
    # an image list with no images at all
    (tmp_path / "empty.json").write_text(json.dumps({"images": [], "annotations": [],
                                                      "categories": [{"id": 1, "name": "person"}]}))
    empty = YoloPersonTask(_task_cfg(tmp_path / "e", f"detector.train_json={tmp_path / 'empty.json'}"))
    with pytest.raises(ValueError, match="no images"):
        empty.train_dataset()
    # not the simulator and no json given
    other = YoloPersonTask(configs.to_dataclass(configs.compose_config(["detector=yolo_person_tiny",
                                                                        "dataset=kitti_agv"])))
    with pytest.raises(ValueError, match="detector.train_json is empty"):
        other.train_dataset()


def test_freeze_backbone_steps_zeroes_backbone_gradients(tmp_path: Path) -> None:
    from training.yolo_task import YoloPersonTask

    task = YoloPersonTask(_task_cfg(tmp_path, "detector.freeze_backbone_steps=1"))
    model = task.build_model()
    np.random.seed(0)
    batch = task.collate([task.train_dataset()[i] for i in range(2)])
    grads = []
    for _ in range(2):
        model.zero_grad()
        total, logs = task.loss(model, batch)
        total.backward()
        grads.append((logs["backbone_frozen"], sum(float(p.grad.abs().sum()) for p in model.backbone.parameters()),
                      sum(float(p.grad.abs().sum()) for p in model.heads.parameters())))
    (f0, b0, h0), (f1, b1, h1) = grads
    assert (f0, f1) == (1.0, 0.0) and b0 == 0.0 and h0 > 0 and b1 > 0


# --------------------------------------------------------------------------------------------- end to end


def test_train_py_smoke_run_writes_a_checkpoint(tmp_path: Path) -> None:
    train = synthetic_coco(tmp_path / "train", 8, seed=4)
    val = synthetic_coco(tmp_path / "val", 2, seed=5)
    work = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    env.pop("RANK", None)
    env.pop("WORLD_SIZE", None)
    res = subprocess.run([sys.executable, str(REPO / "train.py"), "detector=yolo_person_tiny", "trainer=smoke",
                          f"detector.train_json={train}", f"detector.val_json={val}", "detector.input_size=128",
                          "trainer.device=cpu", "trainer.ema_decay=0.9", f"work_dir={work}"], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-4000:]
    runs = list((work / "train" / "yolo_person_tiny").iterdir())
    assert len(runs) == 1 and (runs[0] / "last.pt").is_file() and (runs[0] / "best.pt").is_file()
    metrics = json.loads((runs[0] / "metrics.json").read_text())
    assert metrics["step"] == 20 and "AP50" in metrics["metrics"] and "primary" in metrics["metrics"]
    from training.checkpoint import inference_weights, load_checkpoint

    ckpt = load_checkpoint(runs[0] / "last.pt")
    assert ckpt["ema"]["updates"] == 20
    assert ", EMA weights)" in res.stdout
    fresh = build_yolo("yolov4-tiny", 1)
    fresh.load_state_dict(ckpt["model"])  # plain YoloDetector state dicts: the trained weights ...
    fresh.load_state_dict(inference_weights(ckpt))  # ... and the EMA ones export.py loads


# ----------------------------------------------------------------------- shared trainer: trainer.cpu_bf16


@pytest.mark.parametrize("cpu_bf16", [False, True])
def test_trainer_cpu_bf16_autocasts_the_training_forward(tmp_path: Path, cpu_bf16: bool) -> None:
    """``trainer.cpu_bf16`` (added for the YOLO CPU preset): the task's loss runs under bfloat16 autocast on the
    CPU, the loop still trains and checkpoints; off (the default), nothing is autocast."""
    from configs.schema import ToyConfig, TrainerConfig
    from training.toy_task import ToyTask
    from training.trainer import Trainer

    seen: List[Tuple[bool, torch.dtype]] = []

    class Probe(ToyTask):
        def loss(self, model, batch):  # type: ignore[no-untyped-def]
            seen.append((torch.is_autocast_enabled("cpu"), model(batch["x"]).dtype))
            return super().loss(model, batch)

    cfg = TrainerConfig(steps=3, batch_size=8, eval_every=3, ckpt_every=3, log_every=1, num_workers=0, device="cpu",
                        tensorboard=False, cpu_bf16=cpu_bf16)
    metrics = Trainer(Probe(ToyConfig(n_train=32, n_val=8)), cfg, tmp_path / "run", seed=0).fit()
    assert len(seen) == 3 and all(s == (cpu_bf16, torch.bfloat16 if cpu_bf16 else torch.float32) for s in seen)
    assert np.isfinite(metrics["primary"]) and (tmp_path / "run" / "last.pt").is_file()
