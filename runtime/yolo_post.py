"""YOLOv4 / YOLOv4-tiny pre- and post-processing for the robot (numpy + opencv, never torch).

Pipeline for one frame of B camera images (B = 5 on the Jackal):

1. :func:`preprocess_batch`: each ``(H, W, 3)`` uint8 **RGB** image is letterboxed (:func:`letterbox`) to
   ``S x S`` and the batch becomes ``(B, 3, S, S)`` float32 in ``[0, 1]``: the network input.
2. The network (ONNX / :mod:`models.yolo`) returns one raw head tensor per stride, stride-ascending,
   ``(B, A (5 + C), S / s, S / s)``, channel ``a (5 + C) + k`` = anchor ``a``'s ``tx, ty, tw, th, obj, cls_0..``.
3. :func:`decode_heads` applies Darknet's ``[yolo]`` decoding: ``cx = (sigmoid(tx) * k - (k - 1) / 2 + col) * s``
   (``k`` = the head's ``scale_x_y``), ``w = exp(tw) * anchor_w`` (anchors in network-input pixels, cy / h
   alike), score = ``sigmoid(obj) * sigmoid(cls)``.
4. :func:`postprocess`: keep (box, class) pairs with score ``> conf_threshold`` (strict, as Darknet), greedy NMS
   per class (:func:`runtime.nms.nms_2d`, suppress IoU ``> nms_iou``), map back through the inverse letterbox to
   original-image pixels, clip to the image, drop boxes left empty by the clip, keep the ``max_detections``
   best. Each image gives an ``(N, 5)`` array ``(u, v, w, h, confidence)``, ``(u, v)`` the **top-left corner**
   in pixels (thesis eq. 5.1), sorted by descending confidence.

All parameters live in :class:`YoloParams`, which round-trips through ``to_dict`` / ``from_dict`` (and JSON) so
that it can travel in the ONNX model's metadata.

**Padding value.** The letterbox pads with gray 114 (the value used by the common PyTorch YOLO ports). Darknet
itself pads with 0.5 (127.5) when it letterboxes; the difference is immaterial to the detections and the value
is a parameter (``pad_value``).
"""
from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, fields
from typing import Any, Dict, List, Sequence, Tuple

import cv2
import numpy as np
from scipy.special import expit

from .nms import nms_2d

__all__ = [
    "YOLOV4_ANCHORS",
    "YOLOV4_TINY_ANCHORS",
    "YoloParams",
    "LetterboxInfo",
    "letterbox",
    "letterbox_boxes",
    "unletterbox_boxes",
    "preprocess_batch",
    "decode_heads",
    "postprocess",
    "postprocess_with_classes",
]

log = logging.getLogger(__name__)

#: The nine COCO anchors of yolov4.cfg, ``(w, h)`` in network-input pixels.
YOLOV4_ANCHORS: Tuple[Tuple[float, float], ...] = (
    (12, 16), (19, 36), (40, 28), (36, 75), (76, 55), (72, 146), (142, 110), (192, 243), (459, 401),
)
#: The six anchors of yolov4-tiny.cfg, ``(w, h)`` in network-input pixels.
YOLOV4_TINY_ANCHORS: Tuple[Tuple[float, float], ...] = (
    (10, 14), (23, 27), (37, 58), (81, 82), (135, 169), (344, 319),
)

#: Above this the exp of a ``tw`` / ``th`` logit is clamped (e^20 anchors ~ 5e8 px: only garbage gets there).
_MAX_LOG_SCALE = 20.0


# ------------------------------------------------------------------------------------------------ parameters


