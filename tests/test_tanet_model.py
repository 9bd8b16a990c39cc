"""TANet-ped (models.tanet): shapes, padding invariance, anchor order, target assignment, loss, a short overfit.

Runs on one CPU thread (the machines are shared; two threads under contention are slower than one).
"""
from __future__ import annotations

from typing import Iterator, List, Tuple

import numpy as np
import pytest
import torch

from configs.schema import TANetPedConfig
from models.tanet import (
    OUTPUT_NAMES,
    TANetArch,
    TANetLoss,
    TANetPed,
    TANetPedExport,
    TargetAssigner,
    assign_targets,
    build_anchors,
    build_assigner,
    build_grid,
    build_postprocess_params,
    build_tanet_from_config,
    build_targets,
    collate_samples,
    fine_targets,
    predict,
    prepare_sample,
)
from models.tanet.attention import StackedTripleAttention
from models.tanet.heads import AnchorHead
from models.tanet.loss import add_sin_difference, smooth_l1
from models.tanet.scatter import PillarScatter
from runtime.box_coding import decode_boxes, direction_target, encode_boxes
from runtime.iou import iou_bev

SMALL = TANetArch.small(16)
#: Direction coding of the tests (the post-processing parameters are not in TANetPedConfig yet).
POST_KW = dict(pre_nms_top_k=200, max_detections=50, dir_offset=0.0, num_dir_bins=2)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def cfg() -> TANetPedConfig:
    return TANetPedConfig()


def _person_scene(rng: np.random.Generator, people: List[Tuple[float, float, float]], floor_half: float,
                  n_floor: int = 1500, n_person: int = 300) -> Tuple[np.ndarray, np.ndarray]:
    """Points inside person-sized boxes standing on the floor (z = -0.5) plus floor points; boxes ``(M, 7)``."""
    l, w, h, floor = 0.5, 0.6, 1.7, -0.5
    pts, boxes = [], []
    for x, y, yaw in people:
        u = rng.uniform(-0.5, 0.5, (n_person, 3)) * [l, w, h]
        c, s = np.cos(yaw), np.sin(yaw)
        pts.append(np.stack([x + c * u[:, 0] - s * u[:, 1], y + s * u[:, 0] + c * u[:, 1], floor + h / 2 + u[:, 2],
                             rng.uniform(0, 1, n_person)], axis=1))
        boxes.append([x, y, floor + h / 2, l, w, h, yaw])
    xy = rng.uniform(-floor_half, floor_half, (n_floor, 2))
    pts.append(np.column_stack([xy, np.full(n_floor, floor + 0.02), rng.uniform(0, 1, n_floor)]))
    return np.concatenate(pts).astype(np.float32), np.asarray(boxes, dtype=np.float64)


