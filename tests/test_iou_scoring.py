"""IoU-aware scoring of TANet-ped (``detector.iou_score_alpha``): the runtime's score rule, the fine head's IoU
branch, its targets and loss, and an export whose ONNX graph carries the branch and whose runtime scores with it."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Dict

import numpy as np
import pytest
import torch
from scipy.special import expit

import configs
from models.tanet import IOU_OUTPUT, OUTPUT_NAMES, TANetArch, TANetLoss, TANetPed, TANetPedExport
from models.tanet.heads import AnchorHead
from models.tanet.targets import AssignedTargets, build_targets, fine_iou_targets
from runtime.box_coding import encode_boxes
from runtime.iou import iou_3d
from runtime.postprocess3d import PostProcess3DParams, anchor_scores, postprocess_3d

PARAMS = dict(score_threshold=0.0, nms_iou=0.3, pre_nms_top_k=100, max_detections=10, dir_offset=np.pi / 4,
              num_dir_bins=2, vote_iou=0.0)


# ------------------------------------------------------------------------------------------------- runtime


def test_anchor_scores_rule_and_errors() -> None:
    c, u = np.array([0.0, 2.0, -1.0]), np.array([1.0, -3.0, 0.5])
    np.testing.assert_allclose(anchor_scores(c, None, 0.0), expit(c))
    np.testing.assert_allclose(anchor_scores(c, u, 0.0), expit(c))  # alpha 0: the IoU logits are not used
    np.testing.assert_allclose(anchor_scores(c, u, 0.5), np.sqrt(expit(c) * expit(u)))
    with pytest.raises(ValueError, match="no IoU branch"):
        anchor_scores(c, None, 0.5)
    with pytest.raises(ValueError, match="3 class logits but 2 IoU logits"):
        anchor_scores(c, u[:2], 0.5)


def test_params_carry_iou_alpha_and_older_metadata_loads_as_off() -> None:
    p = PostProcess3DParams(**PARAMS, iou_alpha=0.4)
    assert PostProcess3DParams.from_dict(p.to_dict()) == p
    legacy = {k: v for k, v in p.to_dict().items() if k != "iou_alpha"}
    assert PostProcess3DParams.from_dict(legacy).iou_alpha == 0.0
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="iou_alpha"):
            PostProcess3DParams(**PARAMS, iou_alpha=bad)


def test_iou_rectified_scores_reorder_the_detections() -> None:
    """Two far-apart anchors: the more confident one with a low predicted IoU falls behind the other."""
    anchors = np.array([[0, 0, 0, 0.6, 0.6, 1.7, 0], [5, 0, 0, 0.6, 0.6, 1.7, 0]], np.float32)
    cls, iou = np.array([2.0, 1.0], np.float32), np.array([-3.0, 3.0], np.float32)
    deltas, dirs = np.zeros((2, 7), np.float32), np.zeros((2, 2), np.float32)
    b0, s0 = postprocess_3d(cls, deltas, dirs, anchors, PostProcess3DParams(**PARAMS, iou_alpha=0.0))
    b1, s1 = postprocess_3d(cls, deltas, dirs, anchors, PostProcess3DParams(**PARAMS, iou_alpha=0.5), iou)
    assert b0[0, 0] == 0.0 and b1[0, 0] == 5.0
    np.testing.assert_allclose(s1, np.sort(np.sqrt(expit(cls) * expit(iou)))[::-1], rtol=1e-6)


# -------------------------------------------------------------------------------------------------- model


def test_head_iou_branch_is_an_extra_channel_group() -> None:
    torch.manual_seed(0)
    head = AnchorHead(8, 2, 2, 0.01, iou_branch=True)
    x = torch.randn(1, 8, 3, 4)
    out = head(x)
    assert out["iou"].shape == (1, 3 * 4 * 2) and out["cls"].shape == (1, 24)
    ref = torch.nn.functional.conv2d(x, head.conv.weight, head.conv.bias)  # (1, R * K, H, W)
    # anchor-major: channel group 3 (after cls 2, box 14, dir 4 channels) is the IoU logit of rotations 0, 1
    np.testing.assert_allclose(out["iou"].detach().numpy().reshape(3, 4, 2),
                               ref[0, 20:22].permute(1, 2, 0).detach().numpy(), atol=1e-6)
    assert "iou" not in AnchorHead(8, 2, 2, 0.01)(x)


def test_model_with_iou_branch_exports_seven_outputs() -> None:
    torch.manual_seed(0)
    arch = dataclasses.replace(TANetArch.small(8), iou_branch=True)
    model = TANetPed(nx=16, ny=16, num_points=4, num_anchors=2, arch=arch).eval()
    assert model.output_names == OUTPUT_NAMES + (IOU_OUTPUT,)
    P = 5
    features, mask = torch.randn(P, 4, 10), torch.ones(P, 4, dtype=torch.bool)
    coords = torch.tensor([[0, i, 2 * i] for i in range(P)])
    with torch.no_grad():
        out = model(features, mask, features[:, 0, :3], coords, 1)
        tup = TANetPedExport(model)(features, mask, features[:, 0, :3], coords)
    assert out[IOU_OUTPUT].shape == (1, 16 * 16 * 2) and len(tup) == 7
    torch.testing.assert_close(tup[-1], out[IOU_OUTPUT])


def test_fine_iou_targets_are_the_fine_boxes_iou_on_positives() -> None:
    anchors = np.array([[0, 0, 0, 0.6, 0.6, 1.7, 0], [3, 0, 0, 0.6, 0.6, 1.7, 0], [9, 9, 0, 0.6, 0.6, 1.7, 0]])
    gt = np.array([[0.05, 0.0, 0.1, 0.7, 0.5, 1.8, 0.2], [3.0, 0.0, 0.0, 0.6, 0.6, 1.7, 0.0]])
    coarse = np.zeros((3, 7), np.float32)  # coarse boxes = anchors
    fine_deltas = np.zeros((3, 7), np.float32)
    fine_deltas[1] = encode_boxes(gt[1:2], anchors[1:2])[0]  # anchor 1's fine box is exactly its pedestrian
    labels = np.array([1, 1, 0])
    t = AssignedTargets(labels, np.zeros((3, 7), np.float32), np.zeros(3, np.int64), np.array([0, 1, -1]))
    out = fine_iou_targets(t, coarse, fine_deltas, anchors.astype(np.float32), gt)
    assert out.dtype == np.float32 and out[2] == 0.0
    np.testing.assert_allclose(out[0], iou_3d(anchors[:1], gt[:1])[0, 0], rtol=1e-5)
    np.testing.assert_allclose(out[1], 1.0, rtol=1e-5)


def test_build_targets_and_loss_train_the_iou_branch_on_positives_only() -> None:
    from models.tanet.targets import TargetAssigner

    anchors = np.array([[0, 0, 0, 0.6, 0.6, 1.7, 0], [0, 0, 0, 0.6, 0.6, 1.7, np.pi / 2],
                        [6, 6, 0, 0.6, 0.6, 1.7, 0]], np.float32)
    gt = [np.array([[0.02, 0.0, 0.0, 0.6, 0.6, 1.7, 0.0]])]
    assigner = TargetAssigner(0.5, 0.35, np.pi / 4, 2)
    box = torch.zeros(1, 3, 7)
    t = build_targets(assigner, anchors, box, gt, [None], fine_box_preds=torch.zeros(1, 3, 7))
    assert "iou_fine" in t and t["iou_fine"].shape == (1, 3)
    assert "iou_fine" not in build_targets(assigner, anchors, box, gt, [None])
    pos = t["labels_fine"][0] == 1
    assert pos.any() and not pos[2] and float(t["iou_fine"][0, 2]) == 0.0
    assert float(t["iou_fine"][0][pos].min()) > 0.9
    iou_logits = torch.zeros(1, 3, requires_grad=True)
    preds = {"cls": torch.zeros(1, 3), "box": box, "dir": torch.zeros(1, 3, 2), "cls_fine": torch.zeros(1, 3),
             "box_fine": torch.zeros(1, 3, 7), "dir_fine": torch.zeros(1, 3, 2), IOU_OUTPUT: iou_logits}
    loss = TANetLoss(iou_weight=2.0)
    out = loss(preds, t)
    without = loss({k: v for k, v in preds.items() if k != IOU_OUTPUT}, t)
    assert float(out["iou_fine"].detach()) > 0
    torch.testing.assert_close(out["loss"], without["loss"] + 2.0 * out["iou_fine"])
    out["loss"].backward()
    g = iou_logits.grad[0]
    assert bool((g[pos] != 0).all()) and bool((g[~pos] == 0).all())


# ------------------------------------------------------------------------------------------------- export


@pytest.fixture(scope="module")
def iou_export(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Any]:
    from test_export import TANET_OVERRIDES, _save_checkpoint

    from deploy.export_all import export_tanet
    from deploy.parity import simulate_val_frames
    from models.tanet import build_tanet_from_config
    from training.tanet_task import build_arch

    tmp = tmp_path_factory.mktemp("iou_export")
    common = ["trainer=smoke", f"work_dir={tmp / 'work'}", f"data_root={tmp / 'data'}", "export.parity_samples=1",
              "runtime.lidar_score_threshold=0.0"]
    cfg = configs.compose_config([*common, *TANET_OVERRIDES, "detector.iou_score_alpha=0.5"])
    conf = configs.to_dataclass(cfg)
    torch.manual_seed(0)
    model = build_tanet_from_config(conf.detector, build_arch(conf.detector)).eval()
    with torch.no_grad():  # a spread of IoU logits, so the rectification changes the ranking
        model.fine_head.conv.bias[-2:] = torch.tensor([-2.0, 2.0])
    ckpt = tmp / "last.pt"
    _save_checkpoint(cfg, model, ckpt, step=1)
    out = tmp / "export"
    out.mkdir()
    report = export_tanet(conf, ckpt, out)
    cloud = simulate_val_frames(conf.dataset, 1, with_cameras=False)[0].points
    return {"report": report, "onnx": Path(report["onnx"]), "model": model, "det": conf.detector, "cloud": cloud}


def test_export_carries_the_iou_branch_and_the_runtime_scores_with_it(iou_export: Dict[str, Any]) -> None:
    from test_export import _tanet_reference

    from models.tanet import build_anchors, predict
    from runtime.detector3d import Detector3D
    from training.tanet_task import build_arch

    det3 = Detector3D.from_onnx(iou_export["onnx"])
    assert det3.params.iou_alpha == 0.5 and det3.output_names[-1] == IOU_OUTPUT
    raw = det3.raw(iou_export["cloud"])
    assert raw is not None and IOU_OUTPUT in raw
    boxes, scores = det3(iou_export["cloud"])
    det = iou_export["det"]
    preds = _tanet_reference(iou_export["model"], det, iou_export["cloud"])
    anchors = build_anchors(det, build_arch(det))
    ref_b, ref_s = predict(preds, anchors, det3.params)[0]
    assert len(ref_s) > 0 and ref_b.shape == boxes.shape
    np.testing.assert_allclose(scores, ref_s, atol=1e-5)
    # the scores are the rectified ones: without the IoU logits the ranking differs
    plain_s = predict({k: v for k, v in preds.items() if k != IOU_OUTPUT}, anchors,
                      dataclasses.replace(det3.params, iou_alpha=0.0))[0][1]
    assert not np.allclose(np.sort(plain_s)[::-1][:len(ref_s)], ref_s)


def test_the_branch_follows_detector_iou_score_alpha() -> None:
    from training.tanet_task import build_arch

    on = configs.to_dataclass(configs.compose_config(["detector=tanet_ped", "detector.iou_score_alpha=0.3"]))
    off = configs.to_dataclass(configs.compose_config(["detector=tanet_ped"]))
    assert build_arch(on.detector).iou_branch and not build_arch(off.detector).iou_branch
    with pytest.raises(Exception, match="iou_score_alpha"):
        configs.to_dataclass(configs.compose_config(["detector=tanet_ped", "detector.iou_score_alpha=1.0"]))
