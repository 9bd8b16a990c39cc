"""TANet-ped (``detector=tanet_ped``) as a :class:`training.task.Task` of the shared trainer.

* **Model**: :func:`models.tanet.build_tanet_from_config` with the architecture :func:`build_arch`: the paper's
  :class:`models.tanet.arch.TANetArch` with the fields set in ``detector.arch`` replaced and
  ``num_dir_bins = detector.num_dir_bins``.
* **Data** (:mod:`datasets.lidar_dataset`): the frames of ``dataset`` (simulator split ``train`` by default,
  generated and cached on first use; KITTI-AGV; robot-format folders), hard negatives repeated or thinned by
  ``dataset.hard_negative_weight``. A training sample is augmented by :func:`datasets.augment.augment`
  (``detector.augment`` over :class:`datasets.augment.AugmentConfig`; GT sampling from a database built once from
  the training split and cached next to the data, unless ``detector.gt_database`` is false; hard-negative frames
  get no pasted pedestrians so they stay negatives), cropped to ``point_cloud_range`` and voxelised with a
  random pillar subset (:func:`models.tanet.prepare_sample`). Every random draw comes from one generator seeded
  from numpy's global RNG, which the trainer seeds per sample: reproducible and resumable.
* **Loss**: coarse and fine targets from the forward pass's coarse boxes (:func:`models.tanet.build_targets`),
  :class:`models.tanet.TANetLoss` with ``detector.loss``; every term and ``num_pos`` are logged.
* **Evaluation**: the validation split (no augmentation, deterministic voxelisation), the runtime
  post-processing (:func:`models.tanet.predict`) at ``detector.eval_score_threshold`` so the ranking is
  complete for AP, then :func:`evaluation.detection3d.evaluate_detections` (RoIs +-5 m and +-10 m, precision /
  recall at ``detector.score_threshold``). ``primary`` = ``ap3d@0.25/roi10``.
* **TensorBoard**: a bird's-eye view of the first validation frames (points grey, ground truth green, ignore
  boxes yellow, detections at ``score_threshold`` red).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from configs.schema import Config, TANetPedConfig
from datasets.augment import AugmentConfig, augment, filter_range
from datasets.gt_database import GTDatabase
from datasets.lidar_dataset import LidarFrameDataset, build_lidar_frames, load_or_build_gt_database
from evaluation.detection3d import evaluate_detections
from models.tanet import (IOU_OUTPUT, TANetArch, TANetLoss, TargetAssigner, build_anchors, build_assigner,
                          build_grid, build_postprocess_params, build_tanet_from_config, build_targets, collate_samples,
                          compact_targets, predict, prepare_sample)
from runtime.boxes import bev_corners
from runtime.postprocess3d import PostProcess3DParams
from runtime.voxelize import PillarGrid
from training import distributed as D
from training.task import Scalar, Task

__all__ = ["build_arch", "build_loss", "TANetTrainSet", "TANetEvalSet", "TANetPedTask", "bev_image", "PRIMARY"]

log = logging.getLogger(__name__)

#: The metric that selects ``best.pt``.
PRIMARY = "ap3d@0.25/roi10"
#: Validation frames drawn in TensorBoard (from the first validation batch).
_TB_IMAGES = 2



def build_arch(det: TANetPedConfig) -> TANetArch:
    """The paper's :class:`TANetArch` with ``det.arch``'s non-None fields, ``det.num_dir_bins`` and an IoU branch
    when ``det.iou_score_alpha > 0``."""
    try:
        return dataclasses.replace(TANetArch(), **det.arch.overrides(), num_dir_bins=det.num_dir_bins,
                                   iou_branch=det.iou_score_alpha > 0)
    except ValueError as e:
        raise ValueError(f"detector.arch={det.arch.overrides()}: {e}") from None


def build_loss(det: TANetPedConfig) -> TANetLoss:
    """:class:`TANetLoss` with ``det.loss``'s non-None weights (the others: TANetLoss's defaults)."""
    return TANetLoss(**det.loss.overrides())


# ---------------------------------------------------------------------------------------------------- data


def _pillar_item(points: np.ndarray, grid: PillarGrid, rng: Optional[np.random.Generator]) -> Dict[str, np.ndarray]:
    features, mask, means, coords = prepare_sample(points, grid, rng)
    return {"features": features, "mask": mask, "means": means, "coords": coords}


class TANetTrainSet(Dataset):
    """Augmented training samples of ``frames``: ``{"features" (P, T, 10) float32, "mask" (P, T) bool,
    "means" (P, 3) float32, "coords" (P, 2) int32, "gt_boxes" (M, 7) float32, "gt_ignore" (M,) bool,
    "frame_id" str}``, boxes cropped to the range (ignore boxes kept wherever they are). With ``assigner`` and
    ``anchors`` also ``"coarse_targets"``: the sample's CR targets (:func:`models.tanet.compact_targets`),
    assigned here so that the DataLoader worker does it beside the training step."""

    def __init__(self, frames: LidarFrameDataset, grid: PillarGrid, point_cloud_range: Sequence[float],
                 augment_cfg: Optional[AugmentConfig], database: Optional[GTDatabase],
                 assigner: Optional[TargetAssigner] = None, anchors: Optional[np.ndarray] = None) -> None:
        if len(frames) == 0:
            raise ValueError(f"{frames.name}: the training set is empty")
        if (assigner is None) != (anchors is None):
            raise ValueError("TANetTrainSet: give both assigner and anchors, or neither")
        self.frames, self.grid = frames, grid
        self.point_cloud_range = tuple(point_cloud_range)
        self.augment_cfg, self.database = augment_cfg, database
        self.assigner, self.anchors = assigner, anchors

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, idx: int) -> Dict[str, Any]:
        # One generator per sample, seeded from the global RNG the trainer seeds per (epoch, index).
        rng = np.random.default_rng(np.random.randint(2**31))
        fr = self.frames[idx]
        if self.augment_cfg is not None:
            db = None if fr.hard_negative else self.database  # hard negatives stay negatives
            points, boxes = augment(fr.points, fr.boxes, self.augment_cfg, rng, database=db,
                                    point_cloud_range=self.point_cloud_range)
        else:
            points, boxes = filter_range(fr.points, fr.boxes, self.point_cloud_range)
        item = _pillar_item(points, self.grid, rng)
        item.update(gt_boxes=boxes.boxes.astype(np.float32), gt_ignore=boxes.ignore.astype(bool),
                    frame_id=fr.frame_id)
        if self.assigner is not None:
            item["coarse_targets"] = compact_targets(
                self.assigner.assign(self.anchors, item["gt_boxes"], item["gt_ignore"]))
        return item


class TANetEvalSet(Dataset):
    """Validation samples: like :class:`TANetTrainSet` without augmentation and with the deterministic pillar
    selection, plus ``"points"`` (the cropped cloud, for the TensorBoard view)."""

    def __init__(self, frames: LidarFrameDataset, grid: PillarGrid, point_cloud_range: Sequence[float]) -> None:
        self.frames, self.grid = frames, grid
        self.point_cloud_range = tuple(point_cloud_range)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, idx: int) -> Dict[str, Any]:
        fr = self.frames[idx]
        points, boxes = filter_range(fr.points, fr.boxes, self.point_cloud_range)
        item = _pillar_item(points, self.grid, None)
        item.update(gt_boxes=boxes.boxes.astype(np.float32), gt_ignore=boxes.ignore.astype(bool),
                    frame_id=fr.frame_id, points=points)
        return item


def collate_items(items: List[Dict[str, Any]]) -> Dict[str, Any]:
    """Samples -> ``{"features", "mask", "means", "coords" ((P, 3) batch_idx, iy, ix), "batch_size"}`` (the
    arguments of ``TANetPed.forward``, as tensors) plus the lists ``gt_boxes``, ``gt_ignore``, ``frame_ids``
    (and ``points`` for validation samples). A sample without any pillar gets one fully padded pillar (no real
    point: it changes nothing in the network) so every batch has at least one."""
    if not items:
        raise ValueError("collate: empty batch")
    samples = []
    for it in items:
        f, m, mu, c = it["features"], it["mask"], it["means"], it["coords"]
        if len(f) == 0:
            f = np.zeros((1, *f.shape[1:]), np.float32)
            m = np.zeros((1, m.shape[1]), bool)
            mu, c = np.zeros((1, 3), np.float32), np.zeros((1, 2), np.int32)
        samples.append((f, m, mu, c))
    pb = collate_samples(samples)
    out: Dict[str, Any] = {"features": pb.features, "mask": pb.mask, "means": pb.means, "coords": pb.coords,
                           "batch_size": pb.batch_size, "gt_boxes": [it["gt_boxes"] for it in items],
                           "gt_ignore": [it["gt_ignore"] for it in items], "frame_ids": [it["frame_id"] for it in items]}
    if "points" in items[0]:
        out["points"] = [it["points"] for it in items]
    if all("coarse_targets" in it for it in items):
        out["coarse_targets"] = [it["coarse_targets"] for it in items]
    return out


# -------------------------------------------------------------------------------------------- visualisation


def bev_image(points: np.ndarray, gt_boxes: np.ndarray, gt_ignore: np.ndarray, pred_boxes: np.ndarray,
              pred_scores: np.ndarray, point_cloud_range: Sequence[float], px_per_m: float = 25.0) -> np.ndarray:
    """Bird's-eye view ``(H, W, 3)`` uint8 RGB of one frame: x (forward) up, y (left) to the left.

    Points grey (brighter = higher), ground truth green, ignore boxes yellow, detections red with their score;
    a short line marks each box's heading. The sensor is the white cross.
    """
    x0, y0, _, x1, y1, _ = (float(v) for v in point_cloud_range)
    H, W = int(round((x1 - x0) * px_per_m)), int(round((y1 - y0) * px_per_m))
    img = np.zeros((H, W, 3), np.uint8)

    def to_px(xy: np.ndarray) -> np.ndarray:
        return np.stack([(y1 - xy[..., 1]) * px_per_m, (x1 - xy[..., 0]) * px_per_m], axis=-1)

    pts = np.asarray(points, dtype=np.float64).reshape(-1, np.shape(points)[-1] if np.size(points) else 4)
    if len(pts):
        uv = to_px(pts[:, :2]).astype(np.int64)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        z = pts[ok, 2]
        shade = np.clip(90 + 60 * (z - z.min()) if len(z) else z, 60, 220).astype(np.uint8)
        img[uv[ok, 1], uv[ok, 0]] = shade[:, None]

    def draw(boxes: np.ndarray, colour: Tuple[int, int, int], labels: Optional[Sequence[str]] = None) -> None:
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
        if not len(boxes):
            return
        corners = to_px(bev_corners(boxes))
        for k, (b, c) in enumerate(zip(boxes, corners)):
            cv2.polylines(img, [np.round(c).astype(np.int32)], True, colour, 1, cv2.LINE_AA)
            head = to_px(np.array([b[0] + 0.5 * b[3] * math.cos(b[6]), b[1] + 0.5 * b[3] * math.sin(b[6])]))
            centre = to_px(b[:2])
            cv2.line(img, tuple(int(v) for v in np.round(centre)), tuple(int(v) for v in np.round(head)), colour, 1)
            if labels is not None:
                cv2.putText(img, labels[k], (int(c[:, 0].max()) + 2, int(c[:, 1].min()) + 8),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.3, colour, 1, cv2.LINE_AA)

    gt_boxes = np.asarray(gt_boxes).reshape(-1, 7)
    ign = np.asarray(gt_ignore, dtype=bool).reshape(-1)
    draw(gt_boxes[~ign], (0, 220, 0))
    draw(gt_boxes[ign], (220, 220, 0))
    draw(pred_boxes, (255, 40, 40), [f"{s:.2f}" for s in np.asarray(pred_scores).reshape(-1)])
    c = to_px(np.zeros(2))
    cv2.drawMarker(img, (int(c[0]), int(c[1])), (255, 255, 255), cv2.MARKER_CROSS, 8, 1)
    return img


# ---------------------------------------------------------------------------------------------------- task


class TANetPedTask(Task):
    """TANet-ped on the LiDAR point cloud (see the module docstring).

    Args:
        cfg: the whole config; ``cfg.detector`` must be a :class:`configs.schema.TANetPedConfig`.
    """

    name = "tanet_ped"

    def __init__(self, cfg: Config) -> None:
        if not isinstance(cfg.detector, TANetPedConfig):
            raise TypeError(f"TANetPedTask needs detector=tanet_ped, got {type(cfg.detector).__name__}")
        self.conf = cfg
        self.det: TANetPedConfig = cfg.detector
        det = self.det
        self.arch = build_arch(det)
        self.grid = build_grid(det)
        if self.grid.nx % self.arch.block_stride or self.grid.ny % self.arch.block_stride:
            raise ValueError(f"detector.point_cloud_range / voxel_size give a {self.grid.ny} x {self.grid.nx} grid, "
                             f"not divisible by the backbone stride {self.arch.block_stride} (detector.arch.layer_strides)")
        self.anchors = build_anchors(det, self.arch)
        self.post: PostProcess3DParams = build_postprocess_params(
            det, pre_nms_top_k=det.pre_nms_top_k, max_detections=det.max_detections, dir_offset=det.dir_offset,
            num_dir_bins=det.num_dir_bins)
        #: Evaluation keeps every candidate down to eval_score_threshold, so AP sees the whole ranking.
        self.post_eval = dataclasses.replace(self.post, score_threshold=det.eval_score_threshold)
        self.assigner = build_assigner(det, self.post)
        self.criterion = build_loss(det)
        self.augment_cfg: AugmentConfig = det.augment.build()

    # ------------------------------------------------------------------------------------------- model

    def build_model(self) -> nn.Module:
        model = build_tanet_from_config(self.det, self.arch)
        log.info("TANet-ped: %s, %.2f M parameters, grid %d x %d, %d anchors", self.arch,
                 sum(p.numel() for p in model.parameters()) / 1e6, self.grid.ny, self.grid.nx, len(self.anchors))
        return model

    # -------------------------------------------------------------------------------------------- data

    def _frames(self, split: str, hard_negative_weight: float, all_ranks: bool = True) -> LidarFrameDataset:
        """The frames of ``split``. ``all_ranks``: every rank calls this (rank 0 builds first, behind a barrier);
        otherwise only the calling rank does (the trainer builds the validation set on rank 0 alone)."""
        def build() -> LidarFrameDataset:
            return build_lidar_frames(self.conf.dataset, split, self.det.point_cloud_range, hard_negative_weight)

        return D.rank0_first(build) if all_ranks else build()

    def gt_database(self, frames: LidarFrameDataset) -> Optional[GTDatabase]:
        """The cached GT database of the training ``frames``, or None when GT sampling is off."""
        aug = self.augment_cfg
        if not self.det.gt_database or aug.gt_sample_prob <= 0 or aug.gt_sample_num <= 0:
            log.info("GT sampling off (detector.gt_database=%s, gt_sample_prob=%g, gt_sample_num=%d)",
                     self.det.gt_database, aug.gt_sample_prob, aug.gt_sample_num)
            return None
        return D.rank0_first(lambda: load_or_build_gt_database(frames, aug.gt_min_points))

    def train_dataset(self) -> Dataset:
        frames = self._frames("train", self.conf.dataset.hard_negative_weight)
        return TANetTrainSet(frames, self.grid, self.det.point_cloud_range, self.augment_cfg, self.gt_database(frames),
                             self.assigner, self.anchors)

    def val_dataset(self) -> Dataset:
        # Trainer._build_data calls this on the main rank only: no collective here.
        return TANetEvalSet(self._frames("val", 1.0, all_ranks=False), self.grid, self.det.point_cloud_range)

    def data_folders(self) -> Dict[str, Optional[Path]]:
        """``kind: sim``: the simulator's train / val split folders; ``kind: robot``: ``<dataset.root>/<split>``;
        KITTI: None (its frames come from several folders)."""
        from configs.schema import DatasetKind

        ds = self.conf.dataset
        if ds.kind == DatasetKind.sim:
            from datasets.sim.generate import split_root

            sim = ds.simulator_config()
            return {split: split_root(sim, split) for split in ("train", "val")}
        if ds.kind == DatasetKind.robot:
            return {split: Path(ds.root) / split for split in ("train", "val")}
        return {"train": None, "val": None}

    def collate(self, batch: List[Dict[str, Any]]) -> Dict[str, Any]:
        return collate_items(batch)

    # ------------------------------------------------------------------------------------------ training

    @staticmethod
    def _forward(model: nn.Module, batch: Dict[str, Any]) -> Dict[str, torch.Tensor]:
        return model(batch["features"], batch["mask"], batch["means"], batch["coords"], batch["batch_size"])

    def _loss_terms(self, preds: Dict[str, torch.Tensor], batch: Dict[str, Any]) -> Dict[str, torch.Tensor]:
        targets = build_targets(self.assigner, self.anchors, preds["box"], batch["gt_boxes"], batch["gt_ignore"],
                                batch.get("coarse_targets"), preds["box_fine"] if IOU_OUTPUT in preds else None)
        return self.criterion(preds, targets)

    def loss(self, model: nn.Module, batch: Dict[str, Any]) -> Tuple[torch.Tensor, Dict[str, Scalar]]:
        out = self._loss_terms(self._forward(model, batch), batch)
        return out["loss"], {k: v.detach() for k, v in out.items() if k != "loss"}

    # ---------------------------------------------------------------------------------------- evaluation

    def evaluate(self, model: nn.Module, loader: Any) -> Dict[str, float]:
        predictions: List[Tuple[np.ndarray, np.ndarray]] = []
        ground_truth: List[Tuple[np.ndarray, np.ndarray]] = []
        loss_sum, n_batches = 0.0, 0
        for batch in loader:
            preds = self._forward(model, batch)
            loss_sum += float(self._loss_terms(preds, batch)["loss"])
            n_batches += 1
            predictions.extend(predict(preds, self.anchors, self.post_eval))
            ground_truth.extend(zip(batch["gt_boxes"], batch["gt_ignore"]))
        metrics = evaluate_detections(predictions, ground_truth, score_threshold=self.det.score_threshold)
        metrics["loss"] = loss_sum / max(n_batches, 1)
        metrics["num_frames"] = float(len(predictions))
        metrics["primary"] = metrics[PRIMARY]
        root = self.conf.trainer.sim_to_real_kitti_root
        if root:
            metrics.update(self.sim_to_real_metrics(model, Path(root)))
        return metrics

    def sim_to_real_metrics(self, model: nn.Module, kitti_root: Path) -> Dict[str, float]:
        """``evaluation.sim_to_real`` with ``model`` on the KITTI object frames of ``kitti_root`` (every copy,
        full sweep and FOV crop, boxes above ``detector.score_threshold``): ``sim2real/<view>/...`` figures."""
        from evaluation.sim_to_real import check_records, scalar_metrics, summarise

        if not (kitti_root / "training").is_dir():
            raise FileNotFoundError(f"trainer.sim_to_real_kitti_root={kitti_root}: no training/ folder (a KITTI "
                                    "object root)")
        was_training = model.training
        model.eval()

        def detect(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
            batch = collate_items([{**dict(zip(("features", "mask", "means", "coords"),
                                               prepare_sample(points, self.grid))),
                                    "gt_boxes": np.zeros((0, 7), np.float32), "gt_ignore": np.zeros(0, bool),
                                    "frame_id": ""}])
            with torch.no_grad():
                return predict(self._forward(model, batch), self.anchors, self.post)[0]

        try:
            records = check_records(detect, kitti_root, float(self.det.score_threshold))
        finally:
            model.train(was_training)
        out = scalar_metrics(summarise(records, float(self.det.score_threshold)))
        log.info("sim-to-real on %s: %s", kitti_root, ", ".join(f"{k.split('/', 1)[1]} {v:.3g}"
                                                               for k, v in out.items()))
        return out

    def images_for_tensorboard(self, model: nn.Module, batch: Dict[str, Any]) -> Dict[str, np.ndarray]:
        """BEV views of the first validation frames, detections at ``detector.score_threshold``."""
        dets = predict(self._forward(model, batch), self.anchors, self.post)
        out = {}
        for i in range(min(_TB_IMAGES, len(dets))):
            boxes, scores = dets[i]
            out[f"bev_{i}"] = bev_image(batch["points"][i], batch["gt_boxes"][i], batch["gt_ignore"][i], boxes,
                                        scores, self.det.point_cloud_range)
        return out
