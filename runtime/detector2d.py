"""The YOLO person detector on the robot: RGB images -> 2D person boxes with onnxruntime (torch-free).

numpy / opencv: :func:`runtime.yolo_post.preprocess_batch` (letterbox to ``S x S``, ``(N, 3, S, S)`` float32
in [0, 1], exactly training's validation path); ONNX graph: network, image batch ``images (N, 3, S, S)``
(dynamic ``N``) -> raw head tensors, stride-ascending; numpy: :func:`runtime.yolo_post.postprocess_with_classes`
(Darknet decoding, score threshold, per-class NMS, inverse letterbox). All parameters come from the model's
metadata (:class:`runtime.onnx_meta.YoloMeta`).
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, List, Sequence, Tuple

import numpy as np

from .onnx_meta import KIND_YOLO, ModelFileError, YoloMeta, open_session
from .yolo_post import YoloParams, postprocess_with_classes, preprocess_batch

__all__ = ["INPUT_NAME", "Detector2D", "dets_to_xyxy"]

log = logging.getLogger(__name__)

#: The graph's only input.
INPUT_NAME = "images"


def dets_to_xyxy(dets: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``(K, 5)`` ``u, v, w, h, confidence`` (top-left corner) -> ``(boxes (K, 4) x1, y1, x2, y2, scores (K,))``."""
    d = np.asarray(dets, dtype=np.float64).reshape(-1, 5)
    boxes = np.column_stack([d[:, 0], d[:, 1], d[:, 0] + d[:, 2], d[:, 1] + d[:, 3]]).reshape(-1, 4)
    return boxes, d[:, 4].copy()


class Detector2D:
    """YOLOv4 / YOLOv4-tiny person detector from an exported ONNX file.

    ``detector(images)`` -> per image ``(boxes (K, 4) float64 x1, y1, x2, y2, scores (K,) float64)``: pixels of
    the original image (clipped to it), by descending score, scores above :attr:`params` ``.conf_threshold``.
    """

    def __init__(self, session: Any, meta: YoloMeta, path: str = "<model>") -> None:
        self.session, self.meta, self.path = session, meta, str(path)
        self.params: YoloParams = meta.params
        if tuple(meta.input_names) != (INPUT_NAME,):
            raise ModelFileError(f"{path}: graph inputs {meta.input_names}, expected ({INPUT_NAME!r},)")

    @classmethod
    def from_onnx(cls, path: str | Path, intra_op_threads: int = 0, inter_op_threads: int = 0,
                  providers: Sequence[str] | None = None, allow_spinning: bool = True) -> "Detector2D":
        """Load ``path`` (written by ``export.py``); every parameter comes from its metadata.

        Raises:
            ModelFileError: missing / corrupt file, metadata missing or not a YOLO person model (names the file).
        """
        session, meta = open_session(path, KIND_YOLO, intra_op_threads, inter_op_threads, providers,
                                     allow_spinning)
        assert isinstance(meta, YoloMeta)
        return cls(session, meta, str(path))

    @property
    def class_names(self) -> Tuple[str, ...]:
        return self.meta.class_names

    @property
    def input_size(self) -> int:
        """Network input side ``S`` (pixels)."""
        return self.params.input_size

    def raw(self, batch: np.ndarray) -> List[np.ndarray]:
        """Raw head outputs (stride-ascending) of a preprocessed ``(N, 3, S, S)`` float32 batch."""
        return self.session.run(list(self.meta.output_names), {INPUT_NAME: np.ascontiguousarray(batch, np.float32)})

    def __call__(self, images: Sequence[np.ndarray]) -> List[Tuple[np.ndarray, np.ndarray]]:
        """Detect people in ``images`` (each ``(H, W, 3)`` uint8 **RGB**, sizes may differ) in one session run.

        An empty list gives ``[]``. Raises ``ValueError`` naming the image for a wrong shape, channel count or
        dtype.
        """
        if len(images) == 0:
            return []
        batch, infos = preprocess_batch(images, self.params.input_size, self.params.pad_value)
        outs = self.raw(batch)
        return [dets_to_xyxy(dets) for dets, _ in postprocess_with_classes(outs, infos, self.params)]
