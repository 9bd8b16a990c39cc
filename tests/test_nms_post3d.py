"""NMS (runtime.nms) against naive greedy references, and 3D post-processing (runtime.postprocess3d)."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.special import expit

from runtime.anchors import AnchorSpec, make_anchors
from runtime.box_coding import decode_boxes
from runtime.iou import iou_bev, pair_iou_bev
from runtime.nms import bev_overlaps, iou_2d_xyxy, nms_2d, nms_bev, vote_boxes
from runtime.postprocess3d import PostProcess3DParams, postprocess_3d
from runtime.voxelize import PillarGrid

# ------------------------------------------------------------------------------------------ references


def naive_nms(iou_of, n: int, scores: np.ndarray, thr: float, max_output: int | None = None) -> list[int]:
    """Textbook greedy NMS: visit by descending score (ties: lower index), keep unless IoU > thr with a kept."""
    order = sorted(range(n), key=lambda i: (-scores[i], i))
    kept: list[int] = []
    for i in order:
        if max_output is not None and len(kept) >= max_output:
            break
        if all(iou_of(i, k) <= thr for k in kept):
            kept.append(i)
    return kept


def _iou_2d_scalar(a: np.ndarray, b: np.ndarray) -> float:
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _clustered_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rotated boxes around a few centres, so that many pairs overlap at all IoU levels."""
    centres = rng.uniform(-3, 3, (4, 2))
    xy = centres[rng.integers(0, 4, n)] + rng.normal(0, 0.3, (n, 2))
    return np.column_stack([xy, rng.normal(0, 0.1, n), rng.uniform(0.4, 1.2, (n, 2)),
                            np.full(n, 1.7), rng.uniform(-np.pi, np.pi, n)])


def _boxes_2d(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(0, 200, (n, 2))
    wh = rng.uniform(10, 80, (n, 2))
    return np.column_stack([xy, xy + wh])


# -------------------------------------------------------------------------------------------------- NMS


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("thr", [0.0, 0.1, 0.5, 0.7])
def test_nms_bev_matches_naive(seed: int, thr: float) -> None:
    rng = np.random.default_rng(seed)
    boxes = _clustered_boxes(rng, 80)
    scores = rng.uniform(0, 1, 80)
    scores[:10] = scores[10:20]  # exact ties
    iou = iou_bev(boxes, boxes)
    expected = naive_nms(lambda i, k: iou[i, k], 80, scores, thr)
    got = nms_bev(boxes, scores, thr)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, expected)
    assert 1 < len(got) < 80 or thr == 0.0
    for m in (0, 1, 3, 1000):
        np.testing.assert_array_equal(nms_bev(boxes, scores, thr, max_output=m), expected[:m])


def _matrix_greedy_nms(boxes: np.ndarray, scores: np.ndarray, thr: float, limit: int) -> np.ndarray:
    """The previous nms_bev: the full score-ordered iou_bev matrix, each kept box kills the rows it overlaps."""
    order = np.argsort(-scores, kind="stable")
    iou = iou_bev(boxes[order], boxes[order])
    alive, kept = np.ones(len(boxes), bool), []
    for k in range(len(boxes)):
        if alive[k] and len(kept) < limit:
            kept.append(k)
            alive &= ~(iou[k] > thr)
    return order[np.asarray(kept, dtype=np.int64)]


