"""TANet-ped on the robot: point cloud -> 3D pedestrian boxes with onnxruntime (torch-free).

The split (what ``export.py`` puts in the graph and what stays in numpy):

1. numpy (this module): :func:`runtime.points.clean_points` (NaN/inf and all-zero returns dropped), the crop to
   ``point_cloud_range`` (half-open, as training's ``datasets.augment.filter_range``), deterministic
   :func:`runtime.voxelize.voxelize`, :func:`runtime.voxelize.decorate`, :func:`runtime.voxelize.pillar_means`:
   exactly the validation path of training (``training.tanet_task.TANetEvalSet``); :func:`pillar_inputs` is that
   path as written, :class:`runtime.voxelize.PillarBuffers` the detector's fast equivalent (reused buffers,
   bit-identical outputs).
2. ONNX graph: pillar encoder (stacked triple attention), scatter, backbone, PSA and both heads; inputs
   ``features (P, T, 10) float32, mask (P, T) bool, means (P, 3) float32, coords (P, 3) int64 (0, iy, ix)``
   with a dynamic pillar count ``P``; outputs :data:`OUTPUT_NAMES` for a batch of one.
3. numpy: coarse residuals decoded against the anchors, fine residuals + scores + direction bins through
   :func:`runtime.postprocess3d.postprocess_3d` (threshold, top-k, rotated BEV NMS), as
   ``models.tanet.detector.predict``.

All parameters come from the model's metadata (:class:`runtime.onnx_meta.TANetMeta`).
"""
from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .anchors import make_anchors
from .box_coding import decode_boxes
from .boxes import BOX_DIM
from .onnx_meta import KIND_TANET, ModelFileError, TANetMeta, open_session
from .points import clean_points
from .postprocess3d import PostProcess3DParams, postprocess_candidates
from .voxelize import PillarBuffers, PillarGrid, decorate, pillar_means, voxelize

__all__ = ["OUTPUT_NAMES", "IOU_OUTPUT", "OPTIONAL_OUTPUT_NAMES", "INPUT_NAMES", "Detector3D", "pillar_inputs",
           "crop_to_range", "decode_tanet_outputs"]

log = logging.getLogger(__name__)

#: Graph inputs and outputs of the exported TANet-ped (``models.tanet.detector`` uses these names).
INPUT_NAMES = ("features", "mask", "means", "coords")
OUTPUT_NAMES = ("cls", "box", "dir", "cls_fine", "box_fine", "dir_fine")
#: The IoU branch's logits ``(1, A)`` (``detector.iou_score_alpha > 0``; the scores are rectified with them,
#: ``runtime.postprocess3d.anchor_scores``): an output a graph has only with that option ...
IOU_OUTPUT = "iou_fine"
#: ... and all such optional outputs, after :data:`OUTPUT_NAMES` in this order.
OPTIONAL_OUTPUT_NAMES = (IOU_OUTPUT,)


def crop_to_range(points: np.ndarray, point_cloud_range: Sequence[float]) -> np.ndarray:
    """Rows of ``points`` ``(N, C)`` with ``min <= xyz < max`` on every axis (training's ``filter_range``)."""
    pcr = np.asarray(point_cloud_range, dtype=np.float64).reshape(6)
    xyz = points[:, :3]
    return points[np.all((xyz >= pcr[:3]) & (xyz < pcr[3:]), axis=1)]


def pillar_inputs(points: np.ndarray, grid: PillarGrid, source: str = "<points>") -> dict[str, np.ndarray] | None:
    """The graph inputs of one cloud, or ``None`` when no point lands in a pillar.

    Args:
        points: ``(N, >=4)`` x, y, z, intensity, LiDAR frame, metres (extra columns ignored).
        grid: the model's pillar grid.
        source: names the cloud in errors and debug logs.
    Returns:
        ``{"features" (P, T, 10) float32, "mask" (P, T) bool, "means" (P, 3) float32, "coords" (P, 3) int64}``.
    Raises:
        ValueError: ``points`` is not an ``(N, >=4)`` array.
    """
    pts = np.asarray(points)
    if pts.size == 0:
        return None
    if pts.ndim != 2 or pts.shape[1] < 4:
        raise ValueError(f"{source}: expected an (N, 4) x, y, z, intensity point array, got shape {pts.shape}")
    pts, _ = clean_points(pts[:, :4], source=source)
    pts = crop_to_range(pts, grid.point_cloud_range)
    pillars = voxelize(pts, grid, rng=None)
    if len(pillars) == 0:
        return None
    features, mask = decorate(pillars, grid)
    coords = np.zeros((len(pillars), 3), dtype=np.int64)
    coords[:, 1:] = pillars.coords
    return {"features": features, "mask": mask, "means": pillar_means(pillars), "coords": coords}


