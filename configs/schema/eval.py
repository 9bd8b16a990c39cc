"""``eval``: evaluation of the exported pipeline (``eval.py``) and KITTI tracking mode.
"""
from dataclasses import dataclass, field
from typing import ClassVar, List


from runtime.schema_checks import check_choice, check_range
from runtime.config import MODEL_VARIANTS

__all__ = ["EvalConfig"]


@dataclass
class EvalConfig:
    """``eval.py``: the exported pipeline run frame by frame over ``split``, metrics, ablation, report
    (library code: :mod:`evaluation.run_eval`)."""

    KEY: ClassVar[str] = "eval"

    #: Folder of ``runtime.json``, ``tanet_ped.onnx`` and (optional) ``yolo_person.onnx`` (``export.py``'s output).
    export_dir: str = "${work_dir}/export"
    #: A robot-format sequence folder, or a folder of them, evaluated instead of the dataset's ``split``; empty:
    #: the dataset's split (``kind: sim``: the simulator's split, ``kind: robot``: ``<dataset.root>/<split>``).
    data_dir: str = ""
    #: Names of the sequences to evaluate; empty: all of them.
    sequences: List[str] = field(default_factory=list)
    #: LiDAR frames per sequence (the first ones); 0: all.
    max_frames: int = 0
    #: Camera-based rows (RGB-D, fused, 2D AP) are evaluated on the frames with camera images (the simulator
    #: renders them every k-th sweep); ``k > 0`` also keeps only every k-th frame's images. Frames without
    #: images are LiDAR-only input.
    camera_every: int = 0
    #: On frames without camera input, fuse like the LiDAR-only pipeline (lower bound of
    #: ``runtime.fusion.lidar_range`` taken as 0); false: the runtime's range on every frame.
    camera_gap_lidar_only: bool = True
    #: Score threshold of the detectors themselves during evaluation (lowered so AP3D / COCO AP see the whole
    #: ranking; the pipeline still drops boxes below ``runtime.*_score_threshold``); negative: the exported ones.
    ap_score_floor: float = 0.05
    #: onnxruntime intra-op threads of both detectors; 0: as in ``runtime.json``.
    onnx_threads: int = 0
    #: Model precision evaluated, ``fp32`` / ``int8`` / ``fp16`` for both detectors; empty: ``runtime.onnx.variant_*``
    #: of the export's ``runtime.json``.
    variant: str = ""
    #: Also evaluate the ablation rows (modalities, tracker n_term x mode, fusion rules off) from the cached
    #: detector outputs.
    ablation: bool = True
    #: Write the PNG figures.
    figures: bool = True
    #: Output folder: ``metrics.json``, ``report.md``, ``*.png``.
    out_dir: str = "${work_dir}/eval/${split}"
    #: Tracker presets (``configs/runtime/tracker/<name>.yaml``) added to the ablation as rows "tracker preset
    #: <name>": the fused detections tracked with each, for comparison with the export's own tracker.
    tracker_presets: List[str] = field(default_factory=lambda: ["thesis", "robot"])
    #: KITTI tracking mode: a folder with ``label_02/`` and ``calib/`` (KITTI tracking's training layout). When
    #: set, ``eval.py`` tracks that benchmark's detections with ``runtime.tracker`` (the composed preset and
    #: overrides) instead of evaluating an export, and writes ``kitti_tracking.json`` to the job's Hydra output
    #: folder; with ``-m`` (multirun) the sweep ends with one table of every setting (docs/tracker.md, "Tuning").
    kitti_tracking_root: str = ""
    #: Detection files (``SSSS.txt``, AB3DMOT's 15 fields) of KITTI tracking mode; empty:
    #: ``<kitti_tracking_root>/detections/pointrcnn_Pedestrian``.
    kitti_tracking_dets: str = ""
    #: Sequences of KITTI tracking mode; empty: every ``label_02`` file.
    kitti_tracking_sequences: List[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        k = self.KEY
        check_range(f"{k}.max_frames", self.max_frames, 0)
        check_range(f"{k}.camera_every", self.camera_every, 0)
        check_range(f"{k}.ap_score_floor", self.ap_score_floor, hi=1.0)
        check_range(f"{k}.onnx_threads", self.onnx_threads, 0)
        if self.variant:
            check_choice(f"{k}.variant", self.variant, MODEL_VARIANTS)
