"""Image + 2D box augmentations for the YOLO person detector (numpy + opencv, no torch).

Conventions: images ``(H, W, 3)`` uint8 **RGB**; boxes ``(N, 4)`` float32 ``x1, y1, x2, y2`` in continuous pixel
coordinates (pixel ``u`` spans ``[u, u + 1)``, :mod:`datasets.sample`); ``ignore`` regions ``(M, 4)`` alike. Every
geometric step maps the positives and the ignore regions with the same transform, so an ignore region (a crowd, a
sitting person, a person too small to label) stays where its pixels are. No function mutates its inputs; every
random one takes an explicit :class:`numpy.random.Generator`.

Steps (:class:`YoloAugmenter` chains them; the parameters are :class:`YoloAugmentParams`, which
``configs.schema.YoloAugmentConfig`` (the values' one home) satisfies):

* :func:`letterbox_sample`: :func:`runtime.yolo_post.letterbox` (the deployment preprocessing) with the boxes
  mapped by :func:`runtime.yolo_post.letterbox_boxes`;
* :func:`mosaic`: four images around a random centre of an ``S x S`` canvas (YOLOv4 / YOLOv5 style: image ``k``'s
  corner touches the centre, the rest is cropped), each scaled by its letterbox scale times a random factor;
* :func:`hflip`: ``x -> S - x``;
* :func:`hsv_jitter`: random hue shift and saturation / value gains (look-up tables);
* :func:`filter_boxes`: positives narrower / lower than ``min_box_px`` or keeping less than ``min_visible_frac``
  of their area after a crop stop being positives and become **ignore regions** (the pixels of a partly visible
  person are still a person: the detector must not be taught that they are background).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Protocol, Sequence, Tuple

import cv2
import numpy as np

from runtime.yolo_post import letterbox, letterbox_boxes

__all__ = [
    "AugSample",
    "check_image",
    "as_boxes",
    "letterbox_sample",
    "mosaic",
    "hflip",
    "hsv_jitter",
    "filter_boxes",
    "YoloAugmenter",
    "draw_boxes",
]


@dataclass(eq=False)
class AugSample:
    """An augmented network-input sample: ``image`` ``(S, S, 3)`` uint8 RGB, ``boxes`` ``(N, 4)`` and ``ignore``
    ``(M, 4)`` float32 ``x1, y1, x2, y2`` network-input pixels."""

    image: np.ndarray
    boxes: np.ndarray
    ignore: np.ndarray


def check_image(image: Any, where: str = "image") -> np.ndarray:
    """``image`` if it is an ``(H, W, 3)`` uint8 RGB array with H, W > 0, else a ``ValueError`` naming ``where``."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{where}: expected a numpy array (H, W, 3) uint8 RGB, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        got = f"{image.shape[2]} channels" if image.ndim == 3 else f"{image.ndim} dimensions"
        raise ValueError(f"{where}: expected an (H, W, 3) RGB image, got shape {image.shape} ({got})")
    if image.dtype != np.uint8:
        raise ValueError(f"{where}: expected dtype uint8, got {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{where}: empty image (shape {image.shape})")
    return image


def as_boxes(boxes: Any, where: str = "boxes") -> np.ndarray:
    """``(N, 4)`` float32 ``x1, y1, x2, y2`` (a copy); ``None`` or empty gives ``(0, 4)``."""
    if boxes is None:
        return np.zeros((0, 4), np.float32)
    b = np.array(boxes, dtype=np.float32)
    if b.size == 0:
        return np.zeros((0, 4), np.float32)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"{where}: expected shape (N, 4) x1, y1, x2, y2, got {b.shape}")
    return b


def _affine(boxes: np.ndarray, sx: float, sy: float, dx: float, dy: float) -> np.ndarray:
    return (boxes * np.array([sx, sy, sx, sy], np.float32) + np.array([dx, dy, dx, dy], np.float32)).astype(np.float32)


def _area(boxes: np.ndarray) -> np.ndarray:
    return np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)


def _clip(boxes: np.ndarray, x1: float, y1: float, x2: float, y2: float) -> np.ndarray:
    out = boxes.copy()
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], x1, x2)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], y1, y2)
    return out


def filter_boxes(boxes: np.ndarray, full_area: np.ndarray, ignore: np.ndarray, *, min_box_px: float,
                 min_visible_frac: float) -> Tuple[np.ndarray, np.ndarray]:
    """Split already-clipped ``boxes`` into kept positives and demoted ones, which join ``ignore``.

    A box stays positive when its width and height are ``>= min_box_px`` and its area is at least
    ``min_visible_frac`` of ``full_area`` (its area before the crop, same scale); a demoted box with a non-empty
    area becomes an ignore region, an empty one disappears. Empty ignore regions are dropped.
    Returns ``(positives (N', 4), ignore (M', 4))``.
    """
    boxes, ignore = as_boxes(boxes), as_boxes(ignore, "ignore")
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    area = _area(boxes)
    visible = area >= min_visible_frac * np.asarray(full_area, dtype=np.float32) - 1e-6
    keep = (w >= min_box_px) & (h >= min_box_px) & visible & (area > 0)
    demoted = boxes[~keep & (area > 0)]
    ignore = np.concatenate([ignore, demoted]) if len(demoted) else ignore
    return boxes[keep], ignore[_area(ignore) > 0]


