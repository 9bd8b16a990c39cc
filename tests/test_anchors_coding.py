"""Anchors (runtime.anchors) and box coding / direction bins (runtime.box_coding)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from configs.schema import TANetPedConfig
from runtime.anchors import AnchorSpec, make_anchors
from runtime.box_coding import apply_direction, decode_boxes, direction_target, encode_boxes
from runtime.boxes import limit_period
from runtime.voxelize import PillarGrid, pillar_centres, voxelize

CFG = TANetPedConfig()
GRID = PillarGrid(tuple(CFG.voxel_size), tuple(CFG.point_cloud_range), CFG.max_points_per_pillar, CFG.max_pillars,
                  CFG.point_sampling)
SPEC = AnchorSpec((CFG.anchor.l, CFG.anchor.w, CFG.anchor.h), tuple(CFG.anchor.rotations), CFG.anchor_z_centre)


# ---------------------------------------------------------------------------------------------- anchors


@pytest.mark.parametrize("stride", [1, 2, 4])
def test_anchor_count_and_shape(stride: int) -> None:
    a = make_anchors(GRID, SPEC, stride)
    assert a.shape == (100 // stride, 100 // stride, 2, 7) and a.dtype == np.float32
    assert a.reshape(-1, 7).shape[0] == (100 // stride) ** 2 * 2


def test_stride_must_divide_the_grid() -> None:
    with pytest.raises(ValueError, match="divide"):
        make_anchors(GRID, SPEC, 3)


@pytest.mark.parametrize("stride", [1, 2])
def test_anchor_centres(stride: int) -> None:
    a = make_anchors(GRID, SPEC, stride)
    step = 0.2 * stride
    j, i = np.meshgrid(np.arange(a.shape[0]), np.arange(a.shape[1]), indexing="ij")
    for r in range(2):
        np.testing.assert_allclose(a[..., r, 0], -10 + (i + 0.5) * step, atol=1e-5)
        np.testing.assert_allclose(a[..., r, 1], -10 + (j + 0.5) * step, atol=1e-5)
    np.testing.assert_allclose(a[0, 0, 0, :2], [-10 + step / 2] * 2, atol=1e-6)
    np.testing.assert_allclose(a[-1, -1, 0, :2], [10 - step / 2] * 2, atol=1e-6)


def test_anchor_rows_match_pillar_coords() -> None:
    """anchors[iy, ix] (stride 1) sits at the centre of the pillar with coords (iy, ix)."""
    pts = np.array([[3.33, -7.71, 0.0, 1.0], [-9.95, 9.95, 1.0, 1.0]], np.float32)
    p = voxelize(pts, GRID)
    a = make_anchors(GRID, SPEC, 1)
    for (iy, ix), c in zip(p.coords, pillar_centres(p, GRID)):
        np.testing.assert_allclose(a[iy, ix, 0, :2], c[:2], atol=1e-5)


def test_anchor_z_size_and_rotations() -> None:
    a = make_anchors(GRID, SPEC, 2)
    assert CFG.floor_z == -0.5
    np.testing.assert_allclose(a[..., 2], -0.5 + 1.73 / 2, atol=1e-6)  # 0.365: standing on the floor
    np.testing.assert_allclose(a[..., 2] - a[..., 5] / 2, -0.5, atol=1e-6)  # bottom on the floor
    np.testing.assert_allclose(a[..., 3:6], np.broadcast_to([0.8, 0.6, 1.73], a.shape[:-1] + (3,)), atol=1e-6)
    np.testing.assert_array_equal(a[..., 0, 6], 0.0)
    np.testing.assert_allclose(a[..., 1, 6], np.pi / 2, atol=1e-6)


def test_anchor_spec_dict_round_trip_and_validation() -> None:
    d = json.loads(json.dumps(SPEC.to_dict()))
    assert AnchorSpec.from_dict(d) == SPEC
    with pytest.raises(ValueError, match="missing keys"):
        AnchorSpec.from_dict({"size_lwh": [1, 1, 1], "rotations": [0]})
    with pytest.raises(ValueError, match="positive"):
        AnchorSpec((0.8, 0.0, 1.73), (0.0,), 0.0)
    with pytest.raises(ValueError, match="rotation"):
        AnchorSpec((0.8, 0.6, 1.73), (), 0.0)


# ----------------------------------------------------------------------------------------------- coding


def _random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([
        rng.uniform(-10, 10, (n, 2)), rng.uniform(-1, 1.5, n), rng.uniform(0.2, 2.0, (n, 3)),
        rng.uniform(-np.pi, np.pi, n),
    ])


def test_round_trip() -> None:
    rng = np.random.default_rng(0)
    boxes, anchors = _random_boxes(rng, 500), _random_boxes(rng, 500)
    deltas = encode_boxes(boxes, anchors)
    assert deltas.shape == (500, 7) and deltas.dtype == np.float32
    back = decode_boxes(deltas, anchors)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, boxes, atol=1e-5, rtol=0)


def test_round_trip_any_leading_shape() -> None:
    rng = np.random.default_rng(1)
    boxes = _random_boxes(rng, 24).reshape(2, 3, 4, 7)
    anchors = _random_boxes(rng, 24).reshape(2, 3, 4, 7)
    back = decode_boxes(encode_boxes(boxes, anchors), anchors)
    assert back.shape == (2, 3, 4, 7)
    np.testing.assert_allclose(back, boxes, atol=1e-5, rtol=0)


def test_zero_deltas_give_the_anchor() -> None:
    anchors = make_anchors(GRID, SPEC, 2)
    np.testing.assert_array_equal(decode_boxes(np.zeros(anchors.shape), anchors), anchors)
    np.testing.assert_allclose(encode_boxes(anchors, anchors), 0.0, atol=0)


def test_encode_by_hand() -> None:
    """Pedestrian anchor: d_a = sqrt(0.8^2 + 0.6^2) = 1 m, h_a = 1.73 m."""
    anchor = np.array([[1.0, 2.0, 0.365, 0.8, 0.6, 1.73, 0.0]])
    box = np.array([[1.5, 1.0, 0.538, 1.6, 0.3, 1.73, 0.25]])
    np.testing.assert_allclose(encode_boxes(box, anchor), [[0.5, -1.0, 0.1, np.log(2), np.log(0.5), 0.0, 0.25]],
                               atol=1e-6)


def test_coding_shape_errors() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        encode_boxes(np.zeros((3, 6)), np.zeros((3, 6)))


# -------------------------------------------------------------------------------------------- direction


def test_direction_target_by_hand() -> None:
    yaw = np.array([0.1, np.pi + 0.1, -0.1, 0.0, np.pi, 3 * np.pi + 0.1])
    np.testing.assert_array_equal(direction_target(yaw), [0, 1, 1, 0, 1, 1])
    # dir_offset pi/4 (OpenPCDet's PointPillars): bin 0 is [pi/4, 5pi/4).
    yaw = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    np.testing.assert_array_equal(direction_target(yaw, dir_offset=np.pi / 4), [1, 0, 0, 1])
    np.testing.assert_array_equal(direction_target(np.array([0.1, 1.7, 3.2, 4.8]), num_bins=4), [0, 1, 2, 3])
    assert direction_target(np.zeros(3)).dtype == np.int64


@pytest.mark.parametrize("dir_offset, num_bins", [(0.0, 2), (np.pi / 4, 2), (0.3, 4)])
def test_apply_direction_fixes_flipped_headings(dir_offset: float, num_bins: int) -> None:
    rng = np.random.default_rng(2)
    truth = _random_boxes(rng, 300).astype(np.float32)
    labels = direction_target(truth[:, 6], dir_offset, num_bins)
    period = 2 * np.pi / num_bins
    # The regression can only be trusted modulo the bin width (for 2 bins: the heading flipped by pi).
    wrong = truth.copy()
    wrong[:, 6] += period * rng.integers(-3, 4, len(truth))
    fixed = apply_direction(wrong, labels, dir_offset, num_bins)
    assert fixed.dtype == np.float32
    err = limit_period(fixed[:, 6].astype(np.float64) - truth[:, 6])
    np.testing.assert_allclose(err, 0.0, atol=1e-5)
    assert np.all((fixed[:, 6] >= -np.float32(np.pi)) & (fixed[:, 6] < np.float32(np.pi)))
    np.testing.assert_array_equal(fixed[:, :6], truth[:, :6])
    np.testing.assert_array_equal(direction_target(fixed[:, 6], dir_offset, num_bins), labels)


def test_apply_direction_flips_by_pi() -> None:
    boxes = np.array([[0, 0, 0, 1, 1, 1, 0.3], [0, 0, 0, 1, 1, 1, 0.3]], np.float32)
    out = apply_direction(boxes, np.array([0, 1]))
    np.testing.assert_allclose(out[:, 6], [0.3, 0.3 - np.pi], atol=1e-6)


def test_apply_direction_wraps_in_float32() -> None:
    """A yaw a hair below pi must not come back as float32(pi) > pi."""
    boxes = np.array([[0, 0, 0, 1, 1, 1, np.pi - 1e-9]])
    out = apply_direction(boxes, np.array([1]))
    assert -np.float32(np.pi) <= out[0, 6] < np.float32(np.pi)


def test_apply_direction_validates_labels() -> None:
    with pytest.raises(ValueError, match="dir_labels"):
        apply_direction(np.zeros((2, 7)), np.array([0, 2]))
    with pytest.raises(ValueError, match="shape"):
        apply_direction(np.zeros((2, 7)), np.array([0]))
