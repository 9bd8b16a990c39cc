"""Rotated-box overlaps (runtime.iou): hypothesis properties, a shapely oracle and hand-computed values."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.boxes import bev_corners, transform_boxes
from runtime.iou import (
    _pairwise_hull_area,
    bev_intersection_area,
    bev_near_rows,
    giou_3d,
    intersection_volume,
    iou_3d,
    iou_bev,
    overlaps_3d,
)
from runtime.transforms import make_se3, rot_z

PROPS = settings(max_examples=120, deadline=None)
TOL = 1e-9  # property tolerances: everything here is rounding error only
ORACLE_TOL = 1e-6

# ---------------------------------------------------------------------------------------------- strategies

_coord = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)
_z = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
_size = st.floats(0.05, 5.0, allow_nan=False, allow_infinity=False)
_yaw = st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False, allow_infinity=False)
_box = st.tuples(_coord, _coord, _z, _size, _size, _size, _yaw)


def _box_sets(min_size: int = 1, max_size: int = 6) -> st.SearchStrategy[np.ndarray]:
    """``(N, 7)`` arrays of boxes in a small area so that many pairs overlap."""
    return st.lists(_box, min_size=min_size, max_size=max_size).map(lambda rows: np.array(rows, dtype=np.float64))


_pairs = st.tuples(_box_sets(), _box_sets())
_motion = st.tuples(
    st.floats(-np.pi, np.pi), st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-5.0, 5.0)
)
_METRICS = [iou_bev, iou_3d, intersection_volume, giou_3d, bev_intersection_area]


# ---------------------------------------------------------------------------------------------- properties


@pytest.mark.parametrize("metric", _METRICS, ids=lambda f: f.__name__)
@PROPS
@given(pair=_pairs)
def test_symmetric(metric, pair: tuple[np.ndarray, np.ndarray]) -> None:
    """metric(a, b) == metric(b, a)^T."""
    a, b = pair
    ab, ba = metric(a, b), metric(b, a)
    assert ab.shape == (len(a), len(b))
    np.testing.assert_allclose(ab, ba.T, rtol=0, atol=TOL)


@PROPS
@given(boxes=_box_sets())
def test_self_overlap_is_one(boxes: np.ndarray) -> None:
    """Every box has IoU (BEV, 3D) and GIoU 1 with itself, and its full area / volume as intersection."""
    for metric in (iou_bev, iou_3d, giou_3d):
        np.testing.assert_allclose(np.diag(metric(boxes, boxes)), 1.0, rtol=0, atol=TOL)
    vol = np.prod(boxes[:, 3:6], axis=1)
    np.testing.assert_allclose(np.diag(intersection_volume(boxes, boxes)), vol, rtol=TOL, atol=0)
    np.testing.assert_allclose(np.diag(bev_intersection_area(boxes, boxes)), boxes[:, 3] * boxes[:, 4], rtol=TOL)


@pytest.mark.parametrize("metric", _METRICS, ids=lambda f: f.__name__)
@PROPS
@given(pair=_pairs, motion=_motion)
def test_invariant_under_common_rigid_motion(metric, pair: tuple[np.ndarray, np.ndarray], motion) -> None:
    """Moving both sets by the same rotation about z plus translation leaves every overlap unchanged."""
    a, b = pair
    angle, tx, ty, tz = motion
    T = make_se3(rot_z(angle), [tx, ty, tz])
    moved = metric(transform_boxes(T, a), transform_boxes(T, b))
    np.testing.assert_allclose(moved, metric(a, b), rtol=0, atol=TOL)


@PROPS
@given(pair=_pairs)
def test_ranges_and_bounds(pair: tuple[np.ndarray, np.ndarray]) -> None:
    """IoU in [0, 1], GIoU in [-1, 1] and <= IoU, intersections bounded by the smaller box."""
    a, b = pair
    ib, i3, g = iou_bev(a, b), iou_3d(a, b), giou_3d(a, b)
    assert np.all((ib >= 0) & (ib <= 1))
    assert np.all((i3 >= 0) & (i3 <= 1))
    assert np.all((g >= -1) & (g <= 1))
    assert np.all(g <= i3 + TOL)
    inter, va, vb = overlaps_3d(a, b)
    assert np.all(inter >= 0)
    assert np.all(inter <= np.minimum(va[:, None], vb[None, :]) * (1 + TOL))
    area = bev_intersection_area(a, b)
    aa, ab = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    assert np.all(area <= np.minimum(aa[:, None], ab[None, :]) * (1 + TOL))
    # The 3D intersection is the BEV intersection times a vertical overlap of at most the shorter height.
    h_min = np.minimum(a[:, 5][:, None], b[:, 5][None, :])
    assert np.all(inter <= area * h_min * (1 + TOL) + TOL)


@PROPS
@given(
    a=_box_sets(1, 1),
    b=_box_sets(1, 1),
    direction=st.floats(-np.pi, np.pi),
    gap=st.floats(1e-3, 2.0),
)
def test_disjoint_in_bev_gives_zero(a: np.ndarray, b: np.ndarray, direction: float, gap: float) -> None:
    """Boxes whose BEV circumcircles are separated by a gap overlap exactly 0, and their GIoU is negative."""
    ra = 0.5 * np.hypot(a[0, 3], a[0, 4])
    rb = 0.5 * np.hypot(b[0, 3], b[0, 4])
    b = b.copy()
    b[0, :2] = a[0, :2] + (ra + rb + gap) * np.array([np.cos(direction), np.sin(direction)])
    for metric in (bev_intersection_area, iou_bev, intersection_volume, iou_3d):
        assert metric(a, b)[0, 0] == 0.0
        assert metric(b, a)[0, 0] == 0.0
    assert giou_3d(a, b)[0, 0] < 0.0


@PROPS
@given(a=_box_sets(1, 1), b=_box_sets(1, 1), gap=st.floats(1e-3, 2.0), up=st.booleans())
def test_disjoint_in_height_gives_zero_3d(a: np.ndarray, b: np.ndarray, gap: float, up: bool) -> None:
    """Same footprint but stacked with a vertical gap: BEV IoU 1, 3D IoU and volume exactly 0, GIoU < 0."""
    b = b.copy()
    b[0, [0, 1, 3, 4, 6]] = a[0, [0, 1, 3, 4, 6]]
    sign = 1.0 if up else -1.0
    b[0, 2] = a[0, 2] + sign * ((a[0, 5] + b[0, 5]) / 2 + gap)
    assert iou_bev(a, b)[0, 0] == pytest.approx(1.0, abs=TOL)
    assert intersection_volume(a, b)[0, 0] == 0.0
    assert iou_3d(a, b)[0, 0] == 0.0
    assert giou_3d(a, b)[0, 0] < 0.0


@PROPS
@given(pair=_pairs, flips=st.integers(1, 3))
def test_yaw_symmetry_of_rectangles(pair: tuple[np.ndarray, np.ndarray], flips: int) -> None:
    """A box is symmetric under a half turn: yaw + k*pi gives the same overlaps (and yaw + 2*pi trivially)."""
    a, b = pair
    a2 = a.copy()
    a2[:, 6] += flips * np.pi
    for metric in (iou_bev, iou_3d, giou_3d):
        np.testing.assert_allclose(metric(a2, b), metric(a, b), rtol=0, atol=TOL)


# ---------------------------------------------------------------------------------------------- shapely oracle


def _random_boxes(rng: np.random.Generator, n: int, span: float = 3.0) -> np.ndarray:
    b = np.empty((n, 7))
    b[:, :2] = rng.uniform(-span, span, (n, 2))
    b[:, 2] = rng.uniform(-1.0, 1.0, n)
    b[:, 3:6] = np.exp(rng.uniform(np.log(0.05), np.log(5.0), (n, 3)))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return b


def _oracle_pairs(seed: int = 1234, n_base: int = 220) -> tuple[np.ndarray, np.ndarray]:
    """Aligned pairs ``(a[i], b[i])``: generic plus near-degenerate configurations (about 11 per base box)."""
    rng = np.random.default_rng(seed)
    base = _random_boxes(rng, n_base)
    A, B = [], []

    def add(a: np.ndarray, b: np.ndarray) -> None:
        A.append(a.copy())
        B.append(b.copy())

    for a in base:
        c, s = np.cos(a[6]), np.sin(a[6])
        fwd, left = np.array([c, s]), np.array([-s, c])
        add(a, a)  # identical
        b = a.copy()
        b[6] += np.pi / 2 * rng.integers(1, 4)  # 90-degree rotated copy about the same centre
        add(a, b)
        b = a.copy()
        b[:2] += a[3] * fwd * rng.choice([-1.0, 1.0])  # shared edge (same yaw, neighbour along heading)
        add(a, b)
        b = a.copy()
        b[:2] += a[4] * left * rng.uniform(0.5, 1.0)  # partial overlap sideways, edges collinear
        add(a, b)
        b = a.copy()
        b[3:6] *= rng.uniform(0.01, 0.3, 3)  # tiny box inside the big one, any yaw
        b[6] = rng.uniform(-np.pi, np.pi)
        b[:2] += (rng.uniform(-0.3, 0.3) * a[3]) * fwd + (rng.uniform(-0.3, 0.3) * a[4]) * left
        add(a, b)
        b = a.copy()
        b[6] += rng.choice([1e-12, 1e-9, 1e-7, 1e-5, 1e-3]) * rng.choice([-1.0, 1.0])  # tiny rotation
        add(a, b)
        b = a.copy()
        b[:2] += rng.choice([1e-12, 1e-9, 1e-6]) * fwd  # tiny shift
        add(a, b)
        b = a.copy()
        b[:2] += (a[3] + rng.choice([-1e-9, 1e-9])) * fwd  # nearly touching / barely overlapping
        add(a, b)
        b = a.copy()  # corner of b exactly on a's front edge midpoint, rotated 45 degrees
        b[3] = b[4] = rng.uniform(0.1, 2.0)
        b[6] = a[6] + np.pi / 4
        b[:2] += (a[3] / 2 + b[3] / np.sqrt(2)) * fwd
        add(a, b)
        b = a.copy()
        b[2] += rng.uniform(-1.0, 1.0) * a[5]  # vertical offset only
        add(a, b)
        add(a, _random_boxes(rng, 1)[0])  # generic
    return np.array(A), np.array(B)


def _shapely_reference(a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """Independent overlaps of aligned pairs with shapely polygons and interval arithmetic in z."""
    pa, pb = shapely.polygons(bev_corners(a)), shapely.polygons(bev_corners(b))
    area = shapely.area(shapely.intersection(pa, pb))
    area_a, area_b = shapely.area(pa), shapely.area(pb)
    lo = np.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    hi = np.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
    dz = np.clip(hi - lo, 0.0, None)
    vol = area * dz
    va, vb = area_a * a[:, 5], area_b * b[:, 5]
    hull = shapely.area(shapely.convex_hull(shapely.multipoints(np.concatenate([bev_corners(a), bev_corners(b)], 1))))
    z_ext = np.maximum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2) - np.minimum(
        a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2
    )
    union3 = va + vb - vol
    enclose = hull * z_ext
    return {
        "area": area,
        "iou_bev": area / (area_a + area_b - area),
        "volume": vol,
        "iou_3d": vol / union3,
        "hull": hull,
        "giou_3d": vol / union3 - (enclose - union3) / enclose,
    }


@pytest.fixture(scope="module")
def oracle() -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    a, b = _oracle_pairs()
    return a, b, _shapely_reference(a, b)


def _pairwise(metric, a: np.ndarray, b: np.ndarray, group: int = 11) -> np.ndarray:
    """Evaluate ``metric`` on aligned pairs; pairs are grouped by their shared ``a`` box (1 x group calls)."""
    out = np.empty(len(a))
    for s in range(0, len(a), group):
        assert np.all(a[s : s + group] == a[s])
        out[s : s + group] = metric(a[s], b[s : s + group])[0]
    return out


def test_oracle_has_enough_pairs(oracle) -> None:
    a, b, ref = oracle
    assert len(a) >= 2000
    # The degenerate categories really are degenerate: identical and touching pairs are present.
    assert np.sum(ref["iou_bev"] > 1 - 1e-12) >= 200
    assert np.sum(ref["area"] < 1e-12) >= 200


@pytest.mark.parametrize(
    "metric, key",
    [
        (bev_intersection_area, "area"),
        (iou_bev, "iou_bev"),
        (intersection_volume, "volume"),
        (iou_3d, "iou_3d"),
        (giou_3d, "giou_3d"),
    ],
    ids=["bev_area", "iou_bev", "volume", "iou_3d", "giou_3d"],
)
def test_matches_shapely_oracle(oracle, metric, key: str) -> None:
    a, b, ref = oracle
    got = _pairwise(metric, a, b)
    err = np.abs(got - ref[key])
    assert err.max() < ORACLE_TOL, f"{key}: max error {err.max():.3g} at pair {err.argmax()}"
    # Swapping the roles (b clipped by a) agrees too.
    got_swapped = np.array([metric(b[i], a[i])[0, 0] for i in range(0, len(a), 7)])
    assert np.abs(got_swapped - ref[key][::7]).max() < ORACLE_TOL


def test_hull_area_matches_shapely_convex_hull(oracle) -> None:
    a, b, ref = oracle
    got = np.array([_pairwise_hull_area(a[s : s + 1], b[s : s + 11])[0] for s in range(0, len(a), 11)]).ravel()
    assert np.abs(got - ref["hull"]).max() < ORACLE_TOL


def test_full_matrix_matches_shapely() -> None:
    """The N x M path (bounding-circle prefilter, chunking) agrees with shapely on every pair."""
    rng = np.random.default_rng(7)
    a, b = _random_boxes(rng, 60, span=1.5), _random_boxes(rng, 45, span=1.5)
    ii, jj = np.meshgrid(np.arange(len(a)), np.arange(len(b)), indexing="ij")
    ref = _shapely_reference(a[ii.ravel()], b[jj.ravel()])
    assert np.mean(ref["area"] > 0) > 0.2  # a dense scene: many overlapping pairs
    np.testing.assert_allclose(bev_intersection_area(a, b, chunk=97).ravel(), ref["area"], rtol=0, atol=ORACLE_TOL)
    np.testing.assert_allclose(iou_3d(a, b).ravel(), ref["iou_3d"], rtol=0, atol=ORACLE_TOL)
    np.testing.assert_allclose(giou_3d(a, b).ravel(), ref["giou_3d"], rtol=0, atol=ORACLE_TOL)
    np.testing.assert_allclose(_pairwise_hull_area(a, b, chunk=101).ravel(), ref["hull"], rtol=0, atol=ORACLE_TOL)


# ---------------------------------------------------------------------------------------------- hand-made values


def _box(x: float = 0.0, y: float = 0.0, z: float = 0.0, l: float = 1.0, w: float = 1.0, h: float = 1.0,
         yaw: float = 0.0) -> np.ndarray:
    return np.array([[x, y, z, l, w, h, yaw]])


def test_known_values() -> None:
    # Unit squares offset by half a side: intersection 0.5, union 1.5.
    assert iou_bev(_box(), _box(x=0.5))[0, 0] == pytest.approx(1 / 3, abs=1e-12)
    assert iou_3d(_box(), _box(x=0.5))[0, 0] == pytest.approx(1 / 3, abs=1e-12)
    # Also offset by half in z: volume 0.25, union 1.75.
    assert iou_3d(_box(), _box(x=0.5, z=0.5))[0, 0] == pytest.approx(0.25 / 1.75, abs=1e-12)
    # A unit square and its 45-degree rotation about the centre overlap in a regular octagon.
    assert bev_intersection_area(_box(), _box(yaw=np.pi / 4))[0, 0] == pytest.approx(2 * (np.sqrt(2) - 1), abs=1e-12)
    # Unit cubes 2 m apart: IoU 0, hull 3 x 1, union 2 -> GIoU = -(3 - 2) / 3.
    assert giou_3d(_box(), _box(x=2.0))[0, 0] == pytest.approx(-1 / 3, abs=1e-12)
    # Cubes sharing a face (exact in binary floating point): no overlap, GIoU 0.
    assert intersection_volume(_box(), _box(x=1.0))[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert intersection_volume(_box(), _box(z=1.0))[0, 0] == 0.0
    assert giou_3d(_box(), _box(x=1.0))[0, 0] == pytest.approx(0.0, abs=1e-12)
    # A 2 x 1 box and its 90-degree rotated copy: a 1 x 1 overlap, union 3.
    assert iou_bev(_box(l=2.0), _box(l=2.0, yaw=np.pi / 2))[0, 0] == pytest.approx(1 / 3, abs=1e-12)
    # Small box fully inside a big one: IoU = volume ratio.
    assert iou_3d(_box(l=4, w=4, h=4), _box(x=0.3, l=0.1, w=0.2, h=0.5, yaw=1.0))[0, 0] == pytest.approx(
        0.1 * 0.2 * 0.5 / 64, rel=1e-12
    )


def test_empty_and_single_inputs() -> None:
    boxes = _box()
    empty = np.zeros((0, 7))
    for metric in (iou_bev, iou_3d, giou_3d, intersection_volume, bev_intersection_area):
        assert metric(empty, boxes).shape == (0, 1)
        assert metric(boxes, empty).shape == (1, 0)
        assert metric([], []).shape == (0, 0)
        assert metric(boxes[0], boxes).shape == (1, 1)


def test_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"boxes_a.*\(N, 7\)"):
        iou_3d(np.zeros((2, 6)), _box())
    with pytest.raises(ValueError, match=r"boxes_b"):
        iou_bev(_box(), np.zeros((2, 8)))


def test_both_hull_strategies_agree() -> None:
    """The angular-gap hull (few pairs) and the monotone chain (many) give the same areas."""
    from runtime.iou import _corners, _hull_area_chain, _hull_points, _polygon_area, _rect_params

    rng = np.random.default_rng(11)
    a, b = _random_boxes(rng, 400, span=3.0), _random_boxes(rng, 400, span=3.0)
    b[:50] = a[:50]  # identical pairs
    b[50:100, 6] = a[50:100, 6] + np.pi / 2  # quarter-turned copies
    b[50:100, 3:5] = a[50:100, 4:2:-1]
    b[50:100, :2] = a[50:100, :2]
    ra, rb = _rect_params(a), _rect_params(b)
    hx, hy, hv = _hull_points(ra, rb)
    x, y = _corners(np.concatenate([ra, rb]))
    P = len(a)
    pts = np.stack([np.concatenate([x[:P], x[P:]], axis=1), np.concatenate([y[:P], y[P:]], axis=1)], axis=2)
    np.testing.assert_allclose(_polygon_area(hx, hy, hv), _hull_area_chain(pts), rtol=1e-12, atol=1e-12)


def test_bev_near_rows_is_the_bounding_circle_test() -> None:
    """bev_near_rows flags exactly the rows whose bounding circle meets one of the other set's (the dense test),
    and a row it does not flag overlaps nothing."""
    rng = np.random.default_rng(5)
    a = np.column_stack([rng.uniform(-6, 6, (400, 2)), np.zeros(400), rng.uniform(0.2, 1.5, (400, 2)),
                         np.ones(400), rng.uniform(-np.pi, np.pi, 400)])
    b = a[rng.choice(400, 7, replace=False)] + np.r_[0.3, -0.2, 0, 0, 0, 0, 0.4]
    ra, rb = 0.5 * np.hypot(a[:, 3], a[:, 4]), 0.5 * np.hypot(b[:, 3], b[:, 4])
    d2 = (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2
    dense = (d2 <= (ra[:, None] + rb[None, :] + 1e-6) ** 2).any(axis=1)
    near = bev_near_rows(a, b)
    np.testing.assert_array_equal(near, dense)
    assert 0 < near.sum() < len(a) and not iou_bev(a[~near], b).any()
    assert not bev_near_rows(a, np.zeros((0, 7))).any() and len(bev_near_rows(np.zeros((0, 7)), b)) == 0