@dataclass(frozen=True)
class YoloParams:
    """Everything the decoder needs; heads are listed **stride-ascending**, as the network outputs them.

    Attributes:
        variant: ``"yolov4"`` or ``"yolov4-tiny"`` (informative; the numbers below are what is used).
        input_size: square network input ``S`` in pixels, a multiple of the largest stride.
        num_classes: ``C``, the classes per anchor in the head tensors.
        anchors: all anchors, ``(w, h)`` in network-input pixels.
        masks: per head, the indices into ``anchors`` of its anchors (Darknet's ``mask``).
        strides: per head, the stride in pixels.
        scale_x_y: per head, Darknet's ``scale_x_y`` (1 = plain sigmoid).
        conf_threshold: keep a (box, class) when ``objectness * class prob > conf_threshold``.
        nms_iou: NMS suppresses a box whose IoU with a kept box of its class exceeds this.
        max_detections: at most this many detections per image (after NMS, best first).
        pad_value: gray level of the letterbox padding (0..255).
    """

    variant: str = "yolov4"
    input_size: int = 416
    num_classes: int = 1
    anchors: Tuple[Tuple[float, float], ...] = YOLOV4_ANCHORS
    masks: Tuple[Tuple[int, ...], ...] = ((0, 1, 2), (3, 4, 5), (6, 7, 8))
    strides: Tuple[int, ...] = (8, 16, 32)
    scale_x_y: Tuple[float, ...] = (1.2, 1.1, 1.05)
    conf_threshold: float = 0.25
    nms_iou: float = 0.45
    max_detections: int = 100
    pad_value: int = 114

    def __post_init__(self) -> None:
        # Normalise containers (from_dict passes lists) so that equality and hashing are by value.
        set_ = object.__setattr__
        set_(self, "anchors", tuple((float(w), float(h)) for w, h in self.anchors))
        set_(self, "masks", tuple(tuple(int(i) for i in m) for m in self.masks))
        set_(self, "strides", tuple(int(s) for s in self.strides))
        set_(self, "scale_x_y", tuple(float(k) for k in self.scale_x_y))
        n = len(self.strides)
        if n == 0 or len(self.masks) != n or len(self.scale_x_y) != n:
            raise ValueError(
                f"YoloParams: masks ({len(self.masks)}), strides ({n}) and scale_x_y ({len(self.scale_x_y)}) "
                "must list the same, non-zero number of heads"
            )
        if list(self.strides) != sorted(set(self.strides)) or self.strides[0] <= 0:
            raise ValueError(f"YoloParams: strides must be positive and strictly ascending, got {self.strides}")
        for h, mask in enumerate(self.masks):
            if not mask or any(not 0 <= i < len(self.anchors) for i in mask):
                raise ValueError(f"YoloParams: head {h} mask {mask} must index the {len(self.anchors)} anchors")
        if any(w <= 0 or h <= 0 for w, h in self.anchors):
            raise ValueError(f"YoloParams: anchors must be positive, got {self.anchors}")
        if any(k < 1.0 for k in self.scale_x_y):
            raise ValueError(f"YoloParams: scale_x_y must be >= 1, got {self.scale_x_y}")
        if self.input_size <= 0 or self.input_size % self.strides[-1]:
            raise ValueError(
                f"YoloParams: input_size {self.input_size} must be a positive multiple of {self.strides[-1]}"
            )
        if self.num_classes < 1:
            raise ValueError(f"YoloParams: num_classes must be >= 1, got {self.num_classes}")
        for name in ("conf_threshold", "nms_iou"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"YoloParams: {name} must lie in [0, 1], got {getattr(self, name)}")
        if self.max_detections < 1:
            raise ValueError(f"YoloParams: max_detections must be >= 1, got {self.max_detections}")
        if not 0 <= self.pad_value <= 255:
            raise ValueError(f"YoloParams: pad_value must lie in [0, 255], got {self.pad_value}")

    # presets ------------------------------------------------------------------------------------------

    @classmethod
    def yolov4(cls, **overrides: Any) -> "YoloParams":
        """yolov4.cfg: 9 anchors, masks 0-2 / 3-5 / 6-8 at strides 8 / 16 / 32, scale_x_y 1.2 / 1.1 / 1.05."""
        return cls(**{"variant": "yolov4", **overrides})

    @classmethod
    def yolov4_tiny(cls, **overrides: Any) -> "YoloParams":
        """yolov4-tiny.cfg: 6 anchors; stride 16 uses mask 1,2,3 (as the cfg: anchor 0 is unused), stride 32
        mask 3,4,5; scale_x_y 1.05 on both."""
        base = dict(
            variant="yolov4-tiny",
            anchors=YOLOV4_TINY_ANCHORS,
            masks=((1, 2, 3), (3, 4, 5)),
            strides=(16, 32),
            scale_x_y=(1.05, 1.05),
        )
        return cls(**{**base, **overrides})

    @classmethod
    def for_variant(cls, variant: str, **overrides: Any) -> "YoloParams":
        """The preset of ``"yolov4"`` or ``"yolov4-tiny"``."""
        if variant == "yolov4":
            return cls.yolov4(**overrides)
        if variant == "yolov4-tiny":
            return cls.yolov4_tiny(**overrides)
        raise ValueError(f"unknown YOLO variant {variant!r}; expected 'yolov4' or 'yolov4-tiny'")

    # (de)serialisation ---------------------------------------------------------------------------------

    def to_dict(self) -> Dict[str, Any]:
        """Plain JSON-compatible dict (tuples become lists)."""
        d = asdict(self)
        d["anchors"] = [list(a) for a in self.anchors]
        d["masks"] = [list(m) for m in self.masks]
        d["strides"] = list(self.strides)
        d["scale_x_y"] = list(self.scale_x_y)
        return d

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "YoloParams":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` (missing ones take the defaults)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"YoloParams.from_dict: unknown keys {unknown}; known: {sorted(known)}")
        return cls(**d)

    def to_json(self) -> str:
        """:meth:`to_dict` as a compact JSON string (for ONNX ``metadata_props``)."""
        return json.dumps(self.to_dict(), separators=(",", ":"), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "YoloParams":
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    @property
    def num_anchors(self) -> Tuple[int, ...]:
        """Anchors per head."""
        return tuple(len(m) for m in self.masks)

    @property
    def used_anchors(self) -> Tuple[int, ...]:
        """Sorted indices of the anchors some head uses (yolov4-tiny's anchor 0 is used by none)."""
        return tuple(sorted({i for m in self.masks for i in m}))


# ------------------------------------------------------------------------------------------------ letterbox


@dataclass(frozen=True)
class LetterboxInfo:
    """How one image was letterboxed: ``network = original * scale + pad``.

    Attributes:
        scale: resize factor ``min(S / W, S / H)``.
        pad_x, pad_y: left and top padding in network pixels.
        orig_h, orig_w: the original image size.
    """

    scale: float
    pad_x: int
    pad_y: int
    orig_h: int
    orig_w: int

    @property
    def pad(self) -> Tuple[int, int]:
        """``(pad_x, pad_y)``."""
        return self.pad_x, self.pad_y


def _check_image(image: Any, where: str) -> np.ndarray:
    """Validate one ``(H, W, 3)`` uint8 RGB image; ``where`` names it in the error ("image 3")."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{where}: expected a numpy array (H, W, 3) uint8 RGB, got {type(image).__name__}")
    if image.ndim != 3:
        raise ValueError(f"{where}: expected an (H, W, 3) RGB image, got shape {image.shape}")
    if image.shape[2] != 3:
        raise ValueError(f"{where}: expected 3 channels (RGB), got {image.shape[2]} (shape {image.shape})")
    if image.dtype != np.uint8:
        raise ValueError(f"{where}: expected dtype uint8, got {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{where}: empty image (shape {image.shape})")
    return image


def _letterbox_geometry(h: int, w: int, size: int) -> Tuple[float, int, int, int, int]:
    """``(scale, new_w, new_h, pad_x, pad_y)`` for an ``h x w`` image into ``size x size``."""
    scale = min(size / w, size / h)
    new_w = min(size, max(1, int(round(w * scale))))
    new_h = min(size, max(1, int(round(h * scale))))
    return scale, new_w, new_h, (size - new_w) // 2, (size - new_h) // 2


def letterbox(
    image: np.ndarray, size: int = 416, pad_value: int = 114, *, where: str = "image"
) -> Tuple[np.ndarray, float, Tuple[int, int]]:
    """Resize keeping the aspect ratio, centred on a ``size x size`` canvas of gray ``pad_value``.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        size: output side ``S``.
        pad_value: padding gray level (114 by default, see the module docstring).
        where: how errors name the image.
    Returns:
        ``(padded (S, S, 3) uint8, scale, (pad_x, pad_y))``: an original pixel coordinate ``(x, y)`` lands at
        ``(x * scale + pad_x, y * scale + pad_y)``. The resized content is ``round(W * scale) x round(H * scale)``
        (bilinear), so the mapping is exact along the limiting side and within half a pixel along the other.
    """
    _check_image(image, where)
    if size <= 0:
        raise ValueError(f"letterbox size must be positive, got {size}")
    h, w = image.shape[:2]
    scale, new_w, new_h, pad_x, pad_y = _letterbox_geometry(h, w, size)
    if (new_w, new_h) == (w, h):
        resized = image
    else:
        resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    out = np.full((size, size, 3), pad_value, dtype=np.uint8)
    out[pad_y : pad_y + new_h, pad_x : pad_x + new_w] = resized
    return out, scale, (pad_x, pad_y)


def letterbox_boxes(boxes_xyxy: np.ndarray, scale: float, pad: Tuple[float, float]) -> np.ndarray:
    """Original-image ``(N, 4)`` ``x1, y1, x2, y2`` -> network-input pixels (``* scale + pad``)."""
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    offset = np.array([pad[0], pad[1], pad[0], pad[1]], dtype=np.float64)
    return b * scale + offset


def unletterbox_boxes(
    boxes_xyxy: np.ndarray,
    scale: float,
    pad: Tuple[float, float],
    image_shape: Tuple[int, int] | None = None,
) -> np.ndarray:
    """Network-input ``(N, 4)`` ``x1, y1, x2, y2`` -> original-image pixels (``(x - pad) / scale``), the exact
    inverse of :func:`letterbox_boxes`; with ``image_shape = (H, W)`` the result is clipped to the image."""
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    offset = np.array([pad[0], pad[1], pad[0], pad[1]], dtype=np.float64)
    out = (b - offset) / scale
    if image_shape is not None:
        h, w = image_shape
        out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, float(w))
        out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, float(h))
    return out


def preprocess_batch(
    images: Sequence[np.ndarray], size: int = 416, pad_value: int = 114
) -> Tuple[np.ndarray, List[LetterboxInfo]]:
    """Letterbox a batch of RGB images into the network input.

    Args:
        images: non-empty sequence of ``(H_i, W_i, 3)`` uint8 RGB images (sizes may differ).
        size: network input side ``S``.
        pad_value: letterbox gray level.
    Returns:
        ``(batch (B, 3, S, S) float32 in [0, 1], [LetterboxInfo] * B)``.
    Raises:
        ValueError: empty list, or an image with the wrong type / shape / channel count / dtype (the message
        names the image index).
    """
    if isinstance(images, np.ndarray):
        if images.ndim != 4:
            raise ValueError(
                f"preprocess_batch: expected a sequence of (H, W, 3) images or a (B, H, W, 3) array, got an array "
                f"of shape {images.shape} (wrap a single image in a list)"
            )
        images = list(images)
    if len(images) == 0:
        raise ValueError("preprocess_batch: empty image list (need at least one (H, W, 3) uint8 RGB image)")
    for i, image in enumerate(images):  # validate everything before doing any work
        _check_image(image, f"image {i}")
    batch = np.empty((len(images), 3, size, size), dtype=np.float32)
    infos = []
    for i, image in enumerate(images):
        padded, scale, (pad_x, pad_y) = letterbox(image, size, pad_value, where=f"image {i}")
        np.multiply(padded.transpose(2, 0, 1), np.float32(1.0 / 255.0), out=batch[i], casting="unsafe")
        infos.append(LetterboxInfo(scale, pad_x, pad_y, image.shape[0], image.shape[1]))
    return batch, infos


# ------------------------------------------------------------------------------------------------ decoding


def _check_outputs(outputs: Sequence[np.ndarray], params: YoloParams) -> List[np.ndarray]:
    outs = [np.asarray(o) for o in outputs]
    if len(outs) != len(params.strides):
        raise ValueError(
            f"decode: got {len(outs)} head outputs, params describe {len(params.strides)} (strides {params.strides})"
        )
    batch = None
    for h, (o, stride, a) in enumerate(zip(outs, params.strides, params.num_anchors)):
        g = params.input_size // stride
        want = (a * (5 + params.num_classes), g, g)
        if o.ndim != 4 or tuple(o.shape[1:]) != want:
            raise ValueError(
                f"decode: head {h} (stride {stride}) has shape {o.shape}, expected (B, {want[0]}, {g}, {g}) for "
                f"{a} anchors, {params.num_classes} classes, input {params.input_size}"
            )
        if batch is not None and o.shape[0] != batch:
            raise ValueError(f"decode: head {h} has batch {o.shape[0]}, head 0 has {batch}")
        batch = o.shape[0]
    return outs


def decode_heads(outputs: Sequence[np.ndarray], params: YoloParams) -> Tuple[np.ndarray, np.ndarray]:
    """Darknet ``[yolo]`` decoding of all raw head outputs (no threshold, no NMS).

    Args:
        outputs: per head, stride-ascending, ``(B, A (5 + C), S / s, S / s)`` raw logits.
        params: anchors, masks, strides, scale_x_y, input size, class count.
    Returns:
        ``boxes (B, N, 4)`` ``x1, y1, x2, y2`` in network-input pixels and ``scores (B, N, C)`` =
        ``sigmoid(obj) * sigmoid(cls)`` (float64), ``N = sum_h A_h (S / s_h)^2`` ordered by head, anchor,
        grid row, grid column.
    """
    outs = _check_outputs(outputs, params)
    n_cls = params.num_classes
    all_boxes, all_scores = [], []
    for o, stride, mask, k in zip(outs, params.strides, params.masks, params.scale_x_y):
        b, _, g, _ = o.shape
        t = o.astype(np.float64, copy=False).reshape(b, len(mask), 5 + n_cls, g, g)
        anchors = np.array([params.anchors[i] for i in mask], dtype=np.float64)  # (A, 2)
        grid = np.arange(g, dtype=np.float64)
        cx = (expit(t[:, :, 0]) * k - 0.5 * (k - 1.0) + grid[None, None, None, :]) * stride
        cy = (expit(t[:, :, 1]) * k - 0.5 * (k - 1.0) + grid[None, None, :, None]) * stride
        w = np.exp(np.minimum(t[:, :, 2], _MAX_LOG_SCALE)) * anchors[None, :, 0, None, None]
        h = np.exp(np.minimum(t[:, :, 3], _MAX_LOG_SCALE)) * anchors[None, :, 1, None, None]
        boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=-1)  # (B, A, g, g, 4)
        scores = expit(t[:, :, 4:5]) * expit(t[:, :, 5:])  # (B, A, C, g, g)
        all_boxes.append(boxes.reshape(b, -1, 4))
        all_scores.append(scores.transpose(0, 1, 3, 4, 2).reshape(b, -1, n_cls))
    return np.concatenate(all_boxes, axis=1), np.concatenate(all_scores, axis=1)


def postprocess_with_classes(
    outputs: Sequence[np.ndarray], infos: Sequence[LetterboxInfo], params: YoloParams
) -> List[Tuple[np.ndarray, np.ndarray]]:
    """Decode, threshold, per-class NMS, inverse letterbox (see the module docstring).

    Args:
        outputs: raw heads, stride-ascending, ``(B, A (5 + C), S / s, S / s)``.
        infos: the B :class:`LetterboxInfo` of :func:`preprocess_batch`.
        params: decoding parameters.
    Returns:
        Per image ``(dets (N, 5) float64 (u, v, w, h, confidence), class_ids (N,) int64)``, ``(u, v)`` the
        top-left corner in original-image pixels, sorted by descending confidence.
    """
    boxes, scores = decode_heads(outputs, params)
    if len(infos) != boxes.shape[0]:
        raise ValueError(f"postprocess: {len(infos)} letterbox infos for a batch of {boxes.shape[0]}")
    results = []
    for i, info in enumerate(infos):
        anchor_idx, cls = np.nonzero(scores[i] > params.conf_threshold)
        cand_boxes = boxes[i, anchor_idx]
        cand_scores = scores[i, anchor_idx, cls]
        kept = [
            sel[nms_2d(cand_boxes[sel], cand_scores[sel], params.nms_iou, params.max_detections)]
            for sel in (np.flatnonzero(cls == c) for c in np.unique(cls))
        ]
        keep = np.concatenate(kept) if kept else np.zeros(0, dtype=np.int64)
        xyxy = unletterbox_boxes(cand_boxes[keep], info.scale, info.pad, (info.orig_h, info.orig_w))
        conf, cls_k = cand_scores[keep], cls[keep]
        wh = xyxy[:, 2:] - xyxy[:, :2]
        valid = (wh[:, 0] > 0) & (wh[:, 1] > 0)
        xyxy, wh, conf, cls_k = xyxy[valid], wh[valid], conf[valid], cls_k[valid]
        order = np.argsort(-conf, kind="stable")[: params.max_detections]
        dets = np.column_stack([xyxy[order, :2], wh[order], conf[order]]).reshape(-1, 5)
        results.append((dets, cls_k[order].astype(np.int64)))
        log.debug("image %d: %d candidates -> %d detections", i, len(cand_scores), len(dets))
    return results


def postprocess(
    outputs: Sequence[np.ndarray], infos: Sequence[LetterboxInfo], params: YoloParams
) -> List[np.ndarray]:
    """Per image an ``(N, 5)`` array ``(u, v, w, h, confidence)`` (see :func:`postprocess_with_classes`)."""
    return [dets for dets, _ in postprocess_with_classes(outputs, infos, params)]
