"""``detector``: TANet-ped, YOLOv4 / YOLOv4-tiny and the toy detector (architecture, anchors, loss, augmentation).
"""
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Dict, List, Optional

from .common import MISSING, YOLO_VARIANTS
from runtime.schema_checks import check_choice, check_len, check_range, fail

__all__ = ["DetectorConfig", "AnchorConfig", "TANetArchConfig", "TANetLossConfig", "TANetAugmentConfig", "TANetPedConfig", "YoloAugmentConfig", "YoloLossConfig", "YoloPersonConfig", "ToyConfig"]


@dataclass
class DetectorConfig:
    """Base of every detector schema; ``name`` is the option name (``detector=<name>``)."""

    KEY: ClassVar[str] = "detector"

    name: str = MISSING


@dataclass
class AnchorConfig:
    """The single pedestrian anchor of TANet-ped (box size in metres, yaw in radians)."""

    KEY: ClassVar[str] = "detector.anchor"

    l: float = 0.8
    w: float = 0.6
    h: float = 1.73
    rotations: List[float] = field(default_factory=lambda: [0.0, 1.5707963])

    def __post_init__(self) -> None:
        for k in ("l", "w", "h"):
            check_range(f"{self.KEY}.{k}", getattr(self, k), 0.0, lo_open=True)
        if not self.rotations:
            fail(f"{self.KEY}.rotations", list(self.rotations), "needs at least one rotation")


@dataclass
class TANetArchConfig:
    """Overrides of the network shape, :class:`models.tanet.arch.TANetArch` (the home of the defaults: the TANet
    paper's pillar widths). ``None`` keeps the paper value; only the fields set are replaced
    (``dataclasses.replace``). ``num_dir_bins`` is ``detector.num_dir_bins``; the decorated input width is fixed
    by ``runtime.voxelize.decorate``."""

    KEY: ClassVar[str] = "detector.arch"

    ta_boost_channels: Optional[int] = None
    ta_reduction: Optional[int] = None
    pillar_channels: Optional[int] = None
    layer_nums: Optional[List[int]] = None
    layer_strides: Optional[List[int]] = None
    num_filters: Optional[List[int]] = None
    upsample_strides: Optional[List[int]] = None
    upsample_filters: Optional[int] = None
    psa_reduce_channels: Optional[int] = None
    bn_eps: Optional[float] = None
    bn_momentum: Optional[float] = None
    cls_prior: Optional[float] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set (lists as tuples), ready for ``dataclasses.replace(TANetArch(), ...)``."""
        import dataclasses

        return {f.name: tuple(v) if isinstance(v, (list, tuple)) else v
                for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not None}

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("layer_nums", "layer_strides", "num_filters", "upsample_strides"):
            v = getattr(self, n)
            if v is not None:
                check_len(f"{k}.{n}", v, 3)
                for x in v:
                    check_range(f"{k}.{n}", x, 0 if n == "layer_nums" else 1)
        for n in ("ta_boost_channels", "ta_reduction", "pillar_channels", "upsample_filters", "psa_reduce_channels"):
            if getattr(self, n) is not None:
                check_range(f"{k}.{n}", getattr(self, n), 1)
        if self.cls_prior is not None:
            check_range(f"{k}.cls_prior", self.cls_prior, 0.0, 1.0, lo_open=True, hi_open=True)


@dataclass
class TANetLossConfig:
    """Overrides of the loss weights, :class:`models.tanet.loss.TANetLoss` (the home of the defaults: the thesis
    values focal alpha 0.25, gamma 2, smooth-L1 sigma 3, weights cls 1 / box 2 / dir 0.2, fine stage 1).
    ``None`` keeps that default."""

    KEY: ClassVar[str] = "detector.loss"

    focal_alpha: Optional[float] = None
    focal_gamma: Optional[float] = None
    smooth_l1_sigma: Optional[float] = None
    cls_weight: Optional[float] = None
    box_weight: Optional[float] = None
    dir_weight: Optional[float] = None
    fine_weight: Optional[float] = None
    #: Weight of the IoU branch's loss (only with ``detector.iou_score_alpha > 0``; TANetLoss's default 1).
    iou_weight: Optional[float] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set, as ``TANetLoss`` keyword arguments."""
        import dataclasses

        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}

    def __post_init__(self) -> None:
        for n, v in self.overrides().items():
            if n == "focal_alpha":
                check_range(f"{self.KEY}.{n}", v, 0.0, 1.0)
            else:
                check_range(f"{self.KEY}.{n}", v, 0.0, lo_open=n == "smooth_l1_sigma")


