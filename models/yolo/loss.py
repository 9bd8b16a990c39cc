"""YOLOv4 training loss and the torch twin of :func:`runtime.yolo_post.decode_heads`.

**Decode** (:func:`decode_head`, :func:`decode_heads`): exactly the numpy runtime's math, with the numbers of a
:class:`runtime.yolo_post.YoloParams` (anchors, masks, strides, ``scale_x_y``, the ``tw`` / ``th`` clamp)::

    cx = (sigmoid(tx) * k - (k - 1) / 2 + col) * stride        (k = the head's scale_x_y; cy alike with row)
    w  = exp(min(tw, 20)) * anchor_w                          (h alike)
    score = sigmoid(obj) * sigmoid(cls)

so the boxes the loss trains are the boxes the robot decodes (a test checks torch == numpy on the same tensors).

**Loss** (:class:`YoloLoss`), per batch, heads stride-ascending, targets in network-input pixels:

* *assignment* (Darknet / YOLOv4): a ground truth goes to the grid cell of its centre on every head, with its
  **best anchor** by shape IoU (anchor and box centred on each other) and **every anchor whose shape IoU exceeds
  iou_t** (yolov4.cfg ``iou_thresh = 0.213``), among the anchors some head uses (``masks``). Anchors no head uses
  (anchor 0 of yolov4-tiny) are never assigned; a ground truth whose best anchor is unused and that no used
  anchor passes iou_t for gets the best used anchor instead (Darknet would drop it). Two ground truths in the
  same cell and anchor: the later one wins (Darknet). With ``neighbour_cells`` (YOLOv5 / Scaled-YOLOv4) the
  ground truth also goes, with the same anchors, to the two neighbouring cells nearest its centre (left or right
  by its x offset in the cell, above or below by its y offset; none past the grid's edge): their predicted
  centres reach it because ``scale_x_y >= 2`` lets a cell predict from -0.5 to 1.5 cells;
* *box*: ``1 - CIoU(predicted box, ground truth)`` over the assigned predictions, mean, times ``box_weight``;
* *objectness*: BCE with target 1 at assigned predictions and 0 elsewhere, **except** predictions (not assigned)
  whose box IoU with any ground truth of the image exceeds ``ignore_thresh`` (Darknet ``ignore_thresh = 0.7``)
  and predictions whose box centre lies inside an ignore region: those get no objectness loss. Mean over the
  cells that count, per head, weighted by :data:`OBJ_BALANCE` (YOLOv5's per-stride balance: fine grids have
  many more cells, so their mean is up-weighted), times ``obj_weight``;
* *class*: BCE of the class logits at assigned predictions against the one-hot class (one class: still BCE,
  target 1), mean, times ``cls_weight``.

``total = box + obj + cls``. All weights are :class:`configs.schema.YoloLossConfig`'s.
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from configs.schema import YoloLossConfig
from runtime.yolo_post import _MAX_LOG_SCALE, YoloParams

__all__ = ["OBJ_BALANCE", "decode_head", "decode_heads", "box_iou_xyxy", "ciou_cxcywh", "YoloLoss",
           "init_head_biases"]

#: Objectness weight per head stride (YOLOv5's ``balance`` for P3 / P4 / P5); other strides weigh 1.
OBJ_BALANCE: Dict[int, float] = {8: 4.0, 16: 1.0, 32: 0.4}


def _check_head(out: torch.Tensor, num_anchors: int, num_classes: int, where: str) -> Tuple[int, int, int]:
    if out.ndim != 4 or out.shape[1] != num_anchors * (5 + num_classes) or out.shape[2] != out.shape[3]:
        raise ValueError(f"{where}: expected (B, {num_anchors * (5 + num_classes)}, g, g) for {num_anchors} anchors "
                         f"and {num_classes} classes, got {tuple(out.shape)}")
    return int(out.shape[0]), int(out.shape[2]), int(out.shape[3])


def decode_head(out: torch.Tensor, anchors: torch.Tensor, stride: int, scale_x_y: float,
                num_classes: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """One raw head ``(B, A (5 + C), g, g)`` -> ``(boxes (B, A, g, g, 4) cx, cy, w, h network pixels,
    logits (B, A, g, g, 5 + C))`` (``logits[..., 4]`` objectness, ``[..., 5:]`` classes). ``anchors`` ``(A, 2)``."""
    a = int(anchors.shape[0])
    b, g, _ = _check_head(out, a, num_classes, "decode_head")
    t = out.reshape(b, a, 5 + num_classes, g, g).permute(0, 1, 3, 4, 2)  # (B, A, g(row), g(col), 5 + C)
    grid = torch.arange(g, device=out.device, dtype=out.dtype)
    k = float(scale_x_y)
    cx = (torch.sigmoid(t[..., 0]) * k - 0.5 * (k - 1.0) + grid.view(1, 1, 1, g)) * stride
    cy = (torch.sigmoid(t[..., 1]) * k - 0.5 * (k - 1.0) + grid.view(1, 1, g, 1)) * stride
    anc = anchors.to(device=out.device, dtype=out.dtype)
    w = torch.exp(t[..., 2].clamp(max=_MAX_LOG_SCALE)) * anc[:, 0].view(1, a, 1, 1)
    h = torch.exp(t[..., 3].clamp(max=_MAX_LOG_SCALE)) * anc[:, 1].view(1, a, 1, 1)
    return torch.stack([cx, cy, w, h], dim=-1), t


def decode_heads(outputs: Sequence[torch.Tensor], params: YoloParams) -> Tuple[torch.Tensor, torch.Tensor]:
    """Torch :func:`runtime.yolo_post.decode_heads`: ``boxes (B, N, 4)`` ``x1, y1, x2, y2`` network pixels and
    ``scores (B, N, C)`` = ``sigmoid(obj) sigmoid(cls)``, N ordered by head, anchor, grid row, grid column."""
    if len(outputs) != len(params.strides):
        raise ValueError(f"decode_heads: got {len(outputs)} head outputs, params describe {len(params.strides)}")
    all_boxes, all_scores = [], []
    for o, stride, mask, k in zip(outputs, params.strides, params.masks, params.scale_x_y):
        anchors = torch.tensor([params.anchors[i] for i in mask], dtype=torch.float64)
        g = params.input_size // stride
        if o.ndim == 4 and o.shape[2] != g:
            raise ValueError(f"decode_heads: stride-{stride} head is {o.shape[2]}x{o.shape[3]}, expected {g}x{g} for "
                             f"input {params.input_size}")
        box, t = decode_head(o, anchors, stride, k, params.num_classes)
        b = o.shape[0]
        xyxy = torch.cat([box[..., :2] - box[..., 2:] / 2, box[..., :2] + box[..., 2:] / 2], dim=-1)
        all_boxes.append(xyxy.reshape(b, -1, 4))
        all_scores.append((torch.sigmoid(t[..., 4:5]) * torch.sigmoid(t[..., 5:])).reshape(b, -1, params.num_classes))
    return torch.cat(all_boxes, dim=1), torch.cat(all_scores, dim=1)


def _xyxy(b: torch.Tensor) -> torch.Tensor:
    return torch.cat([b[..., :2] - b[..., 2:] / 2, b[..., :2] + b[..., 2:] / 2], dim=-1)


def box_iou_xyxy(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of ``a (..., N, 4)`` against ``b (..., M, 4)`` (``x1, y1, x2, y2``) -> ``(..., N, M)``; 0 for empty
    unions (zero-area padding boxes never match)."""
    lt = torch.maximum(a[..., :, None, :2], b[..., None, :, :2])
    rb = torch.minimum(a[..., :, None, 2:], b[..., None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[..., 2:] - a[..., :2]).clamp(min=0).prod(-1)
    area_b = (b[..., 2:] - b[..., :2]).clamp(min=0).prod(-1)
    union = area_a[..., :, None] + area_b[..., None, :] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def ciou_cxcywh(p: torch.Tensor, g: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU (Zheng et al. 2020) of matching rows ``(N, 4)`` ``cx, cy, w, h``: IoU minus the normalised
    centre distance minus the aspect-ratio term (``alpha`` not differentiated, as in the paper)."""
    p1, p2 = p[:, :2] - p[:, 2:] / 2, p[:, :2] + p[:, 2:] / 2
    g1, g2 = g[:, :2] - g[:, 2:] / 2, g[:, :2] + g[:, 2:] / 2
    inter = (torch.minimum(p2, g2) - torch.maximum(p1, g1)).clamp(min=0).prod(-1)
    union = p[:, 2] * p[:, 3] + g[:, 2] * g[:, 3] - inter + eps
    iou = inter / union
    enclose = torch.maximum(p2, g2) - torch.minimum(p1, g1)
    c2 = enclose.pow(2).sum(-1) + eps
    rho2 = (p[:, :2] - g[:, :2]).pow(2).sum(-1)
    v = (4 / math.pi ** 2) * (torch.atan(g[:, 2] / (g[:, 3] + eps)) - torch.atan(p[:, 2] / (p[:, 3] + eps))).pow(2)
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (rho2 / c2 + v * alpha)


def _pad(boxes: Sequence[torch.Tensor], device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """``(B, max N, 4)`` with zero boxes as padding."""
    n = max([len(b) for b in boxes] + [1])
    out = torch.zeros(len(boxes), n, 4, device=device, dtype=dtype)
    for i, b in enumerate(boxes):
        if len(b):
            out[i, :len(b)] = b.to(device=device, dtype=dtype)
    return out


class YoloLoss:
    """The YOLOv4 loss of the module docstring.

    Args:
        params: the decoding parameters of the model (anchors, masks, strides, scale_x_y, classes).
        cfg: assignment thresholds and term weights.

    Call with ``(outputs, boxes, labels, ignore)``: the raw heads stride-ascending ``(B, A (5 + C), g, g)``, and
    per image ``(N_i, 4)`` ground truths ``x1, y1, x2, y2`` network-input pixels, ``(N_i,)`` int class ids,
    ``(M_i, 4)`` ignore regions. Returns ``(total, logs)`` with ``logs`` ``loss_box``, ``loss_obj``,
    ``loss_cls`` (weighted) and ``num_pos`` (assigned predictions per image).
    """

    def __init__(self, params: YoloParams, cfg: YoloLossConfig) -> None:
        self.params, self.cfg = params, cfg
        self.anchors = torch.tensor(params.anchors, dtype=torch.float32)  # (K, 2)
        used = torch.zeros(len(params.anchors), dtype=torch.bool)
        used[list(params.used_anchors)] = True
        self.used = used

    def assign(self, gt_wh: torch.Tensor) -> torch.Tensor:
        """``(T, K)`` bool: which anchors each ground truth ``(T, 2)`` (w, h) is assigned to (any head)."""
        anchors = self.anchors.to(gt_wh.device)
        inter = (torch.minimum(gt_wh[:, None, 0], anchors[None, :, 0])
                 * torch.minimum(gt_wh[:, None, 1], anchors[None, :, 1]))
        union = gt_wh[:, None].prod(-1) + anchors[None].prod(-1) - inter
        iou = inter / union.clamp(min=1e-12)
        sel = iou > self.cfg.iou_t
        sel[torch.arange(len(iou), device=iou.device), iou.argmax(1)] = True
        used = self.used.to(iou.device)
        sel &= used[None]
        none = ~sel.any(1)
        if bool(none.any()):
            best_used = iou.masked_fill(~used[None], -1.0).argmax(1)
            sel[none, best_used[none]] = True
        return sel

    def _cells(self, grid_xy: torch.Tensor, t_idx: torch.Tensor, g: int) -> List[Tuple[torch.Tensor, torch.Tensor]]:
        """Cells ``(n, 2)`` (col, row) that predict the ground truths ``t_idx`` with centres ``grid_xy`` ``(n, 2)``
        (grid units): their own cell, and with ``neighbour_cells`` the nearest horizontal and vertical neighbour
        inside the ``g x g`` grid; one ``(cells, ground truth indices)`` pair per kind, the own cells last (where
        a neighbour and another ground truth's own cell coincide, the own cell wins: the later entry does)."""
        cell = grid_xy.floor().long().clamp(0, g - 1)
        out: List[Tuple[torch.Tensor, torch.Tensor]] = []
        if self.cfg.neighbour_cells:
            frac = grid_xy - cell.to(grid_xy.dtype)
            for axis in (0, 1):
                step = torch.where(frac[:, axis] < 0.5, -1, 1)
                nb = cell.clone()
                nb[:, axis] += step
                ok = (nb[:, axis] >= 0) & (nb[:, axis] < g)
                out.append((nb[ok], t_idx[ok]))
        return out + [(cell, t_idx)]

    def __call__(self, outputs: Sequence[torch.Tensor], boxes: Sequence[torch.Tensor], labels: Sequence[torch.Tensor],
                 ignore: Sequence[torch.Tensor]) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
        p, cfg = self.params, self.cfg
        if len(outputs) != len(p.strides):
            raise ValueError(f"YoloLoss: got {len(outputs)} heads, params describe {len(p.strides)}")
        bsz = int(outputs[0].shape[0])
        if not (len(boxes) == len(labels) == len(ignore) == bsz):
            raise ValueError(f"YoloLoss: batch of {bsz} images but {len(boxes)} box, {len(labels)} label and "
                             f"{len(ignore)} ignore lists")
        dev = outputs[0].device
        outs = [o.float() for o in outputs]
        gt = torch.cat([b.to(dev, torch.float32).reshape(-1, 4) for b in boxes])
        gcls = torch.cat([l.to(dev, torch.long).reshape(-1) for l in labels])
        gb = torch.cat([torch.full((len(b),), i, device=dev, dtype=torch.long) for i, b in enumerate(boxes)])
        if len(gcls) != len(gt):
            raise ValueError(f"YoloLoss: {len(gt)} boxes but {len(gcls)} labels")
        gxy, gwh = (gt[:, :2] + gt[:, 2:]) / 2, (gt[:, 2:] - gt[:, :2]).clamp(min=1e-3)
        sel = self.assign(gwh) if len(gt) else torch.zeros(0, len(self.anchors), dtype=torch.bool, device=dev)
        gt_pad = _pad(boxes, dev, torch.float32)     # (B, Nmax, 4)
        ig_pad = _pad(ignore, dev, torch.float32)    # (B, Mmax, 4)

        zero = outs[0].sum() * 0.0  # keeps every head in the graph when a term is empty
        l_box, l_obj, l_cls = zero, zero, zero
        n_pos = 0
        pred_pos: List[torch.Tensor] = []
        gt_pos: List[torch.Tensor] = []
        cls_pos: List[torch.Tensor] = []
        cls_tgt: List[torch.Tensor] = []
        for out, stride, mask, k in zip(outs, p.strides, p.masks, p.scale_x_y):
            a_n = len(mask)
            anchors = self.anchors[list(mask)]
            box, t = decode_head(out, anchors, stride, k, p.num_classes)  # (B, A, g, g, 4), (B, A, g, g, 5 + C)
            g = box.shape[2]
            # ---- positives of this head
            bi, ai, gj, gi, ti = [], [], [], [], []
            for a_local, a_global in enumerate(mask):
                t_idx = torch.nonzero(sel[:, a_global], as_tuple=False).flatten()
                if len(t_idx) == 0:
                    continue
                for cell, t_c in self._cells(gxy[t_idx] / stride, t_idx, g):
                    bi.append(gb[t_c]); ai.append(torch.full_like(t_c, a_local))
                    gi.append(cell[:, 0]); gj.append(cell[:, 1]); ti.append(t_c)
            pos = torch.zeros(box.shape[:4], dtype=torch.bool, device=dev)
            if bi:
                b_, a_, j_, i_, t_ = (torch.cat(v) for v in (bi, ai, gj, gi, ti))
                lin = ((b_ * a_n + a_) * g + j_) * g + i_
                uniq, inv = torch.unique(lin, return_inverse=True)
                last = torch.full((len(uniq),), -1, dtype=torch.long, device=dev).scatter_reduce(
                    0, inv, torch.arange(len(lin), device=dev), reduce="amax")  # the later ground truth wins
                b_, a_, j_, i_, t_ = b_[last], a_[last], j_[last], i_[last], t_[last]
                pos[b_, a_, j_, i_] = True
                pred_pos.append(box[b_, a_, j_, i_])
                gt_pos.append(torch.cat([gxy[t_], gwh[t_]], dim=1))
                cls_pos.append(t[b_, a_, j_, i_, 5:])
                cls_tgt.append(F.one_hot(gcls[t_], p.num_classes).float())
                n_pos += len(t_)
            # ---- predictions that get no objectness loss
            with torch.no_grad():
                pb = _xyxy(box.detach()).reshape(bsz, -1, 4)                     # (B, A g g, 4)
                ign = box_iou_xyxy(pb, gt_pad).amax(-1) > cfg.ignore_thresh       # (B, A g g)
                c = box.detach()[..., :2].reshape(bsz, -1, 1, 2)
                inside = ((c[..., 0] > ig_pad[:, None, :, 0]) & (c[..., 0] < ig_pad[:, None, :, 2])
                          & (c[..., 1] > ig_pad[:, None, :, 1]) & (c[..., 1] < ig_pad[:, None, :, 3])).any(-1)
                counted = pos | ~(ign | inside).view_as(pos)
            obj = t[..., 4]
            bce = F.binary_cross_entropy_with_logits(obj, pos.float(), reduction="none")
            l_obj = l_obj + OBJ_BALANCE.get(int(stride), 1.0) * (bce * counted).sum() / counted.sum().clamp(min=1)
        if pred_pos:
            l_box = l_box + (1.0 - ciou_cxcywh(torch.cat(pred_pos), torch.cat(gt_pos))).mean()
            l_cls = l_cls + F.binary_cross_entropy_with_logits(torch.cat(cls_pos), torch.cat(cls_tgt))
        l_box, l_obj, l_cls = cfg.box_weight * l_box, cfg.obj_weight * l_obj, cfg.cls_weight * l_cls
        total = l_box + l_obj + l_cls
        logs = {"loss_box": l_box.detach(), "loss_obj": l_obj.detach(), "loss_cls": l_cls.detach(),
                "num_pos": torch.tensor(n_pos / max(bsz, 1), dtype=torch.float32)}
        return total, logs


def init_head_biases(model: nn.Module, params: YoloParams, objects_per_image: float = 8.0,
                     class_prior: float = 0.6) -> None:
    """Prior biases of a randomly initialised model's prediction convs (YOLOv5's): objectness
    ``log(objects_per_image / cells)`` per head (so the first steps are not spent learning that nearly every
    cell is background) and class ``log(class_prior / (C - 0.99))``."""
    heads = getattr(model, "heads", None)
    if heads is None or len(heads) != len(params.strides):
        raise ValueError("init_head_biases: expected a models.yolo detector with one head per params stride")
    c = params.num_classes
    with torch.no_grad():
        for head, stride, mask in zip(heads, params.strides, params.masks):
            bias = head.pred.conv.bias.view(len(mask), 5 + c)
            cells = (params.input_size / stride) ** 2
            bias[:, 4] = math.log(objects_per_image / cells)
            bias[:, 5:] = math.log(class_prior / (c - 0.99))