def letterbox_sample(image: np.ndarray, boxes: Any, ignore: Any, size: int,
                     pad_value: int = 114) -> Tuple[AugSample, float, Tuple[int, int]]:
    """:func:`runtime.yolo_post.letterbox` of the image, boxes and ignore regions mapped alike (and clipped to
    the canvas). Returns ``(sample, scale, (pad_x, pad_y))``."""
    check_image(image)
    img, scale, pad = letterbox(image, size, pad_value)
    b = letterbox_boxes(as_boxes(boxes), scale, pad).astype(np.float32)
    ig = letterbox_boxes(as_boxes(ignore, "ignore"), scale, pad).astype(np.float32)
    return AugSample(img, _clip(b, 0, 0, size, size), _clip(ig, 0, 0, size, size)), scale, pad


def mosaic(images: Sequence[np.ndarray], boxes: Sequence[Any], ignores: Sequence[Any], size: int,
           rng: np.random.Generator, *, scale_range: Sequence[float], min_box_px: float, min_visible_frac: float,
           pad_value: int = 114, centre_range: Tuple[float, float] = (0.25, 0.75)) -> AugSample:
    """Four images on one ``size x size`` canvas around a random centre ``(xc, yc)``.

    Image 0 fills the top-left quadrant with its bottom-right corner at the centre, image 1 the top-right (its
    bottom-left corner there), image 2 the bottom-left, image 3 the bottom-right; whatever falls outside its
    quadrant is cropped. Image ``k`` is resized by ``size / max(H_k, W_k)`` times a factor drawn from
    ``scale_range`` (its boxes by the exact per-axis factor of the resize). Positives are clipped to their
    quadrant and filtered by :func:`filter_boxes`; ignore regions are clipped. The centre is drawn in
    ``centre_range * size`` on both axes.
    """
    if len(images) != 4 or len(boxes) != 4 or len(ignores) != 4:
        raise ValueError(f"mosaic: needs 4 images, boxes and ignore lists, got {len(images)}, {len(boxes)}, "
                         f"{len(ignores)}")
    S = int(size)
    xc = int(rng.uniform(*centre_range) * S)
    yc = int(rng.uniform(*centre_range) * S)
    canvas = np.full((S, S, 3), pad_value, np.uint8)
    out_b: List[np.ndarray] = []
    out_ig: List[np.ndarray] = []
    for k, (img, b, ig) in enumerate(zip(images, boxes, ignores)):
        check_image(img, f"mosaic image {k}")
        h, w = img.shape[:2]
        s = S / max(h, w) * float(rng.uniform(scale_range[0], scale_range[1]))
        nw, nh = max(1, int(round(w * s))), max(1, int(round(h * s)))
        resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nw, nh) != (w, h) else img
        if k == 0:    # canvas region (a) and image region (b)
            x1a, y1a, x2a, y2a = max(xc - nw, 0), max(yc - nh, 0), xc, yc
            x1b, y1b = nw - (x2a - x1a), nh - (y2a - y1a)
        elif k == 1:
            x1a, y1a, x2a, y2a = xc, max(yc - nh, 0), min(xc + nw, S), yc
            x1b, y1b = 0, nh - (y2a - y1a)
        elif k == 2:
            x1a, y1a, x2a, y2a = max(xc - nw, 0), yc, xc, min(yc + nh, S)
            x1b, y1b = nw - (x2a - x1a), 0
        else:
            x1a, y1a, x2a, y2a = xc, yc, min(xc + nw, S), min(yc + nh, S)
            x1b, y1b = 0, 0
        if x2a > x1a and y2a > y1a:
            canvas[y1a:y2a, x1a:x2a] = resized[y1b:y1b + (y2a - y1a), x1b:x1b + (x2a - x1a)]
        dx, dy = x1a - x1b, y1a - y1b
        sx, sy = nw / w, nh / h
        bb = _affine(as_boxes(b), sx, sy, dx, dy)
        full = _area(bb)
        bb = _clip(bb, x1a, y1a, x2a, y2a)
        kept, extra_ig = filter_boxes(bb, full, np.zeros((0, 4), np.float32), min_box_px=min_box_px,
                                      min_visible_frac=min_visible_frac)
        gg = _clip(_affine(as_boxes(ig, "ignore"), sx, sy, dx, dy), x1a, y1a, x2a, y2a)
        out_b.append(kept)
        out_ig.extend([extra_ig, gg[_area(gg) > 0]])
    return AugSample(canvas, np.concatenate(out_b).astype(np.float32),
                     np.concatenate(out_ig).astype(np.float32).reshape(-1, 4))


