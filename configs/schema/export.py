"""``export``: ONNX export of both detectors and their reduced-precision variants.
"""
from dataclasses import dataclass, field
from typing import ClassVar, List, Optional


from runtime.schema_checks import check_choice, check_range, fail
from runtime.config import MODEL_VARIANTS

__all__ = ["Int8Config", "ExportConfig"]


@dataclass
class Int8Config:
    """``export.int8``: the static INT8 quantisation of ``export.quantize=int8`` (deploy/quantize.py)."""

    KEY: ClassVar[str] = "export.int8"

    #: Activation range calibrator: ``minmax``, ``entropy`` or ``percentile`` (ONNX Runtime's).
    calibration: str = "minmax"
    #: Val LiDAR sweeps (TANet-ped) and val camera images (YOLO) the activations are calibrated on.
    calibration_frames: int = 64
    #: Operator types quantised; the others (attention products, activations, resizes, transposed convs) stay
    #: FP32. Conv only: with ConvTranspose / MatMul / Gemm in INT8 as well the narrow TANet-ped ran slower still.
    op_types: List[str] = field(default_factory=lambda: ["Conv"])
    #: Per-output-channel weight scales (else one per tensor).
    per_channel: bool = True
    #: TANet-ped nodes kept FP32 (node-name prefixes): the pillar feature net, whose inputs mix +-10 m coordinates
    #: with centimetre offsets in one tensor (one INT8 scale cannot hold both).
    tanet_fp32_nodes: List[str] = field(default_factory=lambda: ["/model/pillar_net/"])
    #: YOLO nodes kept FP32 (node-name prefixes).
    yolo_fp32_nodes: List[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_choice(f"{self.KEY}.calibration", self.calibration, ("minmax", "entropy", "percentile"))
        check_range(f"{self.KEY}.calibration_frames", self.calibration_frames, 1)
        if not self.op_types:
            fail(f"{self.KEY}.op_types", list(self.op_types), "needs at least one operator type")


@dataclass
class ExportConfig:
    """``export.py``: checkpoints -> ONNX models + ``runtime.json`` + a parity report (see deploy/)."""

    KEY: ClassVar[str] = "export"

    #: TANet-ped checkpoint to export; empty: the newest ``${work_dir}/train/tanet_ped/*/last.pt``.
    tanet_ckpt: str = ""
    #: YOLO person checkpoint; empty: the newest ``last.pt`` under ``${work_dir}/train/yolo_person*/``.
    yolo_ckpt: str = ""
    #: TANet-ped post-processing written into the ONNX metadata instead of the checkpoint's
    #: ``detector.nms_iou`` / ``detector.vote_iou`` (``null``: the checkpoint's; a checkpoint from before box
    #: voting existed has no ``vote_iou`` and gets the schema default). Choose them on val with
    #: ``python -m evaluation.postprocess_sweep`` (no retraining needed).
    nms_iou: Optional[float] = None
    vote_iou: Optional[float] = None
    #: Folder of ``tanet_ped.onnx``, ``yolo_person.onnx``, ``runtime.json`` and ``export_report.json``.
    out_dir: str = "${work_dir}/export"
    #: ONNX opset of the exported graphs (pinned: the runtime is tested against it).
    opset: int = 18
    #: The export fails when ONNX Runtime and PyTorch differ by more than this (raw outputs, decoded scores and
    #: boxes; absolute below magnitude 1, else relative to the value, a box's largest coordinate, a raw output's
    #: largest value: deploy/parity.py).
    parity_tolerance: float = 1.0e-3
    #: LiDAR sweeps / camera frames of the parity check, simulated in memory from the first sequence of the
    #: simulator's ``val`` split (the checkpoint's ``dataset.sim`` overrides applied); 0 skips the check.
    parity_samples: int = 3
    #: Reduced-precision variants written beside the FP32 files: ``none``, ``int8``, ``fp16`` or ``int8+fp16``
    #: (``tanet_ped.int8.onnx`` ...; ``quantize_report.json`` compares their accuracy and speed with FP32).
    quantize: str = "none"
    #: Val frames of that report (LiDAR sweeps and camera images, evenly spread); 0: the whole val split.
    accuracy_frames: int = 0
    int8: Int8Config = field(default_factory=Int8Config)

    def __post_init__(self) -> None:
        k = self.KEY
        parts = [p.strip() for p in str(self.quantize).lower().replace(",", "+").split("+")]
        if parts != ["none"] and not all(p in MODEL_VARIANTS[1:] for p in parts):
            fail(f"{k}.quantize", self.quantize, f"expected none, or a '+' list of {list(MODEL_VARIANTS[1:])}")
        check_range(f"{k}.accuracy_frames", self.accuracy_frames, 0)
        for n in ("nms_iou", "vote_iou"):
            if getattr(self, n) is not None:
                check_range(f"{k}.{n}", getattr(self, n), 0.0, 1.0)
        check_range(f"{k}.opset", self.opset, 18, 18)
        check_range(f"{k}.parity_tolerance", self.parity_tolerance, 0.0, lo_open=True)
        check_range(f"{k}.parity_samples", self.parity_samples, 0)