@pytest.mark.parametrize("n", [5, 60, 65, 300, 1000])
def test_nms_bev_sparse_pairs_equal_the_full_matrix(n: int) -> None:
    rng = np.random.default_rng(n)
    boxes, scores = _clustered_boxes(rng, n), rng.uniform(0, 1, n)
    boxes[: n // 4, :2] = rng.uniform(-15, 15, (n // 4, 2))  # spread some far apart (the tree path culls them)
    scores[: n // 5] = scores[n // 5: 2 * (n // 5)]  # exact ties
    for thr in (0.0, 0.3, 0.5):
        for limit in (n, 100):
            np.testing.assert_array_equal(nms_bev(boxes, scores, thr, max_output=limit),
                                          _matrix_greedy_nms(boxes, scores, thr, limit))
    a, b = boxes[: n - 1], boxes[1:]
    # equal up to the last bit: the clipped polygons' zero padding (and so the shoelace sum) depends on the batch
    np.testing.assert_allclose(pair_iou_bev(a, b), np.diag(iou_bev(a, b)), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [40, 300])
def test_shared_overlaps_give_the_same_nms_and_votes(n: int) -> None:
    """nms_bev and vote_boxes with one bev_overlaps of the input (the post-processing's path) equal each computing
    its own pairs, whether or not the input is already in score order."""
    rng = np.random.default_rng(10 + n)
    boxes, scores = _clustered_boxes(rng, n), rng.uniform(0.05, 1, n)
    for order in (np.argsort(-scores, kind="stable"), rng.permutation(n)):
        b, s = boxes[order], scores[order]
        shared = bev_overlaps(b)
        for thr in (0.1, 0.3, 0.5):
            keep = nms_bev(b, s, thr, max_output=50)
            np.testing.assert_array_equal(nms_bev(b, s, thr, max_output=50, overlaps=shared), keep)
            np.testing.assert_allclose(vote_boxes(b, s, keep, 0.3, shared), vote_boxes(b, s, keep, 0.3),
                                       rtol=1e-12, atol=1e-12)


def test_nms_bev_identical_boxes_and_empty() -> None:
    box = np.array([[1.0, 2.0, 0.0, 0.8, 0.6, 1.7, 0.4]])
    boxes = np.repeat(box, 5, axis=0)
    np.testing.assert_array_equal(nms_bev(boxes, np.array([0.1, 0.9, 0.5, 0.9, 0.2]), 0.5), [1])
    np.testing.assert_array_equal(nms_bev(boxes, np.ones(5), 1.0), np.arange(5))  # IoU 1 is not > 1
    assert nms_bev(np.zeros((0, 7)), np.zeros(0), 0.5).shape == (0,)


def test_vote_boxes_by_hand() -> None:
    """A kept box is replaced by the score-weighted mean centre and size of the candidates overlapping it
    (IoU >= vote_iou, itself included); a candidate rotated by ~90 deg votes with its l and w exchanged."""
    kept = [0.0, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0]
    boxes = np.array([kept,
                      [0.1, 0.0, 0.2, 0.6, 0.8, 1.9, np.pi / 2 + 0.1],  # the same person seen from the other anchor
                      [0.0, 0.05, 0.0, 0.8, 0.6, 1.7, np.pi],            # opposite heading: same axes
                      [3.0, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0]])              # another person, kept on its own
    scores = np.array([0.9, 0.6, 0.3, 0.8])
    keep = nms_bev(boxes, scores, 0.3)
    np.testing.assert_array_equal(keep, [0, 3])  # both duplicates suppressed
    out = vote_boxes(boxes, scores, keep, 0.3)
    w = np.array([0.9, 0.6, 0.3]) / 1.8
    np.testing.assert_allclose(out[0, :3], w @ boxes[:3, :3])
    np.testing.assert_allclose(out[0, 3:6], [0.8, 0.6, w @ np.array([1.7, 1.9, 1.7])])  # l, w swapped back
    assert out[0, 6] == 0.0
    np.testing.assert_array_equal(out[1], boxes[3])  # no other candidate overlaps it
    # a high vote threshold: only near-identical candidates vote
    np.testing.assert_allclose(vote_boxes(boxes, scores, keep, 0.99), boxes[[0, 3]])
    assert vote_boxes(boxes, scores, np.zeros(0, np.int64), 0.3).shape == (0, 7)
    with pytest.raises(ValueError, match="vote_iou"):
        vote_boxes(boxes, scores, keep, 0.0)


def test_postprocess_votes_only_when_asked() -> None:
    cls_logits, box_deltas, dir_logits, anchors, idx = _scene()
    box_deltas[idx["duplicate"], 0] += 0.1  # the duplicate now lies 0.1 m further along x (still suppressed)
    plain = postprocess_3d(cls_logits, box_deltas, dir_logits, anchors, PARAMS)
    voted = postprocess_3d(cls_logits, box_deltas, dir_logits, anchors, _with(vote_iou=0.3))
    np.testing.assert_array_equal(plain[1], voted[1])  # the same boxes are kept, with the same scores
    np.testing.assert_array_equal(plain[0][:, 6], voted[0][:, 6])
    s_person, s_dup = 1 / (1 + np.exp(-3.0)), 1 / (1 + np.exp(-2.0))
    np.testing.assert_allclose(voted[0][0, 0], plain[0][0, 0] + 0.1 * s_dup / (s_person + s_dup), atol=1e-5)
    np.testing.assert_array_equal(voted[0][1:], plain[0][1:])  # nothing overlaps the far person


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("thr", [0.0, 0.3, 0.45, 0.8])
def test_nms_2d_matches_naive(seed: int, thr: float) -> None:
    rng = np.random.default_rng(seed)
    boxes = _boxes_2d(rng, 150)
    boxes[5] = boxes[6]  # a duplicate box
    scores = rng.uniform(0, 1, 150)
    scores[:10] = scores[10:20]
    expected = naive_nms(lambda i, k: _iou_2d_scalar(boxes[i], boxes[k]), 150, scores, thr)
    got = nms_2d(boxes, scores, thr)
    np.testing.assert_array_equal(got, expected)
    for m in (0, 2, 10_000):
        np.testing.assert_array_equal(nms_2d(boxes, scores, thr, max_output=m), expected[:m])


@pytest.mark.parametrize("seed", range(3))
def test_nms_2d_agrees_with_opencv(seed: int) -> None:
    """cv2.dnn.NMSBoxes (x, y, w, h) gives the same set on tie-free continuous data."""
    rng = np.random.default_rng(seed)
    boxes = _boxes_2d(rng, 200)
    scores = rng.uniform(0.01, 1, 200)
    xywh = np.column_stack([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]])
    ref = np.asarray(cv2.dnn.NMSBoxes(xywh.tolist(), scores.tolist(), 0.0, 0.45)).reshape(-1)
    np.testing.assert_array_equal(nms_2d(boxes, scores, 0.45), ref)


def test_iou_2d_by_hand_and_degenerate() -> None:
    a = np.array([[0, 0, 2, 2], [0, 0, 0, 0]], float)
    b = np.array([[1, 1, 3, 3], [0, 0, 0, 0]], float)
    np.testing.assert_allclose(iou_2d_xyxy(a, b), [[1 / 7, 0.0], [0.0, 0.0]])
    assert nms_2d(np.zeros((0, 4)), np.zeros(0), 0.5).shape == (0,)


def test_nms_argument_errors() -> None:
    with pytest.raises(ValueError, match="scores"):
        nms_bev(np.zeros((3, 7)), np.zeros(2), 0.5)
    with pytest.raises(ValueError, match="iou_threshold"):
        nms_2d(np.zeros((3, 4)), np.zeros(3), 1.5)
    with pytest.raises(ValueError, match="max_output"):
        nms_2d(np.zeros((3, 4)), np.zeros(3), 0.5, max_output=-1)


# ---------------------------------------------------------------------------------------- postprocess


GRID = PillarGrid((0.2, 0.2, 3.0), (-10.0, -10.0, -0.6, 10.0, 10.0, 2.4), 100, 12000, "first")
SPEC = AnchorSpec((0.8, 0.6, 1.73), (0.0, np.pi / 2), -0.5 + 1.73 / 2)
PARAMS = PostProcess3DParams(score_threshold=0.5, nms_iou=0.5, pre_nms_top_k=100, max_detections=50,
                             dir_offset=np.pi / 4, num_dir_bins=2, vote_iou=0.0, iou_alpha=0.0)


def _with(**changes: float) -> PostProcess3DParams:
    """PARAMS with some fields changed."""
    return PostProcess3DParams(**{**PARAMS.to_dict(), **changes})


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Hand-made head outputs on the stride-2 anchors: one strong person, a duplicate, a far one, a weak one."""
    anchors = make_anchors(GRID, SPEC, 2)  # (50, 50, 2, 7)
    flat = anchors.reshape(-1, 7)
    A = len(flat)
    logits = np.full(A, -10.0, np.float32)
    deltas = np.zeros((A, 7), np.float32)
    dirs = np.zeros((A, 2), np.float32)
    dirs[:, 0] = 1.0  # bin 0 everywhere unless set below
    idx = {
        "person": (25 * 50 + 30) * 2 + 0,     # row 25, column 30, yaw-0 anchor at (2.2, 0.2) (0.4 m cells)
        "duplicate": (25 * 50 + 31) * 2 + 0,  # the next anchor along x (0.4 m away), pulled onto the person
        "far": (5 * 50 + 5) * 2 + 1,          # (-7.8, -7.8), yaw-pi/2 anchor
        "weak": (40 * 50 + 40) * 2 + 0,       # sigmoid(-0.1) < 0.5
    }
    logits[idx["person"]], logits[idx["duplicate"]], logits[idx["far"]], logits[idx["weak"]] = 3.0, 2.0, 1.0, -0.1
    deltas[idx["person"]] = [0.1, -0.2, 0.05, np.log(1.1), 0.0, 0.0, 0.2]
    # Bins (dir_offset pi/4): 0 = [pi/4, 5pi/4), 1 = [-3pi/4, pi/4). The regressed yaw 0.2 lies in bin 1;
    # the classifier says bin 0, so the heading is flipped by pi.
    dirs[idx["person"]] = [2.0, -1.0]
    # duplicate: x_a + 0.4 + dx * 1.0 == person's x  ->  dx = 0.1 - 0.4
    deltas[idx["duplicate"]] = [0.1 - 0.4, -0.2, 0.05, np.log(1.1), 0.0, 0.0, 0.2]
    dirs[idx["duplicate"]] = [2.0, -1.0]
    return logits, deltas, dirs, flat, idx


def test_postprocess_hand_crafted() -> None:
    logits, deltas, dirs, anchors, idx = _scene()
    boxes, scores = postprocess_3d(logits, deltas, dirs, anchors, PARAMS)
    assert boxes.dtype == np.float32 and scores.dtype == np.float32 and boxes.shape == (2, 7)
    np.testing.assert_allclose(scores, expit([3.0, 1.0]), rtol=1e-6)
    a = anchors[idx["person"]]  # (2.2, 0.2, 0.365, 0.8, 0.6, 1.73, 0)
    np.testing.assert_allclose(a, [2.2, 0.2, 0.365, 0.8, 0.6, 1.73, 0.0], atol=1e-6)
    # d_a = 1 m: x += 0.1, y -= 0.2, z += 0.05 * 1.73, l *= 1.1; yaw 0.2 moved into bin 0: 0.2 + pi, wrapped.
    expected = [2.3, 0.0, 0.365 + 0.05 * 1.73, 0.88, 0.6, 1.73, 0.2 - np.pi]
    np.testing.assert_allclose(boxes[0], expected, atol=1e-5)
    far = anchors[idx["far"]]
    np.testing.assert_allclose(far[:2], [-7.8, -7.8], atol=1e-5)
    np.testing.assert_allclose(boxes[1], [-7.8, -7.8, 0.365, 0.8, 0.6, 1.73, np.pi / 2], atol=1e-5)


def test_postprocess_limits() -> None:
    logits, deltas, dirs, anchors, _ = _scene()
    one, s1 = postprocess_3d(logits, deltas, dirs, anchors, _with(max_detections=1))
    assert one.shape == (1, 7) and np.isclose(s1[0], expit(3.0))
    # top-k 2 keeps the person and its duplicate only; NMS then removes the duplicate.
    top2, _ = postprocess_3d(logits, deltas, dirs, anchors, _with(pre_nms_top_k=2))
    assert top2.shape == (1, 7)
    # No NMS (IoU threshold 1): the duplicate comes back, at the same place.
    all3, s3 = postprocess_3d(logits, deltas, dirs, anchors, _with(nms_iou=1.0))
    np.testing.assert_allclose(s3, expit([3.0, 2.0, 1.0]), rtol=1e-6)
    np.testing.assert_allclose(all3[1], all3[0], atol=1e-5)
    none, sn = postprocess_3d(logits, deltas, dirs, anchors, _with(max_detections=0))
    assert none.shape == (0, 7) and sn.shape == (0,)
    empty, se = postprocess_3d(np.full(len(anchors), -5.0), deltas, dirs, anchors, PARAMS)
    assert empty.shape == (0, 7) and se.shape == (0,) and empty.dtype == np.float32


def test_postprocess_without_direction_head_and_unflattened() -> None:
    logits, deltas, dirs, anchors, idx = _scene()
    boxes, _ = postprocess_3d(logits, deltas, None, anchors, PARAMS)
    np.testing.assert_allclose(boxes[0, 6], 0.2, atol=1e-6)  # only wrapped, no flip
    shaped = postprocess_3d(logits.reshape(50, 50, 2), deltas.reshape(50, 50, 2, 7), dirs.reshape(50, 50, 2, 2),
                            anchors.reshape(50, 50, 2, 7), PARAMS)
    flat = postprocess_3d(logits, deltas, dirs, anchors, PARAMS)
    for a, b in zip(shaped, flat):
        np.testing.assert_array_equal(a, b)


def test_postprocess_equals_decode_then_nms() -> None:
    """On random outputs: the same as thresholding, decoding and a naive NMS by hand."""
    rng = np.random.default_rng(0)
    anchors = make_anchors(GRID, SPEC, 2).reshape(-1, 7)
    logits = rng.normal(-4, 2, len(anchors)).astype(np.float32)
    deltas = rng.normal(0, 0.3, (len(anchors), 7)).astype(np.float32)
    params = _with(pre_nms_top_k=10_000, max_detections=10_000)
    boxes, scores = postprocess_3d(logits, deltas, None, anchors, params)
    s = expit(logits.astype(np.float64))
    cand = np.flatnonzero(s >= 0.5)
    dec = decode_boxes(deltas[cand], anchors[cand])
    iou = iou_bev(dec, dec)
    keep = naive_nms(lambda i, k: iou[i, k], len(cand), s[cand], 0.5)
    np.testing.assert_allclose(scores, s[cand][keep], rtol=1e-6)
    np.testing.assert_allclose(boxes[:, :6], dec[keep, :6], atol=1e-6)


def test_postprocess_drops_non_finite_and_checks_shapes() -> None:
    logits, deltas, dirs, anchors, idx = _scene()
    deltas[idx["person"], 3] = np.inf
    boxes, scores = postprocess_3d(logits, deltas, dirs, anchors, PARAMS)
    assert np.all(np.isfinite(boxes)) and np.isclose(scores[0], expit(2.0))  # the duplicate now wins
    with pytest.raises(ValueError, match="anchors"):
        postprocess_3d(logits[:-1], deltas, dirs, anchors, PARAMS)
    with pytest.raises(ValueError, match="dir_logits"):
        postprocess_3d(logits, deltas, dirs[:-1], anchors, PARAMS)


def test_params_dict_round_trip_and_validation() -> None:
    d = json.loads(json.dumps(PARAMS.to_dict()))
    assert PostProcess3DParams.from_dict(d) == PARAMS
    with pytest.raises(ValueError, match="missing keys"):
        PostProcess3DParams.from_dict({k: v for k, v in d.items() if k != "dir_offset"})
    with pytest.raises(ValueError, match="score_threshold"):
        PostProcess3DParams(**{**d, "score_threshold": 1.5})
    with pytest.raises(ValueError, match="pre_nms_top_k"):
        PostProcess3DParams(**{**d, "pre_nms_top_k": 0})
    with pytest.raises(ValueError, match="vote_iou"):
        PostProcess3DParams(**{**d, "vote_iou": -0.1})
    # metadata from before box voting: voting off
    legacy = PostProcess3DParams.from_dict({k: v for k, v in d.items() if k != "vote_iou"})
    assert legacy == _with(vote_iou=0.0)


@pytest.mark.parametrize("logit_mean", [-4.0, 0.0])
def test_decode_at_candidates_equals_decoding_every_anchor(logit_mean: float) -> None:
    """runtime.detector3d.decode_tanet_outputs decodes the coarse boxes at the candidates only; the result is the
    previous formulation's (all 20 000 coarse boxes decoded, then postprocess_3d) exactly."""
    from runtime.detector3d import decode_tanet_outputs

    grid = PillarGrid((0.2, 0.2, 3.0), (-10.0, -10.0, -0.6, 10.0, 10.0, 2.4), 100, 12000, "even")
    anchors = make_anchors(grid, AnchorSpec((0.8, 0.6, 1.73), (0.0, np.pi / 2), -0.1), stride=1).reshape(-1, 7)
    rng = np.random.default_rng(3)
    n = len(anchors)
    out = {"box": rng.normal(0, 0.1, (1, n, 7)).astype(np.float32),
           "cls_fine": rng.normal(logit_mean, 2.0, (1, n)).astype(np.float32),
           "box_fine": rng.normal(0, 0.1, (1, n, 7)).astype(np.float32),
           "dir_fine": rng.normal(0, 1, (1, n, 2)).astype(np.float32)}
    params = PostProcess3DParams(score_threshold=0.5, nms_iou=0.5, pre_nms_top_k=1000, max_detections=100,
                                 dir_offset=float(np.pi / 4), num_dir_bins=2, vote_iou=0.3, iou_alpha=0.0)
    coarse = decode_boxes(out["box"][0], anchors)
    ref = postprocess_3d(out["cls_fine"][0], out["box_fine"][0], out["dir_fine"][0], coarse, params)
    got = decode_tanet_outputs(out, anchors, params)
    assert len(ref[0]) > 10
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
