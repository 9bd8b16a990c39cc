"""YOLOv4 and YOLOv4-tiny detectors: backbone + neck + heads, raw head tensors out.

Export boundary: ``forward(images)`` takes ``(B, 3, S, S)`` float RGB in ``[0, 1]`` (S a multiple of 32,
normally 416; letterboxed by :func:`runtime.yolo_post.preprocess_batch`) and returns a tuple of raw head
tensors, **stride-ascending** (YOLOv4: 8, 16, 32; tiny: 16, 32), each ``(B, 3 * (5 + C), S / s, S / s)``.
Decoding, thresholds and NMS live in :mod:`runtime.yolo_post` (numpy), parameterised by
:meth:`YoloDetector.default_params`.

``darknet_convs()`` lists every convolution in Darknet cfg order (yolov4.cfg: 110, yolov4-tiny.cfg: 21), which
is what :mod:`models.yolo.darknet` walks to read / write ``.weights`` files.
"""
from __future__ import annotations

import logging
from typing import Any, List, Tuple

import torch
from torch import nn

from configs.schema import YOLO_VARIANTS  # the one list of variant names (the config validates against it)
from runtime.yolo_post import YoloParams

from .backbone import CSPDarknet53, TinyBackbone
from .head import YoloHead
from .layers import ConvBNAct
from .neck import PANet, TinyFPN

__all__ = ["YOLO_VARIANTS", "YoloDetector", "YOLOv4", "YOLOv4Tiny", "build_yolo"]

log = logging.getLogger(__name__)

class YoloDetector(nn.Module):
    """Composes a backbone, a neck and one :class:`YoloHead` per output stride.

    Subclasses set :attr:`variant` and :attr:`strides` and pass the parts. The neck's outputs are
    stride-ascending and ``heads[i]`` consumes neck output ``i``.
    """

    variant: str = ""
    strides: Tuple[int, ...] = ()

    def __init__(self, backbone: nn.Module, neck: nn.Module, heads: List[YoloHead], num_classes: int) -> None:
        super().__init__()
        if len(heads) != len(self.strides):
            raise ValueError(f"{type(self).__name__}: {len(heads)} heads for strides {self.strides}")
        self.num_classes = num_classes
        self.num_anchors = heads[0].num_anchors
        self.backbone = backbone
        self.neck = neck
        self.heads = nn.ModuleList(heads)

    def forward(self, images: torch.Tensor) -> Tuple[torch.Tensor, ...]:
        """``images (B, 3, S, S)`` float in [0, 1] -> raw heads, stride-ascending, ``(B, A (5 + C), S/s, S/s)``."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"expected images of shape (B, 3, S, S), got {tuple(images.shape)}")
        if images.shape[2] % 32 or images.shape[3] % 32:
            raise ValueError(f"input height and width must be multiples of 32, got {tuple(images.shape[2:])}")
        feats = self.neck(*self.backbone(images))
        return tuple(head(f) for head, f in zip(self.heads, feats))

    def darknet_convs(self) -> List[ConvBNAct]:
        """Every convolution in Darknet cfg order: backbone, then each neck group followed by its head."""
        convs = list(self.backbone.darknet_convs())
        for group, head_index in self.neck.darknet_conv_groups():
            convs += group + self.heads[head_index].darknet_convs()
        return convs

    def default_params(self, **overrides: Any) -> YoloParams:
        """The post-processing parameters of this variant (anchors, masks, strides, scale_x_y, ...)."""
        params = YoloParams.for_variant(self.variant, num_classes=self.num_classes, **overrides)
        if tuple(params.strides) != tuple(self.strides):
            raise ValueError(f"params strides {params.strides} do not match the model's {self.strides}")
        return params


class YOLOv4(YoloDetector):
    """YOLOv4 (yolov4.cfg): CSPDarknet53 (Mish) + SPP/PANet (leaky) + heads at strides 8, 16, 32.

    Shapes: ``(B, 3, S, S) -> ((B, 3(5+C), S/8, S/8), (B, 3(5+C), S/16, S/16), (B, 3(5+C), S/32, S/32))``.
    80 classes: 64,429,405 Darknet floats (the public ``yolov4.weights``).
    """

    variant = "yolov4"
    strides = (8, 16, 32)

    def __init__(self, num_classes: int = 80) -> None:
        heads = [YoloHead(c, 2 * c, num_classes) for c in PANet.out_channels]
        super().__init__(CSPDarknet53(), PANet(), heads, num_classes)


class YOLOv4Tiny(YoloDetector):
    """YOLOv4-tiny (yolov4-tiny.cfg): tiny CSP backbone + small FPN (leaky) + heads at strides 16, 32.

    Shapes: ``(B, 3, S, S) -> ((B, 3(5+C), S/16, S/16), (B, 3(5+C), S/32, S/32))``.
    80 classes: 6,062,814 Darknet floats (the public ``yolov4-tiny.weights``).
    """

    variant = "yolov4-tiny"
    strides = (16, 32)

    def __init__(self, num_classes: int = 80) -> None:
        c4, c5 = TinyFPN.out_channels
        heads = [YoloHead(c4, 256, num_classes), YoloHead(c5, 512, num_classes)]
        super().__init__(TinyBackbone(), TinyFPN(), heads, num_classes)


def build_yolo(variant: str, num_classes: int = 80) -> YoloDetector:
    """``"yolov4"`` -> :class:`YOLOv4`, ``"yolov4-tiny"`` -> :class:`YOLOv4Tiny`, with ``num_classes`` classes."""
    if variant == "yolov4":
        model: YoloDetector = YOLOv4(num_classes)
    elif variant == "yolov4-tiny":
        model = YOLOv4Tiny(num_classes)
    else:
        raise ValueError(f"unknown YOLO variant {variant!r}; expected one of {YOLO_VARIANTS}")
    log.debug("built %s with %d classes", variant, num_classes)
    return model