def decode_tanet_outputs(outputs: Mapping[str, np.ndarray], anchors: np.ndarray,
                         params: PostProcess3DParams) -> tuple[np.ndarray, np.ndarray]:
    """Detections of a batch-of-one output (``models.tanet.detector.predict`` in numpy).

    Args:
        outputs: at least ``box (1, A, 7)``, ``cls_fine (1, A)``, ``box_fine (1, A, 7)``, ``dir_fine (1, A, bins)``,
            and ``iou_fine (1, A)`` when ``params.iou_alpha > 0``.
        anchors: ``(A, 7)`` float32.
    Returns:
        ``boxes (K, 7) float32`` (LiDAR frame, centre z, yaw in [-pi, pi)) and ``scores (K,) float32``.
    """
    box = np.asarray(outputs["box"][0], dtype=np.float32).reshape(-1, BOX_DIM)
    anchors = np.asarray(anchors, dtype=np.float32).reshape(-1, BOX_DIM)
    logits = np.asarray(outputs["cls_fine"][0], dtype=np.float32).reshape(-1)
    fine = np.asarray(outputs["box_fine"][0], dtype=np.float32).reshape(-1, BOX_DIM)
    dirs = np.asarray(outputs["dir_fine"][0], dtype=np.float32).reshape(-1, params.num_dir_bins)
    if not (len(box) == len(anchors) == len(logits) == len(fine) == len(dirs)):
        raise ValueError(f"decode_tanet_outputs: {len(anchors)} anchors but outputs of {len(box)}, {len(logits)}, "
                         f"{len(fine)}, {len(dirs)} anchors")

    def coarse(idx: np.ndarray) -> np.ndarray:  # the coarse boxes are the fine stage's anchors: decode only these
        with np.errstate(over="ignore", invalid="ignore"):
            return decode_boxes(box[idx], anchors[idx])

    iou = outputs.get(IOU_OUTPUT)
    return postprocess_candidates(logits, fine, dirs, coarse, params, None if iou is None else np.asarray(iou[0]))


class Detector3D:
    """TANet-ped from an exported ONNX file.

    ``detector(points)`` -> ``(boxes (M, 7) float64 (x, y, z, l, w, h, yaw), scores (M,) float64)``: boxes in
    the LiDAR frame (x forward, y left, z up, metres; z at the box centre; yaw rad about +z from +x, in
    [-pi, pi)), by descending score, scores at or above :attr:`params` ``.score_threshold``.
    """

    def __init__(self, session: Any, meta: TANetMeta, path: str = "<model>") -> None:
        self.session, self.meta, self.path = session, meta, str(path)
        self.grid: PillarGrid = meta.grid
        self._buffers = PillarBuffers(meta.grid)  # reused input buffers; the lock makes calls one at a time
        #: Non-empty pillars of the last cloud beyond the model's ``max_pillars`` (dropped; the pipeline warns).
        self.last_pillars_dropped = 0
        self._lock = threading.Lock()
        self.params: PostProcess3DParams = meta.postprocess
        self.anchors = make_anchors(meta.grid, meta.anchor_spec, stride=meta.anchor_stride).reshape(-1, BOX_DIM)
        if tuple(meta.input_names) != INPUT_NAMES or not set(OUTPUT_NAMES) <= set(meta.output_names):
            raise ModelFileError(f"{path}: graph inputs {meta.input_names} / outputs {meta.output_names}, expected "
                                 f"{INPUT_NAMES} / {OUTPUT_NAMES}")
        #: The graph outputs run for each cloud: the base ones and the optional ones this graph has.
        self.output_names = OUTPUT_NAMES + tuple(n for n in OPTIONAL_OUTPUT_NAMES if n in meta.output_names)
        if self.params.iou_alpha > 0 and IOU_OUTPUT not in self.output_names:
            raise ModelFileError(f"{path}: the metadata sets iou_alpha={self.params.iou_alpha} but the graph has no "
                                 f"iou_fine output")
        shapes = {o.name: o.shape for o in session.get_outputs()}
        n = shapes.get("cls", [None, None])[-1]
        if isinstance(n, int) and n != len(self.anchors):
            raise ModelFileError(f"{path}: the graph has {n} anchors, the metadata's grid and anchors give "
                                 f"{len(self.anchors)}")

    @classmethod
    def from_onnx(cls, path: str | Path, intra_op_threads: int = 0, inter_op_threads: int = 0,
                  providers: Sequence[str] | None = None, allow_spinning: bool = True) -> "Detector3D":
        """Load ``path`` (written by ``export.py``); every parameter comes from its metadata.

        Raises:
            ModelFileError: missing / corrupt file, metadata missing or not a TANet-ped model (names the file).
        """
        session, meta = open_session(path, KIND_TANET, intra_op_threads, inter_op_threads, providers,
                                     allow_spinning)
        assert isinstance(meta, TANetMeta)
        return cls(session, meta, str(path))

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.meta.class_names

    def raw(self, points: np.ndarray) -> dict[str, np.ndarray] | None:
        """The graph's raw outputs (name -> array) for one cloud, or ``None`` when it has no pillar."""
        with self._lock:
            try:
                inputs = self._buffers.build(points)
            except ValueError as exc:
                raise ValueError(f"{self.path}: {exc}") from None
            self.last_pillars_dropped = self._buffers.last_pillars_dropped
            if inputs is None:
                return None
            outs = self.session.run(list(self.output_names), inputs)
        return dict(zip(self.output_names, outs))

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detect pedestrians in one sweep ``(N, 4)`` float32 x, y, z, intensity (LiDAR frame, metres).

        An empty or all-NaN cloud (or one without a point inside the grid) gives ``(0, 7)`` and ``(0,)``.
        """
        raw = self.raw(points)
        if raw is None:
            return np.zeros((0, BOX_DIM), np.float64), np.zeros(0, np.float64)
        boxes, scores = decode_tanet_outputs(raw, self.anchors, self.params)
        return boxes.astype(np.float64), scores.astype(np.float64)