def hflip(sample: AugSample) -> AugSample:
    """Mirror left-right: pixel column ``u -> W - 1 - u``, box ``x -> W - x``."""
    w = sample.image.shape[1]

    def flip(b: np.ndarray) -> np.ndarray:
        out = b.copy()
        out[:, 0], out[:, 2] = w - b[:, 2], w - b[:, 0]
        return out

    return AugSample(np.ascontiguousarray(sample.image[:, ::-1]), flip(sample.boxes), flip(sample.ignore))


def hsv_jitter(image: np.ndarray, rng: np.random.Generator, *, h_gain: float, s_gain: float,
               v_gain: float) -> np.ndarray:
    """Random HSV change (YOLOv5's): hue shifted by ``U(-h_gain, h_gain)`` of the circle, saturation and value
    multiplied by ``1 + U(-s_gain, s_gain)`` / ``1 + U(-v_gain, v_gain)``. RGB uint8 in and out (a new array)."""
    check_image(image)
    if h_gain == 0 and s_gain == 0 and v_gain == 0:
        return image.copy()
    r = rng.uniform(-1.0, 1.0, 3) * np.array([h_gain, s_gain, v_gain]) + np.array([0.0, 1.0, 1.0])
    hue, sat, val = cv2.split(cv2.cvtColor(image, cv2.COLOR_RGB2HSV))
    x = np.arange(256, dtype=np.float64)
    lut_h = ((x + r[0] * 180.0) % 180).astype(np.uint8)   # OpenCV's 8-bit hue is 0..179
    lut_s = np.clip(x * r[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * r[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


class YoloAugmentParams(Protocol):
    """What :class:`YoloAugmenter` reads (``detector.augment`` of the YOLO config; pixels are network-input px)."""

    mosaic_prob: float
    mosaic_scale: Sequence[float]
    flip_prob: float
    hsv_h: float
    hsv_s: float
    hsv_v: float
    min_box_px: float
    min_visible_frac: float


class YoloAugmenter:
    """The training pipeline: mosaic (probability ``mosaic_prob``) or letterbox, then flip, HSV jitter, filter.

    Args:
        cfg: the parameters.
        size: network input side ``S``.
        pad_value: letterbox / mosaic gray level (the deployment's :attr:`runtime.yolo_post.YoloParams.pad_value`).
    """

    def __init__(self, cfg: YoloAugmentParams, size: int, pad_value: int = 114) -> None:
        self.cfg, self.size, self.pad_value = cfg, int(size), int(pad_value)

    def __call__(self, index: int, load: Callable[[int], Dict[str, Any]], n: int,
                 rng: np.random.Generator) -> AugSample:
        """Augment sample ``index`` of a dataset of ``n`` samples read by ``load(i) -> {"image", "boxes",
        "ignore"}`` (the other three mosaic images are drawn uniformly)."""
        c = self.cfg
        if n <= 0:
            raise ValueError("YoloAugmenter: empty dataset")
        if rng.random() < c.mosaic_prob:
            idx = [index] + [int(i) for i in rng.integers(0, n, 3)]
            order = rng.permutation(4)  # the sample itself lands in any quadrant
            items = [load(idx[j]) for j in order]
            out = mosaic([it["image"] for it in items], [it["boxes"] for it in items],
                         [it["ignore"] for it in items], self.size, rng, scale_range=c.mosaic_scale,
                         min_box_px=c.min_box_px, min_visible_frac=c.min_visible_frac, pad_value=self.pad_value)
        else:
            item = load(index)
            out, _, _ = letterbox_sample(item["image"], item["boxes"], item["ignore"], self.size, self.pad_value)
            b, ig = filter_boxes(out.boxes, _area(out.boxes), out.ignore, min_box_px=c.min_box_px,
                                 min_visible_frac=0.0)
            out = AugSample(out.image, b, ig)
        if rng.random() < c.flip_prob:
            out = hflip(out)
        image = hsv_jitter(out.image, rng, h_gain=c.hsv_h, s_gain=c.hsv_s, v_gain=c.hsv_v)
        return AugSample(image, out.boxes.astype(np.float32), out.ignore.astype(np.float32))

    def letterbox_only(self, item: Dict[str, Any]) -> AugSample:
        """No augmentation: :func:`letterbox_sample`, boxes below ``min_box_px`` demoted to ignore."""
        out, _, _ = letterbox_sample(item["image"], item["boxes"], item["ignore"], self.size, self.pad_value)
        b, ig = filter_boxes(out.boxes, _area(out.boxes), out.ignore, min_box_px=self.cfg.min_box_px,
                             min_visible_frac=0.0)
        return AugSample(out.image, b, ig)


def draw_boxes(image: np.ndarray, boxes: Optional[np.ndarray], colour: Tuple[int, int, int],
               thickness: int = 1) -> np.ndarray:
    """A copy of RGB ``image`` with ``boxes`` ``(N, 4)`` ``x1, y1, x2, y2`` drawn as rectangles of ``colour``."""
    out = np.ascontiguousarray(image).copy()
    for x1, y1, x2, y2 in as_boxes(boxes):
        cv2.rectangle(out, (int(round(x1)), int(round(y1))), (max(int(round(x2)) - 1, 0), max(int(round(y2)) - 1, 0)),
                      colour, thickness)
    return out