@dataclass
class TANetAugmentConfig:
    """Overrides of the training augmentation, :class:`datasets.augment.AugmentConfig` (the home of the
    defaults: the thesis values; see its docstring for each field). ``None`` keeps that default. Ranges are
    ``[lo, hi]``, standard deviations ``[sx, sy, sz]`` (m, rad)."""

    KEY: ClassVar[str] = "detector.augment"

    gt_sample_prob: Optional[float] = None
    gt_sample_num: Optional[int] = None
    gt_sample_fill: Optional[bool] = None
    gt_sample_margin: Optional[float] = None
    gt_sample_random_position: Optional[bool] = None
    gt_sample_radius_range: Optional[List[float]] = None
    gt_sample_max_tries: Optional[int] = None
    gt_min_points: Optional[int] = None
    obj_noise_prob: Optional[float] = None
    obj_noise_translation_std: Optional[List[float]] = None
    obj_noise_rotation_range: Optional[List[float]] = None
    obj_noise_max_tries: Optional[int] = None
    obj_noise_margin: Optional[float] = None
    flip_prob: Optional[float] = None
    rotation_prob: Optional[float] = None
    rotation_range: Optional[List[float]] = None
    scaling_prob: Optional[float] = None
    scaling_range: Optional[List[float]] = None
    translation_prob: Optional[float] = None
    translation_std: Optional[List[float]] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set, for ``datasets.augment.AugmentConfig.from_dict``."""
        import dataclasses

        return {f.name: list(v) if isinstance(v, (list, tuple)) else v
                for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not None}

    def build(self) -> Any:
        """The :class:`datasets.augment.AugmentConfig` (its defaults, these overrides applied); a bad value raises
        ``ValueError`` naming ``detector.augment.<field>``."""
        from datasets.augment import AugmentConfig

        try:
            return AugmentConfig.from_dict(self.overrides())
        except ValueError as e:
            msg = str(e)
            raise ValueError(f"detector.{msg}" if msg.startswith("augment.") else f"{self.KEY}: {msg}") from None

    def __post_init__(self) -> None:
        self.build()


@dataclass
class TANetPedConfig(DetectorConfig):
    """TANet (pillar-based) pedestrian detector on the Ouster OS1-64 point cloud.

    The LiDAR sits ``lidar_height`` above the floor, so the floor is at ``z = -lidar_height`` in the LiDAR
    frame; the z slab of ``point_cloud_range`` (3.0 m, one pillar layer) spans from just below the floor to
    above head height. The anchor z centre is derived (:attr:`anchor_z_centre`), never configured.
    """

    name: str = "tanet_ped"
    #: Sensor height above the floor (m).
    lidar_height: float = 0.5
    #: Pillar size (x, y, z) in metres.
    voxel_size: List[float] = field(default_factory=lambda: [0.2, 0.2, 3.0])
    #: (x_min, y_min, z_min, x_max, y_max, z_max) in metres, LiDAR frame.
    point_cloud_range: List[float] = field(default_factory=lambda: [-10.0, -10.0, -0.6, 10.0, 10.0, 2.4])
    max_points_per_pillar: int = 100
    #: Which ``max_points_per_pillar`` points a fuller pillar keeps: ``first`` (PointPillars' rule, the first ones
    #: in input order: in a ring-major sweep such as KITTI's or the simulator's, only the top beams of a dense
    #: near-range pillar) or ``even`` (spread over the input order, so every beam is kept). ``even`` did not
    #: train better in the one run measured (docs/training.md), so it is not the default.
    point_sampling: str = "first"
    max_pillars: int = 12000
    anchor: AnchorConfig = field(default_factory=AnchorConfig)
    #: Anchor/ground-truth BEV IoU at or above which an anchor is positive.
    matched_threshold: float = 0.5
    #: ... and below which it is negative (in between: ignored).
    unmatched_threshold: float = 0.35
    #: Detections below this score are dropped before NMS (train-side post-processing and evaluation).
    score_threshold: float = 0.5
    #: BEV IoU of the rotated NMS.
    nms_iou: float = 0.3
    #: Box voting after the NMS (``runtime.nms.vote_boxes``; 0: off): a kept box's centre and size become the
    #: score-weighted mean of the candidates with BEV IoU >= this with it. Chosen with ``nms_iou`` on the
    #: simulator val split (docs/training.md, "Duplicates and box voting").
    vote_iou: float = 0.3
    #: IoU-aware scoring (0: off, the thesis's model). Above 0 the fine head gets an IoU branch, trained on the 3D
    #: IoU of each positive's box with its pedestrian, and a detection's score becomes
    #: ``cls ** (1 - a) * iou ** a`` (``runtime.postprocess3d.anchor_scores``), so boxes that fit rank first
    #: (AP3D@0.5). In [0, 1); changes the network (a checkpoint trained without it cannot use it). Travels in the
    #: ONNX metadata.
    iou_score_alpha: float = 0.0
    #: Score threshold of the detections that enter the AP computation (low, so the whole precision/recall
    #: curve is seen); precision and recall are reported at ``score_threshold``.
    eval_score_threshold: float = 0.05
    #: At most this many best-scored candidates enter the NMS ...
    pre_nms_top_k: int = 1000
    #: ... and at most this many boxes per frame come out of it.
    max_detections: int = 100
    #: Start of direction bin 0 (rad), shared by the training targets and the decoding.
    dir_offset: float = 0.7853981633974483
    #: Direction-classifier bins (2: heading and heading + pi); also the width of the direction heads.
    num_dir_bins: int = 2
    #: Network widths (None: the paper's, models/tanet/arch.py).
    arch: TANetArchConfig = field(default_factory=TANetArchConfig)
    #: Loss weights (None: TANetLoss's defaults, models/tanet/loss.py).
    loss: TANetLossConfig = field(default_factory=TANetLossConfig)
    #: Training augmentation (None: AugmentConfig's defaults, datasets/augment.py).
    augment: TANetAugmentConfig = field(default_factory=TANetAugmentConfig)
    #: Paste pedestrians from a ground-truth database built once from the training split (GT sampling);
    #: false skips the database and that augmentation step.
    gt_database: bool = True

    @property
    def floor_z(self) -> float:
        """z of the floor in the LiDAR frame (m)."""
        return -self.lidar_height

    @property
    def anchor_z_centre(self) -> float:
        """z of the anchor box centre (m): a person standing on the floor."""
        return self.floor_z + self.anchor.h / 2.0

    @property
    def grid_size(self) -> List[int]:
        """Number of pillars along x, y, z (an exact division, checked)."""
        return [int(round((self.point_cloud_range[i + 3] - self.point_cloud_range[i]) / self.voxel_size[i]))
                for i in range(3)]

    def __post_init__(self) -> None:
        k = self.KEY
        check_range(f"{k}.lidar_height", self.lidar_height, 0.0, lo_open=True)
        check_len(f"{k}.voxel_size", self.voxel_size, 3)
        check_len(f"{k}.point_cloud_range", self.point_cloud_range, 6)
        for v in self.voxel_size:
            check_range(f"{k}.voxel_size", v, 0.0, lo_open=True)
        pcr = self.point_cloud_range
        for i, axis in enumerate("xyz"):
            extent = pcr[i + 3] - pcr[i]
            if extent <= 0:
                fail(f"{k}.point_cloud_range", list(pcr), f"{axis}_max must exceed {axis}_min")
            n = extent / self.voxel_size[i]
            if abs(n - round(n)) > 1e-6:
                fail(f"{k}.voxel_size", list(self.voxel_size),
                      f"the {axis} extent {extent:g} m of point_cloud_range is not a multiple of "
                      f"{self.voxel_size[i]:g}")
        if not pcr[2] <= self.floor_z < pcr[5]:
            fail(f"{k}.point_cloud_range", list(pcr),
                  f"the z slab must contain the floor at z={self.floor_z:g} (lidar_height={self.lidar_height:g})")
        if self.anchor_z_centre + self.anchor.h / 2.0 > pcr[5]:
            fail(f"{k}.point_cloud_range", list(pcr),
                  f"z_max is below the anchor top ({self.floor_z + self.anchor.h:g})")
        check_range(f"{k}.max_points_per_pillar", self.max_points_per_pillar, 1)
        check_choice(f"{k}.point_sampling", self.point_sampling, ("first", "even"))
        check_range(f"{k}.max_pillars", self.max_pillars, 1)
        for t in ("matched_threshold", "unmatched_threshold", "score_threshold", "nms_iou", "eval_score_threshold",
                  "vote_iou"):
            check_range(f"{k}.{t}", getattr(self, t), 0.0, 1.0)
        check_range(f"{k}.iou_score_alpha", self.iou_score_alpha, 0.0, 1.0, hi_open=True)
        check_range(f"{k}.pre_nms_top_k", self.pre_nms_top_k, 1)
        check_range(f"{k}.max_detections", self.max_detections, 1)
        check_range(f"{k}.num_dir_bins", self.num_dir_bins, 1)
        if not math.isfinite(self.dir_offset):
            fail(f"{k}.dir_offset", self.dir_offset, "must be finite")
        if self.unmatched_threshold > self.matched_threshold:
            fail(f"{k}.unmatched_threshold", self.unmatched_threshold,
                  f"must not exceed matched_threshold ({self.matched_threshold})")


@dataclass
class YoloAugmentConfig:
    """Training augmentation of the YOLO person detector (:mod:`datasets.yolo_augment`); validation images are
    only letterboxed. Pixel sizes are network-input pixels."""

    KEY: ClassVar[str] = "detector.augment"

    #: Probability that a training sample is a 4-image mosaic (else one letterboxed image).
    mosaic_prob: float = 0.5
    #: Each mosaic tile is scaled by its letterbox scale times a factor drawn uniformly from this range.
    mosaic_scale: List[float] = field(default_factory=lambda: [0.6, 1.2])
    #: Probability of a horizontal flip.
    flip_prob: float = 0.5
    #: HSV jitter gains (YOLOv5's): hue +- hsv_h of the circle, saturation and value scaled by 1 +- hsv_s / hsv_v.
    hsv_h: float = 0.015
    hsv_s: float = 0.7
    hsv_v: float = 0.4
    #: A box narrower or lower than this after augmentation (px) stops being a positive ...
    min_box_px: float = 2.0
    #: ... as does one keeping less than this fraction of its area after a mosaic crop; both become ignore regions.
    min_visible_frac: float = 0.25

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("mosaic_prob", "flip_prob", "min_visible_frac"):
            check_range(f"{k}.{n}", getattr(self, n), 0.0, 1.0)
        check_len(f"{k}.mosaic_scale", self.mosaic_scale, 2)
        if not 0.0 < self.mosaic_scale[0] <= self.mosaic_scale[1]:
            fail(f"{k}.mosaic_scale", list(self.mosaic_scale), "expected 0 < low <= high")
        check_range(f"{k}.hsv_h", self.hsv_h, 0.0, 0.5)
        check_range(f"{k}.hsv_s", self.hsv_s, 0.0, 1.0)
        check_range(f"{k}.hsv_v", self.hsv_v, 0.0, 1.0)
        check_range(f"{k}.min_box_px", self.min_box_px, 0.0)


@dataclass
class YoloLossConfig:
    """YOLOv4 training loss (:mod:`models.yolo.loss`): CIoU box + BCE objectness + BCE class."""

    KEY: ClassVar[str] = "detector.loss"

    #: A ground truth is assigned to its best anchor and to every anchor whose shape IoU exceeds this
    #: (yolov4.cfg ``iou_thresh``).
    iou_t: float = 0.213
    #: No objectness loss for a non-assigned prediction whose box IoU with a ground truth exceeds this
    #: (Darknet ``ignore_thresh``).
    ignore_thresh: float = 0.7
    #: Weights of the three terms (YOLOv5's box / obj / cls gains; each term is a mean, see models/yolo/loss.py).
    box_weight: float = 0.05
    obj_weight: float = 1.0
    cls_weight: float = 0.5
    #: Also assign a ground truth to the two neighbouring cells nearest its centre (one left or right, one above
    #: or below; YOLOv5 / Scaled-YOLOv4): three times the positives. Their centres lie up to 1.5 cells away, so
    #: every head needs ``detector.scale_x_y >= 2``.
    neighbour_cells: bool = False

    def __post_init__(self) -> None:
        k = self.KEY
        check_range(f"{k}.iou_t", self.iou_t, 0.0, 1.0)
        check_range(f"{k}.ignore_thresh", self.ignore_thresh, 0.0, 1.0)
        for n in ("box_weight", "obj_weight", "cls_weight"):
            check_range(f"{k}.{n}", getattr(self, n), 0.0)


@dataclass
class YoloPersonConfig(DetectorConfig):
    """YOLOv4 / YOLOv4-tiny restricted to the COCO ``person`` class, on the RGB images.

    Training data are COCO jsons (``train_json`` / ``val_json``; empty: the simulator's COCO export of its
    ``train`` / ``val`` split, ``<dataset.root>/<sim config hash>/<split>/coco.json``, generated when missing;
    needs ``dataset.kind: sim``).
    """

    name: str = "yolo_person"
    variant: str = "yolov4"
    #: Square network input (pixels), a multiple of 32.
    input_size: int = 416
    class_names: List[str] = field(default_factory=lambda: ["person"])
    #: Anchors ``w0, h0, w1, h1, ...`` in network-input pixels, flat as in a Darknet cfg, as many as the variant
    #: has (yolov4: 9, yolov4-tiny: 6 pairs, in its cfg order); empty: the cfg's COCO anchors. Person-shaped ones:
    #: ``python -m datasets.yolo_anchors``.
    anchors: List[float] = field(default_factory=list)
    #: Darknet's ``scale_x_y`` per head (``cx = (sigmoid(tx) k - (k - 1) / 2 + col) stride``), stride-ascending;
    #: empty: the cfg's (1.05 for yolov4-tiny). 2 lets a cell predict centres up to 1.5 cells away
    #: (``loss.neighbour_cells``). Travels in the ONNX metadata.
    scale_x_y: List[float] = field(default_factory=list)
    #: Objectness x class score below which a box is dropped (Darknet's default detection threshold).
    conf_threshold: float = 0.25
    #: IoU of the per-class NMS (Darknet's default).
    nms_iou: float = 0.45
    #: Score threshold of the evaluation's detections (low, as Darknet's ``map``: AP needs the whole ranking);
    #: ``conf_threshold`` stays the deployment / TensorBoard threshold.
    eval_conf_threshold: float = 0.001
    #: Darknet ``.weights`` of the 80-class COCO model of ``variant`` to start from (sliced to ``person``);
    #: empty: random initialisation.
    init_weights: str = ""
    #: The backbone receives no gradient during the first this many training steps (useful with init_weights).
    freeze_backbone_steps: int = 0
    #: COCO json of the training / validation images; empty: the simulator's ``train`` / ``val`` export.
    train_json: str = ""
    val_json: str = ""
    #: Folder the jsons' ``file_name`` s are relative to; empty: the json's folder.
    train_images: str = ""
    val_images: str = ""
    #: Keep up to this many GiB of decoded training images in memory, per DataLoader process (YOLOv5's
    #: ``--cache ram``); 0: decode every image each time it is drawn. Not part of the run hash (same results).
    cache_images_gb: float = 0.0
    augment: YoloAugmentConfig = field(default_factory=YoloAugmentConfig)
    loss: YoloLossConfig = field(default_factory=YoloLossConfig)

    @property
    def num_classes(self) -> int:
        """Number of classes = ``len(class_names)`` (derived, so the two can never disagree)."""
        return len(self.class_names)

    def __post_init__(self) -> None:
        k = self.KEY
        check_choice(f"{k}.variant", self.variant, YOLO_VARIANTS)
        if self.input_size <= 0 or self.input_size % 32:
            fail(f"{k}.input_size", self.input_size, "must be a positive multiple of 32")
        if not self.class_names:
            fail(f"{k}.class_names", list(self.class_names), "needs at least one class")
        check_range(f"{k}.conf_threshold", self.conf_threshold, 0.0, 1.0)
        check_range(f"{k}.nms_iou", self.nms_iou, 0.0, 1.0)
        check_range(f"{k}.eval_conf_threshold", self.eval_conf_threshold, 0.0, 1.0)
        check_range(f"{k}.freeze_backbone_steps", self.freeze_backbone_steps, 0)
        check_range(f"{k}.cache_images_gb", self.cache_images_gb, 0.0)
        if self.anchors:
            from runtime.yolo_post import YoloParams  # the variants' anchor lists live in the runtime

            check_len(f"{k}.anchors", self.anchors, 2 * len(YoloParams.for_variant(self.variant).anchors))
            if not all(math.isfinite(v) and v > 0 for v in self.anchors):
                fail(f"{k}.anchors", list(self.anchors), "anchor sizes must be positive")
        if self.scale_x_y or self.loss.neighbour_cells:
            from runtime.yolo_post import YoloParams

            cfg_scales = list(YoloParams.for_variant(self.variant).scale_x_y)
            if self.scale_x_y:
                check_len(f"{k}.scale_x_y", self.scale_x_y, len(cfg_scales))
                if not all(math.isfinite(v) and v >= 1.0 for v in self.scale_x_y):
                    fail(f"{k}.scale_x_y", list(self.scale_x_y), "each must be >= 1")
            scales = list(self.scale_x_y) or cfg_scales
            if self.loss.neighbour_cells and min(scales) < 2.0:
                fail(f"{k}.loss.neighbour_cells", True,
                     f"needs {k}.scale_x_y >= 2 on every head (neighbour cells predict centres up to 1.5 cells "
                     f"away), got {scales}")

    def params_overrides(self) -> Dict[str, Any]:
        """Keyword overrides of ``runtime.yolo_post.YoloParams.for_variant`` this config sets (input size, NMS IoU,
        anchors and scale_x_y when given; the score threshold is the caller's: training and deployment use different ones)."""
        out: Dict[str, Any] = {"num_classes": self.num_classes, "input_size": self.input_size, "nms_iou": self.nms_iou}
        if self.anchors:
            a = [float(v) for v in self.anchors]
            out["anchors"] = tuple(zip(a[0::2], a[1::2]))
        if self.scale_x_y:
            out["scale_x_y"] = tuple(float(v) for v in self.scale_x_y)
        return out


@dataclass
class ToyConfig(DetectorConfig):
    """Not a detector: a tiny MLP regression on synthetic data (``training/toy_task.py``) that runs
    ``train.py`` and the trainer end to end in seconds (tests, CI). Registered as ``detector=toy`` by
    ``train.py`` only (:func:`training.toy_task.register_toy_config`), so it is not a YAML option."""

    name: str = "toy"
    in_features: int = 8
    hidden: int = 32
    dropout: float = 0.1
    n_train: int = 256
    n_val: int = 64
    #: Standard deviation of the label noise (fixed per sample) and of the input jitter (drawn per access).
    noise: float = 0.1
    #: Seconds slept in every training step (to make a run slow enough to interrupt in a test).
    step_delay: float = 0.0
    #: Seed of the synthetic data (independent of the root ``seed``).
    data_seed: int = 0

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("in_features", "hidden", "n_train", "n_val"):
            check_range(f"{k}.{n}", getattr(self, n), 1)
        check_range(f"{k}.dropout", self.dropout, 0.0, 1.0, hi_open=True)
        check_range(f"{k}.noise", self.noise, 0.0)
        check_range(f"{k}.step_delay", self.step_delay, 0.0)
