"""The YOLO person detector (YOLOv4 / YOLOv4-tiny, ``detector=yolo_person`` / ``yolo_person_tiny``) as a
:class:`training.task.Task` of the shared trainer.

* **Model**: :func:`models.yolo.build_yolo` ``(variant, len(class_names))`` with prior head biases
  (:func:`models.yolo.loss.init_head_biases`), or, with ``detector.init_weights`` set, the 80-class Darknet COCO
  ``.weights`` of ``variant`` loaded and sliced to ``person`` (:func:`models.yolo.person_model_from_coco`).
  ``detector.freeze_backbone_steps`` zeroes the backbone's gradients for the first steps (the step is counted by a
  head BatchNorm's ``num_batches_tracked``, which is in every checkpoint, so a resumed run freezes correctly; the
  frozen backbone's BatchNorm statistics still adapt and AdamW's decoupled weight decay still applies).
* **Data**: COCO jsons (:class:`datasets.coco.CocoPersonDataset`): ``detector.train_json`` / ``val_json``, empty =
  the simulator's COCO export of its ``train`` / ``val`` split (:meth:`configs.schema.DatasetConfig.simulator_config`,
  :func:`datasets.sim.generate.split_root`; generated when missing, by rank 0 first under torchrun). Training samples
  are augmented by :class:`datasets.yolo_augment.YoloAugmenter` (mosaic, flip, HSV) with a generator drawn from
  numpy's global RNG, which the trainer seeds per sample, so augmentation is reproducible and resumable.
* **Loss**: :class:`models.yolo.loss.YoloLoss` (CIoU + BCE objectness + BCE class).
* **Evaluation**: the deployment path, :func:`runtime.yolo_post.preprocess_batch` -> model ->
  :func:`runtime.yolo_post.postprocess` (at ``detector.eval_conf_threshold``), then COCO AP
  (:func:`evaluation.coco_eval.evaluate_coco`) against the validated ground truth; ``primary`` = ``AP50``.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from configs.schema import Config, DatasetKind, YoloPersonConfig
from datasets.coco import CocoPersonDataset
from datasets.yolo_augment import YoloAugmenter, draw_boxes
from evaluation.coco_eval import detections_to_results, evaluate_coco, gt_from_records
from models.yolo import build_yolo, load_darknet_weights, person_model_from_coco
from models.yolo.detector import YoloDetector
from models.yolo.loss import YoloLoss, init_head_biases
from runtime.yolo_post import YoloParams, postprocess, preprocess_batch
from training import distributed as D
from training.task import Scalar, Task

__all__ = ["YoloTrainDataset", "YoloValDataset", "YoloPersonTask", "predict"]

log = logging.getLogger(__name__)

#: Validation images drawn in TensorBoard (from the first validation batch).
_TB_IMAGES = 4


class YoloTrainDataset(Dataset):
    """Augmented training samples: ``{"image": (3, S, S) uint8, "boxes": (N, 4) float32 network pixels,
    "labels": (N,) int64, "ignore": (M, 4) float32}``."""

    def __init__(self, base: CocoPersonDataset, augmenter: YoloAugmenter, augment: bool = True) -> None:
        if len(base) == 0:
            raise ValueError(f"{base.json_path}: the training set has no images")
        self.base, self.augmenter, self.augment = base, augmenter, augment

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> Dict[str, torch.Tensor]:
        if self.augment:
            # a generator seeded from numpy's global RNG, which the trainer seeds from (seed, epoch, index)
            rng = np.random.default_rng(int(np.random.randint(0, 2**63 - 1, dtype=np.int64)))
            s = self.augmenter(index, self.base.__getitem__, len(self.base), rng)
        else:
            s = self.augmenter.letterbox_only(self.base[index])
        return {"image": torch.from_numpy(np.ascontiguousarray(s.image.transpose(2, 0, 1))),
                "boxes": torch.from_numpy(s.boxes.astype(np.float32)),
                "labels": torch.zeros(len(s.boxes), dtype=torch.long),
                "ignore": torch.from_numpy(s.ignore.astype(np.float32))}


class YoloValDataset(Dataset):
    """Raw validation images (letterboxed later by the deployment's :func:`runtime.yolo_post.preprocess_batch`):
    ``{"raw_image": (H, W, 3) uint8, "boxes", "ignore": original pixels, "image_id"}``; :attr:`gt` is the
    pycocotools ground truth of the validated records."""

    def __init__(self, base: CocoPersonDataset) -> None:
        if len(base) == 0:
            raise ValueError(f"{base.json_path}: the validation set has no images")
        self.base = base
        self.category_id = int(base.category.get("id", 1))
        self.gt = gt_from_records(base.records, self.category_id)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> Dict[str, Any]:
        item = self.base[index]
        return {"raw_image": item["image"], "boxes": item["boxes"], "ignore": item["ignore"],
                "image_id": item["image_id"]}


def predict(model: nn.Module, images: Sequence[np.ndarray], params: YoloParams) -> List[np.ndarray]:
    """Per image ``(N, 5)`` ``u, v, w, h, confidence`` in original pixels: the deployment's preprocessing and
    post-processing (:mod:`runtime.yolo_post`) around ``model``; raises ``ValueError`` for an empty list or a
    malformed image (not ``(H, W, 3)`` uint8)."""
    batch, infos = preprocess_batch(list(images), params.input_size, params.pad_value)
    device = next(model.parameters()).device
    with torch.no_grad():
        outs = model(torch.from_numpy(batch).to(device))
    return postprocess([o.detach().float().cpu().numpy() for o in outs], infos, params)


class YoloPersonTask(Task):
    """``detector=yolo_person`` / ``yolo_person_tiny`` (see the module docstring).

    Args:
        cfg: the whole config (``detector`` a :class:`configs.schema.YoloPersonConfig`; ``dataset.kind`` and
            ``data_root`` locate the simulator's default data).
    """

    def __init__(self, cfg: Config) -> None:
        if not isinstance(cfg.detector, YoloPersonConfig):
            raise TypeError(f"YoloPersonTask needs a YoloPersonConfig detector, got {type(cfg.detector).__name__}")
        self.conf = cfg
        self.det: YoloPersonConfig = cfg.detector
        self.name = self.det.name
        self.params = YoloParams.for_variant(self.det.variant, conf_threshold=self.det.conf_threshold,
                                             **self.det.params_overrides())
        self.eval_params = YoloParams.from_dict({**self.params.to_dict(),
                                                 "conf_threshold": self.det.eval_conf_threshold})
        self.criterion = YoloLoss(self.params, self.det.loss)
        self.augmenter = YoloAugmenter(self.det.augment, self.det.input_size, self.params.pad_value)
        self._model: Optional[YoloDetector] = None
        self._frozen = False

    # ------------------------------------------------------------------------------------------------ model

    def build_model(self) -> nn.Module:
        d = self.det
        if d.init_weights:
            if list(d.class_names) != ["person"]:
                raise ValueError(f"detector.init_weights: a COCO model can only be sliced to ['person'], but "
                                 f"detector.class_names={list(d.class_names)}")
            path = Path(d.init_weights)
            if not path.is_file():
                raise FileNotFoundError(f"detector.init_weights={d.init_weights!r}: no such file")
            coco = build_yolo(d.variant, num_classes=80)
            load_darknet_weights(coco, path)
            model = person_model_from_coco(coco)
            log.info("initialised %s from %s (80-class COCO, sliced to person)", d.variant, path)
        else:
            model = build_yolo(d.variant, num_classes=d.num_classes)
            init_head_biases(model, self.params)
        for m in model.modules():  # the step counter of freeze_backbone_steps (see the module docstring)
            if isinstance(m, nn.BatchNorm2d) and m.num_batches_tracked is not None:
                m.num_batches_tracked.zero_()
        if d.freeze_backbone_steps > 0:
            for p in model.backbone.parameters():
                p.register_hook(self._freeze_hook)
        self._model = model
        return model.train()

    def _freeze_hook(self, grad: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(grad) if self._frozen else grad

    def _step(self) -> int:
        """Training forwards done so far (a head BatchNorm's ``num_batches_tracked``; restored on resume)."""
        assert self._model is not None
        bn = self._model.heads[0].conv.bn
        return int(bn.num_batches_tracked) if bn is not None else 0

    def parameter_groups(self, model: nn.Module) -> List[Dict[str, Any]]:
        """Weight decay on convolution kernels only (not on BatchNorm parameters and biases)."""
        decay, no_decay = [], []
        for _, p in model.named_parameters():
            if p.requires_grad:
                (decay if p.ndim > 1 else no_decay).append(p)
        return [{"params": decay}, {"params": no_decay, "weight_decay": 0.0}]

    # ------------------------------------------------------------------------------------------------- data

    def _source(self, split: str, all_ranks: bool = True) -> Tuple[Path, Optional[str]]:
        d = self.det
        given, images = (d.train_json, d.train_images) if split == "train" else (d.val_json, d.val_images)
        if given:
            return Path(given), images or None
        key = f"detector.{split}_json"
        if self.conf.dataset.kind != DatasetKind.sim:
            raise ValueError(f"{key} is empty and dataset={self.conf.dataset.name} is not the simulator: set {key} "
                             f"to a COCO json")
        from datasets.sim.generate import COCO_FILE, generate_split, is_split_complete, split_root

        sim = self.conf.dataset.simulator_config()  # dataset.sim overrides applied, cache under dataset.root
        path = split_root(sim, split) / COCO_FILE

        def ensure() -> None:
            if not (is_split_complete(sim, split) and path.is_file()):
                log.warning("%s is missing: generating the simulator's %s split now (first use only; this can take "
                            "minutes: `python -m datasets.sim.generate --estimate`)", path, split)
                generate_split(sim, split)

        if all_ranks:
            D.rank0_first(ensure)
        else:
            ensure()
        return path, None

    def _coco(self, split: str, all_ranks: bool = True) -> CocoPersonDataset:
        """``all_ranks``: every rank calls this (a collective); else only this rank (the validation set)."""
        path, images = self._source(split, all_ranks)
        cache = int(self.det.cache_images_gb * 2**30) if split == "train" else 0
        ds = CocoPersonDataset(path, images, cache_bytes=cache)
        log.info("%s set: %s (%d images, %d person boxes; %s)", split, path, len(ds), ds.num_boxes(),
                 ds.counts.as_dict())
        return ds

    def data_folders(self) -> Dict[str, Optional[Path]]:
        """The folder of each split's COCO json: ``detector.<split>_json``'s, else the simulator's split folder."""
        out: Dict[str, Optional[Path]] = {}
        for split in ("train", "val"):
            given = self.det.train_json if split == "train" else self.det.val_json
            if given:
                out[split] = Path(given).parent
            elif self.conf.dataset.kind == DatasetKind.sim:
                from datasets.sim.generate import split_root

                out[split] = split_root(self.conf.dataset.simulator_config(), split)
            else:
                out[split] = None
        return out

    def train_dataset(self) -> Dataset:
        return YoloTrainDataset(self._coco("train"), self.augmenter)

    def val_dataset(self) -> Dataset:
        return YoloValDataset(self._coco("val", all_ranks=False))  # Trainer builds it on the main rank only

    def collate(self, batch: List[Dict[str, Any]]) -> Dict[str, Any]:
        """Training: images stacked ``(B, 3, S, S)`` uint8, per-image lists for the rest. Validation: lists."""
        if not batch:
            raise ValueError("collate: empty batch")
        if "raw_image" in batch[0]:
            return {k: [b[k] for b in batch] for k in ("raw_image", "boxes", "ignore", "image_id")}
        return {"images": torch.stack([b["image"] for b in batch]), "boxes": [b["boxes"] for b in batch],
                "labels": [b["labels"] for b in batch], "ignore": [b["ignore"] for b in batch]}

    # --------------------------------------------------------------------------------------------- training

    def loss(self, model: nn.Module, batch: Dict[str, Any]) -> Tuple[torch.Tensor, Dict[str, Scalar]]:
        logs: Dict[str, Scalar] = {}
        if self.det.freeze_backbone_steps > 0:
            self._frozen = self._step() < self.det.freeze_backbone_steps
            logs["backbone_frozen"] = float(self._frozen)
        images = batch["images"].float().div_(255.0)
        outputs = model(images)
        total, parts = self.criterion(outputs, batch["boxes"], batch["labels"], batch["ignore"])
        logs.update(parts)
        return total, logs

    # ------------------------------------------------------------------------------------------- evaluation

    def evaluate(self, model: nn.Module, loader: Any) -> Dict[str, float]:
        ds = loader.dataset
        if not isinstance(ds, YoloValDataset):
            raise TypeError(f"evaluate: expected the YoloValDataset of val_dataset(), got {type(ds).__name__}")
        results: List[Dict[str, Any]] = []
        n_det = n_img = 0
        for batch in loader:
            dets = predict(model, batch["raw_image"], self.eval_params)
            results.extend(detections_to_results(batch["image_id"], dets, ds.category_id))
            n_img += len(dets)
            n_det += sum(int((d[:, 4] > self.det.conf_threshold).sum()) for d in dets)
        metrics = evaluate_coco(ds.gt, results)
        metrics["primary"] = metrics["AP50"]
        metrics["dets_per_image"] = n_det / max(n_img, 1)  # at the deployment threshold conf_threshold
        return metrics

    def images_for_tensorboard(self, model: nn.Module, batch: Dict[str, Any]) -> Dict[str, np.ndarray]:
        """Up to four validation images: ground truth red, ignore regions gray, detections at or above
        ``conf_threshold`` green."""
        images = batch["raw_image"][:_TB_IMAGES]
        dets = predict(model, images, self.params)
        out = {}
        for i, (img, d) in enumerate(zip(images, dets)):
            canvas = draw_boxes(img, batch["boxes"][i], (255, 0, 0))
            canvas = draw_boxes(canvas, batch["ignore"][i], (128, 128, 128))
            xyxy = np.column_stack([d[:, :2], d[:, :2] + d[:, 2:4]]) if len(d) else np.zeros((0, 4))
            out[f"detections_{i}"] = draw_boxes(canvas, xyxy, (0, 255, 0), thickness=2)
        return out