def _random_pillars(rng: np.random.Generator, P: int, T: int, nx: int, ny: int, batch: int = 1
                    ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random decorated pillars (features, mask, means, coords) with unique cells per sample."""
    feats = torch.from_numpy(rng.normal(size=(P, T, 10)).astype(np.float32))
    counts = rng.integers(1, T + 1, P)
    mask = torch.from_numpy(np.arange(T)[None, :] < counts[:, None])
    feats[~mask] = 0.0
    means = torch.from_numpy(rng.normal(size=(P, 3)).astype(np.float32))
    b = np.sort(rng.integers(0, batch, P))
    cells = np.concatenate([rng.choice(nx * ny, (b == k).sum(), replace=False) for k in range(batch)])
    coords = torch.from_numpy(np.stack([b, cells // nx, cells % nx], axis=1).astype(np.int64))
    return feats, mask, means, coords


# ------------------------------------------------------------------------------------------------ network


def test_forward_shapes_and_anchor_count_100x100(cfg: TANetPedConfig) -> None:
    grid = build_grid(cfg)
    assert (grid.nx, grid.ny) == (100, 100)
    model = build_tanet_from_config(cfg, SMALL).eval()
    anchors = build_anchors(cfg, SMALL)
    R = len(cfg.anchor.rotations)
    A = 100 * 100 * R
    assert anchors.shape == (A, 7)
    f, m, mu, c = _random_pillars(np.random.default_rng(0), 300, cfg.max_points_per_pillar, 100, 100, batch=2)
    with torch.no_grad():
        out = model(f, m, mu, c, 2)
    assert set(out) == set(OUTPUT_NAMES)
    for k in ("cls", "cls_fine"):
        assert out[k].shape == (2, A)
    for k in ("box", "box_fine"):
        assert out[k].shape == (2, A, 7)
    for k in ("dir", "dir_fine"):
        assert out[k].shape == (2, A, SMALL.num_dir_bins)
    assert all(torch.isfinite(v).all() for v in out.values())
    # The export boundary returns the same tensors as a tuple in OUTPUT_NAMES order.
    with torch.no_grad():
        tup = TANetPedExport(model, batch_size=2)(f, m, mu, c)
    for name, t in zip(OUTPUT_NAMES, tup):
        torch.testing.assert_close(t, out[name])


def test_export_boundary_runs_in_onnxruntime() -> None:
    """The tensor-in / tuple-out wrapper exports (ONNX opset 18, dynamic pillar count) and matches torch."""
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    import io
    import warnings

    model = TANetPed(nx=16, ny=16, num_points=20, num_anchors=2, arch=TANetArch.small(8)).eval()
    wrapper = TANetPedExport(model, batch_size=1).eval()
    names = ["features", "mask", "means", "coords"]
    f, m, mu, c = _random_pillars(np.random.default_rng(6), 40, 20, 16, 16)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(wrapper, (f, m, mu, c), buf, input_names=names, output_names=list(OUTPUT_NAMES),
                          opset_version=18, dynamo=False, dynamic_axes={k: {0: "P"} for k in names})
    session = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
    for P in (40, 23):  # the traced pillar count and another one
        inputs = [t[:P] for t in (f, m, mu, c)]
        got = session.run(None, {k: t.numpy() for k, t in zip(names, inputs)})
        with torch.no_grad():
            ref = wrapper(*inputs)
        for g, r in zip(got, ref):
            np.testing.assert_allclose(g, r.numpy(), atol=1e-5)


def test_grid_must_match_backbone_stride() -> None:
    with pytest.raises(ValueError, match="divisible"):
        TANetPed(nx=102, ny=100, num_points=10, num_anchors=2, arch=SMALL)


def _anchor_major(conv_out: torch.Tensor, per_anchor: int) -> torch.Tensor:
    """Reference layout: ``(B, R * K, H, W)`` conv output -> ``(B, H * W * R, K)``, anchor ``(iy * W + ix) * R + r``."""
    return conv_out.permute(0, 2, 3, 1).reshape(conv_out.shape[0], -1, per_anchor)


def test_head_order_matches_make_anchors(cfg: TANetPedConfig) -> None:
    """Channel r of cell (iy, ix) lands at flat index (iy * nx + ix) * R + r, where make_anchors puts that anchor."""
    R, ny, nx = 2, 100, 100
    iy, ix, r = np.meshgrid(np.arange(ny), np.arange(nx), np.arange(R), indexing="ij")
    code = torch.from_numpy((iy * 10_000 + ix * 10 + r).astype(np.float64))  # (ny, nx, R)
    # A head whose cls channel r copies input channel r (and box / dir read nothing) emits the code as it is.
    head = AnchorHead(R, R, 2, 0.01).double()
    with torch.no_grad():
        head.conv.weight.zero_()
        head.conv.bias.zero_()
        head.conv.weight[:R, :, 0, 0] = torch.eye(R, dtype=torch.float64)
        flat = head(code.permute(2, 0, 1).unsqueeze(0))["cls"][0].numpy()  # input (1, R, ny, nx)
    anchors = build_anchors(cfg, SMALL)
    k = np.arange(len(flat))
    got_iy, got_ix, got_r = flat // 10_000, (flat // 10) % 1000, flat % 10
    np.testing.assert_array_equal(k, (got_iy * nx + got_ix) * R + got_r)
    np.testing.assert_allclose(anchors[:, 0], -10 + (got_ix + 0.5) * 0.2, atol=1e-5)
    np.testing.assert_allclose(anchors[:, 1], -10 + (got_iy + 0.5) * 0.2, atol=1e-5)
    np.testing.assert_allclose(anchors[:, 6], np.asarray(cfg.anchor.rotations)[got_r.astype(int)], atol=1e-6)


@pytest.mark.parametrize("channels_last", [False, True])
def test_head_is_a_1x1_conv_in_anchor_major_order(channels_last: bool) -> None:
    """The head's matrix product equals its weights applied as a 1x1 conv, split and laid out anchor-major."""
    torch.manual_seed(0)
    head = AnchorHead(12, 2, 2, 0.01)
    x = torch.randn(2, 12, 6, 5)
    ref = torch.nn.functional.conv2d(x, head.conv.weight, head.conv.bias)  # (2, 2 * (1 + 7 + 2), 6, 5)
    if channels_last:
        head = head.to(memory_format=torch.channels_last)
        x = x.contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        out = head(x)
    cls, box, dir_ = torch.split(ref, [2, 14, 4], dim=1)
    torch.testing.assert_close(out["cls"], _anchor_major(cls, 1)[..., 0])
    torch.testing.assert_close(out["box"], _anchor_major(box, 7))
    torch.testing.assert_close(out["dir"], _anchor_major(dir_, 2))


def test_bf16_autocast_runs_only_the_2d_part_in_bf16() -> None:
    """Under CPU bfloat16 autocast (``trainer.cpu_bf16``) the pillar net computes in float32, the 2D part in
    bfloat16, and every output is float32."""
    model = TANetPed(nx=16, ny=16, num_points=20, num_anchors=2, arch=TANetArch.small(8)).eval()
    f, m, mu, c = _random_pillars(np.random.default_rng(3), 40, 20, 16, 16)
    dtypes = {}

    def record(name: str):  # type: ignore[no-untyped-def]
        def hook(mod, inp, out):  # type: ignore[no-untyped-def]
            first = out[0] if isinstance(out, tuple) else out["cls"] if isinstance(out, dict) else out
            dtypes[name] = first.dtype
        return hook

    for name in ("pillar_net", "backbone", "coarse_head", "fine_head"):
        getattr(model, name).register_forward_hook(record(name))
    with torch.no_grad():
        ref = model(f, m, mu, c, 1)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(f, m, mu, c, 1)
    assert dtypes == {"pillar_net": torch.float32, "backbone": torch.bfloat16, "coarse_head": torch.bfloat16,
                      "fine_head": torch.bfloat16}
    for k in OUTPUT_NAMES:
        assert out[k].dtype == torch.float32
        # the same function to bfloat16's precision (8 mantissa bits through the 2D part)
        torch.testing.assert_close(out[k], ref[k], atol=0.1, rtol=0.05)


def test_scatter_places_pillars_and_ignores_empty_ones() -> None:
    scatter = PillarScatter(nx=5, ny=4)
    feats = torch.tensor([[1.0, 2.0], [3.0, 4.0], [0.0, 0.0]])
    coords = torch.tensor([[0, 1, 2], [1, 3, 4], [0, 1, 2]])  # the third: an empty (padded) pillar on a used cell
    canvas = scatter(feats, coords, batch_size=2)
    assert canvas.shape == (2, 2, 4, 5)
    assert canvas[0, :, 1, 2].tolist() == [1.0, 2.0]
    assert canvas[1, :, 3, 4].tolist() == [3.0, 4.0]
    assert canvas.abs().sum() == 10.0


@pytest.mark.parametrize("train", [False, True])
def test_padding_never_changes_the_output(train: bool) -> None:
    """Garbage (NaN included) in padded slots and extra empty pillars change nothing, in eval and train mode."""
    rng = np.random.default_rng(1)
    T = 20
    net = StackedTripleAttention(10, 16, 16, num_points=T, reduction=4, bn_eps=1e-3, bn_momentum=0.01)
    net.train(train)
    f, m, mu, _ = _random_pillars(rng, 50, T, 10, 10)
    ref = net(f, m, mu)
    garbage = rng.normal(0, 1e3, size=(int((~m).sum()), 10)).astype(np.float32)
    garbage[rng.uniform(size=garbage.shape) < 0.1] = np.nan
    dirty = f.clone()
    dirty[~m] = torch.from_numpy(garbage)
    # ... plus 7 fully padded pillars at the end (an exporter's fixed-size input).
    pad_f = torch.full((7, T, 10), 5.0)
    f2 = torch.cat([dirty, pad_f])
    m2 = torch.cat([m, torch.zeros(7, T, dtype=torch.bool)])
    mu2 = torch.cat([mu, torch.ones(7, 3)])
    out = net(f2, m2, mu2)
    torch.testing.assert_close(out[:50], ref)
    assert torch.equal(out[50:], torch.zeros_like(out[50:]))
    if not train:
        # Whole detector too: the padded pillars scatter zeros onto cell (0, 0, 0).
        model = TANetPed(nx=8, ny=8, num_points=T, num_anchors=2, arch=SMALL).eval()
        f, m, mu, c = _random_pillars(rng, 30, T, 8, 8)
        c2 = torch.cat([c, torch.zeros(7, 3, dtype=torch.long)])
        with torch.no_grad():
            a = model(f, m, mu, c, 1)
            b = model(torch.cat([f, pad_f]), torch.cat([m, torch.zeros(7, T, dtype=torch.bool)]),
                      torch.cat([mu, torch.ones(7, 3)]), c2, 1)
        for k in OUTPUT_NAMES:
            torch.testing.assert_close(a[k], b[k])


def test_collate_prepends_batch_index(cfg: TANetPedConfig) -> None:
    grid = build_grid(cfg)
    rng = np.random.default_rng(2)
    s1 = prepare_sample(_person_scene(rng, [(1.0, 2.0, 0.0)], 5.0)[0], grid)
    s2 = prepare_sample(_person_scene(rng, [(-3.0, 1.0, 0.0)], 5.0)[0], grid)
    batch = collate_samples([s1, s2])
    n1, n2 = len(s1[0]), len(s2[0])
    assert batch.features.shape == (n1 + n2, cfg.max_points_per_pillar, 10)
    assert batch.coords.dtype == torch.int64 and batch.mask.dtype == torch.bool
    assert batch.coords[:n1, 0].eq(0).all() and batch.coords[n1:, 0].eq(1).all()
    np.testing.assert_array_equal(batch.coords[n1:, 1:].numpy(), s2[3])
    assert batch.batch_size == 2


# ---------------------------------------------------------------------------------------- target assignment


def _box(x: float, y: float, l: float = 0.8, w: float = 0.6, yaw: float = 0.0) -> List[float]:
    return [x, y, 0.365, l, w, 1.73, yaw]


def test_assignment_positive_negative_ignored() -> None:
    anchors = np.array([
        _box(0.0, 0.0),            # 0: identical to gt 0 -> positive
        _box(0.0, 0.3),            # 1: IoU(0.6x0.8 shifted by 0.3 across w=0.6) = 0.3/0.9 = 0.333 -> negative
        _box(0.2, 0.0),            # 2: IoU 0.6/1.0 = 0.6 -> positive
        _box(0.0, 0.24),           # 3: IoU 0.36/0.84 = 0.43 -> ignored (between thresholds)
        _box(5.0, 5.0),            # 4: far away -> negative
        _box(3.0, 0.3),            # 5: best anchor of gt 1 (IoU 0.33 < 0.5) -> forced positive
        _box(8.0, 0.0),            # 6: on an ignore box -> ignored although its IoU with pedestrians is 0
        _box(8.0, 0.4),            # 7: IoU 0.2/1.0 = 0.2 with the ignore box -> stays negative
    ])
    gt = np.array([_box(0.0, 0.0), _box(8.0, 0.0), _box(3.0, 0.0, yaw=np.pi)])
    ignore = np.array([False, True, False])
    t = assign_targets(anchors, gt, ignore, 0.5, 0.35, dir_offset=0.0, num_dir_bins=2)
    np.testing.assert_array_equal(t.labels, [1, 0, 1, -1, 0, 1, -1, 0])
    np.testing.assert_array_equal(t.matched_gt, [0, -1, 0, -1, -1, 2, -1, -1])
    np.testing.assert_allclose(t.box_targets[0], 0.0, atol=1e-7)
    np.testing.assert_allclose(t.box_targets[2], encode_boxes(gt[0], anchors[2]), atol=1e-6)
    np.testing.assert_allclose(t.box_targets[5], encode_boxes(gt[2], anchors[5]), atol=1e-6)
    assert t.box_targets[5, 6] == pytest.approx(np.pi, abs=1e-6)
    np.testing.assert_array_equal(t.dir_targets[[0, 2, 5]], [0, 0, direction_target(np.pi, 0.0, 2)])
    assert not t.box_targets[t.labels != 1].any() and not t.dir_targets[t.labels != 1].any()
    # The hand-computed IoUs above are what iou_bev says.
    np.testing.assert_allclose(iou_bev(anchors[[1, 2, 3]], gt[:1])[:, 0], [0.3 / 0.9, 0.6, 0.36 / 0.84], atol=1e-9)


def test_assignment_without_pedestrians() -> None:
    anchors = np.array([_box(0.0, 0.0), _box(1.0, 0.0)])
    t = assign_targets(anchors, np.zeros((0, 7)), None, 0.5, 0.35, 0.0, 2)
    np.testing.assert_array_equal(t.labels, [0, 0])
    t = assign_targets(anchors, np.array([_box(0.0, 0.0)]), np.array([True]), 0.5, 0.35, 0.0, 2)
    np.testing.assert_array_equal(t.labels, [-1, 0])
    np.testing.assert_array_equal(t.matched_gt, [-1, -1])


def test_fine_targets_use_the_coarse_boxes_as_anchors() -> None:
    assigner = TargetAssigner(0.5, 0.35, 0.0, 2)
    anchors = np.array([_box(0.0, 0.0), _box(2.0, 0.0), _box(5.0, 5.0)], dtype=np.float32)
    gt = np.array([_box(2.1, 0.05, l=0.5, w=0.5, yaw=0.2)])
    # Zero coarse residuals: FR targets = CR targets.
    zero = fine_targets(assigner, np.zeros((3, 7), np.float32), anchors, gt)
    coarse = assigner.assign(anchors, gt)
    np.testing.assert_array_equal(zero.labels, coarse.labels)
    np.testing.assert_allclose(zero.box_targets, coarse.box_targets, atol=1e-6)
    # Coarse residuals that put anchor 1 exactly on the box: FR target ~0, anchor 0 moved onto it -> positive.
    deltas = np.zeros((3, 7), np.float32)
    deltas[1] = encode_boxes(gt[0], anchors[1])
    deltas[0] = encode_boxes(np.array(_box(2.1, 0.1, l=0.5, w=0.5, yaw=0.2)), anchors[0])
    deltas[2, 3] = 1e4  # overflows to inf when decoded -> ignored
    ft = fine_targets(assigner, deltas, anchors, gt)
    np.testing.assert_array_equal(ft.labels, [1, 1, -1])
    np.testing.assert_allclose(ft.box_targets[1], 0.0, atol=1e-5)
    boxes0 = decode_boxes(deltas[0], anchors[0])
    np.testing.assert_allclose(ft.box_targets[0], encode_boxes(gt[0], boxes0), atol=1e-5)


# -------------------------------------------------------------------------------------------------- loss


def _targets_for(preds: dict, anchors: np.ndarray, gts: List[np.ndarray], assigner: TargetAssigner) -> dict:
    return build_targets(assigner, anchors, preds["box"], gts, [None] * len(gts))


def test_loss_is_finite_positive_and_zero_at_the_targets(cfg: TANetPedConfig) -> None:
    torch.manual_seed(0)
    model = TANetPed(nx=100, ny=100, num_points=cfg.max_points_per_pillar, num_anchors=2, arch=SMALL).eval()
    anchors = build_anchors(cfg, SMALL)
    assigner = build_assigner(cfg, build_postprocess_params(cfg, **POST_KW))
    rng = np.random.default_rng(3)
    pts, gt = _person_scene(rng, [(2.0, 1.0, 0.4), (-3.0, -4.0, 2.0)], 9.0)
    batch = collate_samples([prepare_sample(pts, build_grid(cfg))])
    with torch.no_grad():
        preds = model(*batch.as_args())
    targets = _targets_for(preds, anchors, [gt], assigner)
    assert targets["labels"].shape == (1, len(anchors)) and targets["box_fine"].shape == (1, len(anchors), 7)
    assert (targets["labels"] == 1).sum() >= 2 and (targets["labels_fine"] == 1).sum() >= 2
    loss = TANetLoss()
    out = loss(preds, targets)
    assert all(torch.isfinite(v) for v in out.values())
    for k in ("loss", "cls", "box", "dir", "cls_fine", "box_fine", "dir_fine"):
        assert out[k] > 0, k
    # Predictions equal to the targets: regression terms vanish, confident correct logits make cls and dir tiny.
    perfect = {}
    for sfx in ("", "_fine"):
        lab = targets[f"labels{sfx}"]
        perfect[f"box{sfx}"] = targets[f"box{sfx}"].clone()
        perfect[f"cls{sfx}"] = torch.where(lab == 1, 20.0, -20.0)
        perfect[f"dir{sfx}"] = torch.nn.functional.one_hot(targets[f"dir{sfx}"], 2).float() * 40.0 - 20.0
    out = loss(perfect, targets)
    assert out["box"] == 0.0 and out["box_fine"] == 0.0
    assert out["loss"] < 1e-6
    # Total = CR + lambda * FR.
    lam = TANetLoss(fine_weight=3.0)(preds, targets)
    assert lam["loss"].item() == pytest.approx((lam["loss_cr"] + 3.0 * lam["loss_fr"]).item(), rel=1e-6)


def test_sin_difference_makes_opposite_headings_equal() -> None:
    pred = torch.tensor([[0.0, 0, 0, 0, 0, 0, 0.3]])
    for target_yaw in (0.3, 0.3 + np.pi, 0.3 - np.pi):
        p, t = add_sin_difference(pred, torch.tensor([[0.0, 0, 0, 0, 0, 0, target_yaw]]))
        assert smooth_l1(p - t, 3.0).sum().item() == pytest.approx(0.0, abs=1e-6)
    p, t = add_sin_difference(pred, torch.tensor([[0.0, 0, 0, 0, 0, 0, 0.3 + np.pi / 2]]))
    assert (p - t)[0, 6].item() == pytest.approx(np.sin(-np.pi / 2), abs=1e-6)
    # smooth-L1 with sigma 3: quadratic below 1/9, linear above.
    d = torch.tensor([0.05, 1.0])
    np.testing.assert_allclose(smooth_l1(d, 3.0).numpy(), [0.5 * 0.05 ** 2 * 9, 1.0 - 0.5 / 9], rtol=1e-6)


def test_thirty_adam_steps_halve_the_loss(cfg: TANetPedConfig) -> None:
    """Acceptance criterion: 30 Adam steps on a fixed tiny synthetic batch at least halve the total loss."""
    torch.manual_seed(0)
    rng = np.random.default_rng(4)
    grid = build_grid(cfg)
    anchors = build_anchors(cfg, SMALL)
    assigner = build_assigner(cfg, build_postprocess_params(cfg, **POST_KW))
    scenes = [_person_scene(rng, [(1.5, 1.0, 0.3), (-2.0, 1.5, 1.9), (0.5, -2.0, -2.5)], 4.0, n_floor=1000),
              _person_scene(rng, [(2.0, 2.0, 0.0), (-1.5, -1.5, 3.0)], 4.0, n_floor=1000)]
    batch = collate_samples([prepare_sample(p, grid) for p, _ in scenes])
    gts = [g for _, g in scenes]
    model = build_tanet_from_config(cfg, SMALL).train()
    loss_fn = TANetLoss()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(30):
        preds = model(*batch.as_args())
        out = loss_fn(preds, _targets_for(preds, anchors, gts, assigner))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(out["loss"].item())
    assert np.isfinite(losses).all()
    assert losses[-1] <= 0.5 * losses[0], losses


# ------------------------------------------------------------------------------------ inference end to end


def test_predict_decodes_fine_against_coarse_boxes(cfg: TANetPedConfig) -> None:
    anchors = build_anchors(cfg, SMALL)
    A = len(anchors)
    post = build_postprocess_params(cfg, **POST_KW)
    preds = {k: torch.zeros(1, A, *s) for k, s in (("box", (7,)), ("box_fine", (7,)), ("dir_fine", (2,)))}
    preds["cls_fine"] = torch.full((1, A), -10.0)
    target = np.array(_box(1.1, -2.3, l=0.5, w=0.5, yaw=0.1), dtype=np.float32)
    k = int(np.argmin(np.hypot(anchors[:, 0] - 1.1, anchors[:, 1] + 2.3) + 10 * (anchors[:, 6] != 0)))
    coarse = np.array(_box(1.12, -2.28, l=0.6, w=0.55, yaw=0.05), dtype=np.float32)
    preds["box"][0, k] = torch.from_numpy(encode_boxes(coarse, anchors[k]))
    preds["box_fine"][0, k] = torch.from_numpy(encode_boxes(target, decode_boxes(preds["box"][0, k].numpy(),
                                                                                  anchors[k])))
    preds["cls_fine"][0, k] = 5.0
    preds["dir_fine"][0, k] = torch.tensor([3.0, -3.0])
    (boxes, scores), = predict(preds, anchors, post)
    assert boxes.shape == (1, 7) and scores[0] == pytest.approx(1 / (1 + np.exp(-5.0)), rel=1e-6)
    np.testing.assert_allclose(boxes[0], target, atol=1e-5)


def test_forward_on_a_65k_point_sweep_default_widths(cfg: TANetPedConfig) -> None:
    rng = np.random.default_rng(5)
    n = 65_536
    r = np.abs(rng.normal(0.0, 5.0, n)) + 0.5
    az = rng.uniform(-np.pi, np.pi, n)
    pts = np.column_stack([r * np.cos(az), r * np.sin(az), rng.uniform(-0.55, 2.0, n), rng.uniform(0, 1, n)])
    grid = build_grid(cfg)
    batch = collate_samples([prepare_sample(pts.astype(np.float32), grid)])
    assert 1000 < batch.batch_size * len(batch.features) <= cfg.max_pillars
    model = build_tanet_from_config(cfg).eval()
    with torch.no_grad():
        preds = model(*batch.as_args())
    assert preds["cls_fine"].shape == (1, 100 * 100 * len(cfg.anchor.rotations))
    assert all(torch.isfinite(v).all() for v in preds.values())
    dets = predict(preds, build_anchors(cfg), build_postprocess_params(cfg, **POST_KW))
    assert len(dets) == 1 and dets[0][0].shape[1] == 7


def test_forced_anchors_do_not_depend_on_rounding() -> None:
    """Two anchors placed symmetrically about a box tie for its best anchor: both are forced positives, and a
    1e-12 m shift of the box (a rounding-sized change of the IoUs) changes nothing (issue 19)."""
    anchors = np.array([[-0.2, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0], [0.2, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0],
                        [3.0, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0]])
    gt = np.array([[0.0, 0.0, 0.0, 0.6, 0.6, 1.7, 0.0]])
    for dx in (0.0, 1e-12, -1e-12):
        t = assign_targets(anchors, gt + [dx, 0, 0, 0, 0, 0, 0], None, 0.9, 0.2, 0.0, 2)
        assert t.labels.tolist() == [1, 1, 0], dx


def _dense_assign(anchors: np.ndarray, gt: np.ndarray, ignore: np.ndarray, hi: float, lo: float) -> np.ndarray:
    """The assignment rule (module docstring of models.tanet.targets) on the full ``(A, M)`` IoU matrix."""
    care, ign = gt[~ignore], gt[ignore]
    labels = np.zeros(len(anchors), np.int64)
    if len(care):
        iou = iou_bev(anchors, care)
        best = iou.max(axis=1)
        labels[:] = -1
        labels[best < lo] = 0
        pos = best >= hi
        col = iou.max(axis=0)
        pos |= ((iou >= col[None] - 1e-9) & (col[None] > 0)).any(axis=1)
        labels[pos] = 1
    if len(ign):
        labels[iou_bev(anchors, ign).max(axis=1) >= lo] = -1
    return labels


@pytest.mark.parametrize("seed", range(4))
def test_pruned_assignment_equals_the_dense_rule(cfg: TANetPedConfig, seed: int) -> None:
    """assign_targets computes IoUs only for the anchors near a box; on the real 20 000 anchors of the 100 x 100
    grid, for crowds with ignore boxes, overlapping and off-grid boxes, and for FR's moved coarse boxes, the labels
    are those of the dense rule."""
    rng = np.random.default_rng(seed)
    anchors = build_anchors(cfg).astype(np.float64)
    m = int(rng.integers(1, 25))
    gt = np.column_stack([rng.uniform(-11, 11, (m, 2)), rng.uniform(-0.5, 0.5, m), rng.uniform(0.2, 1.3, (m, 2)),
                          rng.uniform(1.0, 2.0, m), rng.uniform(-np.pi, np.pi, m)])
    gt[m // 2:, :2] = gt[0, :2] + rng.normal(0, 0.3, (m - m // 2, 2))  # a crowd around box 0
    ignore = rng.random(m) < 0.25
    moved = anchors + np.column_stack([rng.normal(0, 0.3, (len(anchors), 2)), np.zeros((len(anchors), 5))])
    for a in (anchors, moved):
        for hi, lo in ((0.5, 0.35), (0.35, 0.2), (0.0, 0.0)):
            t = assign_targets(a, gt, ignore, hi, lo, 0.0, 2)
            np.testing.assert_array_equal(t.labels, _dense_assign(a, gt, ignore, hi, lo))
            assert (t.matched_gt[t.labels == 1] >= 0).all() and (t.matched_gt[t.labels != 1] == -1).all()
