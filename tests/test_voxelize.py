"""Pillar voxelisation and decoration (runtime.voxelize) against a naive per-point Python reference."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from configs.schema import TANetPedConfig
from runtime.voxelize import (
    DECORATED_FEATURES,
    EDGE_TOL,
    PillarBuffers,
    PillarGrid,
    Pillars,
    decorate,
    pillar_centres,
    pillar_means,
    voxelize,
)

GRID = PillarGrid((0.2, 0.2, 3.0), (-10.0, -10.0, -0.6, 10.0, 10.0, 2.4), 100, 12000, "first")
#: A small grid where clouds easily overflow T and max_pillars.
SMALL = PillarGrid((0.5, 0.5, 2.0), (-2.0, -1.0, -1.0, 2.0, 1.0, 1.0), 4, 9, "even")
#: The same with PointPillars' first-T rule.
SMALL_FIRST = PillarGrid(SMALL.voxel_size, SMALL.point_cloud_range, 4, 9, "first")


# ------------------------------------------------------------------------------------------ the reference


def _naive_cell(p: np.ndarray, grid: PillarGrid) -> tuple[int, int] | None:
    """``(iy, ix)`` of one point by the documented rule (snap within EDGE_TOL of an edge, floor), or None."""
    n = (grid.nx, grid.ny, 1)
    idx = []
    for axis in range(3):
        rel = (float(p[axis]) - grid.point_cloud_range[axis]) / grid.voxel_size[axis]
        if math.isnan(rel):
            return None
        if abs(rel - round(rel)) < EDGE_TOL:
            rel = float(round(rel))
        i = math.floor(rel)
        if not 0 <= i < n[axis]:
            return None
        idx.append(i)
    return idx[1], idx[0]


def naive_voxelize(points: np.ndarray, grid: PillarGrid) -> Pillars:
    """Point-by-point grouping into an insertion-ordered dict (first appearance); of a pillar's ``n > T`` points
    the ones at ranks ``k * n // T`` (``even``) or the first ``T`` (``first``) kept."""
    T = grid.max_points_per_pillar
    cells: dict[tuple[int, int], list[np.ndarray]] = {}
    for p in np.asarray(points, dtype=np.float32):
        cell = _naive_cell(p, grid)
        if cell is None:
            continue
        cells.setdefault(cell, []).append(p[:4])
    kept = list(cells.items())[: grid.max_pillars]
    out = np.zeros((len(kept), T, 4), np.float32)
    for k, (_, pts) in enumerate(kept):
        n = len(pts)
        ranks = range(min(n, T)) if n <= T or grid.point_sampling == "first" else [k * n // T for k in range(T)]
        out[k, : min(n, T)] = np.asarray([pts[r] for r in ranks])
    coords = np.array([c for c, _ in kept], dtype=np.int32).reshape(-1, 2)
    num = np.array([min(len(p), T) for _, p in kept], dtype=np.int32)
    return Pillars(points=out, coords=coords, num_points=num)


def _assert_same(a: Pillars, b: Pillars) -> None:
    assert a.points.dtype == np.float32 and a.coords.dtype == np.int32 and a.num_points.dtype == np.int32
    assert a.points.shape == b.points.shape
    np.testing.assert_array_equal(a.coords, b.coords)
    np.testing.assert_array_equal(a.num_points, b.num_points)
    np.testing.assert_array_equal(a.points, b.points)


def _edge_points(grid: PillarGrid) -> np.ndarray:
    """Points exactly on cell edges and on every face of the range (float32 of the decimal values)."""
    x0, y0, z0, x1, y1, z1 = grid.point_cloud_range
    xs = np.r_[x0 + np.arange(grid.nx + 1) * grid.voxel_size[0], x0 - 1e-3, x1 + 1e-3]
    ys = np.r_[y0 + np.arange(grid.ny + 1) * grid.voxel_size[1], y0 - 1e-3, y1 + 1e-3]
    zs = np.array([z0, z1, 0.5 * (z0 + z1), z0 - 1e-3, z1 - 1e-3])
    g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    return np.column_stack([g, np.linspace(0, 1, len(g))]).astype(np.float32)


def _random_cloud(rng: np.random.Generator, grid: PillarGrid, n: int) -> np.ndarray:
    """Uniform points over twice the range plus a dense cluster (> T per pillar), and the edge points."""
    x0, y0, z0, x1, y1, z1 = grid.point_cloud_range
    lo, hi = np.array([x0, y0, z0]), np.array([x1, y1, z1])
    mid, ext = (lo + hi) / 2, hi - lo
    spread = rng.uniform(mid - ext, mid + ext, (n, 3))
    cluster = rng.normal(mid, 0.05 * ext, (n // 4, 3))
    xyz = np.concatenate([spread, cluster])
    pts = np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]).astype(np.float32)
    both = np.concatenate([pts, _edge_points(grid)])
    return both[rng.permutation(len(both))]


# --------------------------------------------------------------------------------------------- voxelize


@pytest.mark.parametrize("grid", [GRID, SMALL, SMALL_FIRST], ids=["default", "small", "small_first"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_naive_reference(grid: PillarGrid, seed: int) -> None:
    cloud = _random_cloud(np.random.default_rng(seed), grid, 1500)
    _assert_same(voxelize(cloud, grid), naive_voxelize(cloud, grid))


def test_reference_cases_are_exercised() -> None:
    """The random clouds do overflow T and max_pillars and do contain dropped points."""
    cloud = _random_cloud(np.random.default_rng(0), SMALL, 1500)
    ref = naive_voxelize(cloud, SMALL)
    assert len(ref) == SMALL.max_pillars and (ref.num_points == SMALL.max_points_per_pillar).any()
    cloud = _random_cloud(np.random.default_rng(0), GRID, 1500)
    assert naive_voxelize(cloud, GRID).num_points.sum() < len(cloud)


def test_boundaries_by_hand() -> None:
    """Half-open range [min, max) on x, y, z; a point on an interior cell edge belongs to the upper cell."""
    pts = np.array([
        [-10.0, -10.0, -0.6, 1],   # all three minima: kept, cell (0, 0)
        [10.0, 0.0, 0.0, 2],       # x max: dropped
        [0.0, 10.0, 0.0, 3],       # y max: dropped
        [0.0, 0.0, 2.4, 4],        # z max: dropped
        [-10.001, 0.0, 0.0, 5],    # below x min: dropped
        [0.0, 0.0, -0.601, 6],     # below z min: dropped
        [-9.8, -9.6, 2.399, 7],    # float32(-9.8), (-9.6) lie 2e-7 m below their edges: snapped, cell (2, 1)
        [9.999, 9.999, 0.0, 8],    # last cell (99, 99)
        [-7.0, 0.6, 0.0, 9],       # exact edge -7.0 -> ix 15; float32(0.6) a hair above its edge -> iy 53
        [np.nan, 0.0, 0.0, 10],    # NaN: dropped
    ], dtype=np.float32)
    p = voxelize(pts, GRID)
    np.testing.assert_array_equal(p.coords, [[0, 0], [2, 1], [99, 99], [53, 15]])
    np.testing.assert_array_equal(p.points[:, 0, 3], [1, 7, 8, 9])
    np.testing.assert_array_equal(p.num_points, [1, 1, 1, 1])


def test_order_first_points_and_max_pillars() -> None:
    """Pillars by first appearance, the first T points of a pillar kept, the first max_pillars pillars kept."""
    grid = PillarGrid((1.0, 1.0, 2.0), (0.0, 0.0, -1.0, 4.0, 1.0, 1.0), 2, 3, "first")
    xs = [3.5, 0.5, 3.2, 1.5, 3.9, 2.5, 0.1]  # cells 3, 0, 3, 1, 3, 2, 0
    pts = np.array([[x, 0.5, 0.0, i] for i, x in enumerate(xs)], dtype=np.float32)
    p = voxelize(pts, grid)
    np.testing.assert_array_equal(p.coords, [[0, 3], [0, 0], [0, 1]])  # cell 2 is the 4th pillar: dropped
    np.testing.assert_array_equal(p.num_points, [2, 2, 1])
    np.testing.assert_array_equal(p.points[..., 3], [[0, 2], [1, 6], [3, 0]])  # point 4 is the 3rd in cell 3


def test_even_sampling_spreads_over_a_full_pillar() -> None:
    """``even``: of a pillar's n > T points those at ranks k * n // T, in input order (all beams of a ring-major
    sweep), the rest as ``first``; the same rule in ``PillarBuffers``."""
    grid = PillarGrid((1.0, 1.0, 2.0), (0.0, 0.0, -1.0, 4.0, 1.0, 1.0), 3, 4, "even")
    # cell 0 gets 7 points (intensity 0..6, z rising as in a ring-major sweep from the lowest beam), cell 2 two
    pts = np.array([[0.5, 0.5, -0.9 + 0.25 * i, i] for i in range(7)] + [[2.5, 0.5, 0.0, 7], [2.5, 0.5, 0.1, 8]],
                   dtype=np.float32)
    p = voxelize(pts, grid)
    np.testing.assert_array_equal(p.num_points, [3, 2])
    np.testing.assert_array_equal(p.points[0, :, 3], [0, 2, 4])  # ranks 0, 7 // 3, 14 // 3
    np.testing.assert_array_equal(p.points[1, :2, 3], [7, 8])
    first = voxelize(pts, PillarGrid(grid.voxel_size, grid.point_cloud_range, 3, 4, "first"))
    np.testing.assert_array_equal(first.points[0, :, 3], [0, 1, 2])
    assert p.points[0, :, 2].max() - p.points[0, :, 2].min() > first.points[0, :, 2].max() - first.points[0, :, 2].min()
    built = PillarBuffers(grid).build(pts)
    np.testing.assert_allclose(built["features"][0, :, 3], [0, 2, 4])


def test_deterministic_and_random_subset() -> None:
    cloud = _random_cloud(np.random.default_rng(5), SMALL, 1500)
    a, b = voxelize(cloud, SMALL), voxelize(cloud.copy(), SMALL)
    _assert_same(a, b)
    big = PillarGrid(SMALL.voxel_size, SMALL.point_cloud_range, SMALL.max_points_per_pillar, 10_000, "even")
    full = voxelize(cloud, big)
    assert len(full) > SMALL.max_pillars
    r1 = voxelize(cloud, SMALL, rng=np.random.default_rng(1))
    r1b = voxelize(cloud, SMALL, rng=np.random.default_rng(1))
    r2 = voxelize(cloud, SMALL, rng=np.random.default_rng(2))
    _assert_same(r1, r1b)
    assert len(r1) == SMALL.max_pillars
    assert not np.array_equal(r1.coords, r2.coords)
    # A subset of the full pillars, unchanged, still in appearance order.
    lookup = {tuple(c): k for k, c in enumerate(full.coords)}
    rows = np.array([lookup[tuple(c)] for c in r1.coords])
    assert np.all(np.diff(rows) > 0)
    np.testing.assert_array_equal(r1.points, full.points[rows])
    np.testing.assert_array_equal(r1.num_points, full.num_points[rows])


def test_rng_without_overflow_keeps_everything() -> None:
    cloud = _random_cloud(np.random.default_rng(3), GRID, 500)
    _assert_same(voxelize(cloud, GRID, rng=np.random.default_rng(0)), voxelize(cloud, GRID))


@pytest.mark.parametrize("cloud", [np.zeros((0, 4), np.float32), np.zeros((0, 5)),
                                   np.array([[50.0, 0.0, 0.0, 1.0]], np.float32)],
                         ids=["empty", "empty-5-columns", "all-out-of-range"])
def test_empty(cloud: np.ndarray) -> None:
    p = voxelize(cloud, GRID)
    assert p.points.shape == (0, 100, 4) and p.coords.shape == (0, 2) and p.num_points.shape == (0,)
    assert p.points.dtype == np.float32 and p.coords.dtype == np.int32 and p.num_points.dtype == np.int32
    feats, mask = decorate(p, GRID)
    assert feats.shape == (0, 100, DECORATED_FEATURES) and feats.dtype == np.float32
    assert mask.shape == (0, 100) and mask.dtype == bool
    assert pillar_means(p).shape == (0, 3)


def test_extra_columns_and_float64_input() -> None:
    cloud = _random_cloud(np.random.default_rng(4), GRID, 300)
    extra = np.column_stack([cloud.astype(np.float64), np.ones(len(cloud))])
    _assert_same(voxelize(extra, GRID), voxelize(cloud, GRID))


def test_bad_shape_raises() -> None:
    with pytest.raises(ValueError, match="N, >=4"):
        voxelize(np.zeros((5, 3), np.float32), GRID)


# --------------------------------------------------------------------------------------------- decorate


def test_decoration_on_a_hand_made_pillar() -> None:
    grid = PillarGrid((0.2, 0.2, 3.0), (0.0, 0.0, -1.0, 1.0, 1.0, 2.0), 5, 10, "even")
    pts = np.array([[0.45, 0.65, 0.0, 0.1], [0.50, 0.70, 1.0, 0.2], [0.55, 0.75, -0.5, 0.3]], np.float32)
    p = voxelize(pts, grid)
    np.testing.assert_array_equal(p.coords, [[3, 2]])  # (iy, ix): x 0.45 -> 2, y 0.65 -> 3
    feats, mask = decorate(p, grid)
    assert feats.shape == (1, 5, 10) and feats.dtype == np.float32
    np.testing.assert_array_equal(mask, [[True, True, True, False, False]])
    mean = np.array([0.5, 0.7, 0.5 / 3])
    centre = np.array([0.5, 0.7, 0.5])  # cell centre (0.4 + 0.1, 0.6 + 0.1), z slab [-1, 2] -> 0.5
    expected = np.zeros((5, 10))
    for k, q in enumerate(pts.astype(np.float64)):
        expected[k] = np.r_[q, q[:3] - mean, q[:3] - centre]
    np.testing.assert_allclose(feats[0], expected, atol=1e-6)
    np.testing.assert_allclose(pillar_means(p), [mean], atol=1e-6)
    assert pillar_means(p).dtype == np.float32
    np.testing.assert_allclose(pillar_centres(p, grid), [centre], atol=1e-12)


def test_decoration_padding_is_zero_and_consistent() -> None:
    cloud = _random_cloud(np.random.default_rng(6), SMALL, 1500)
    p = voxelize(cloud, SMALL)
    feats, mask = decorate(p, SMALL)
    assert not feats[~mask].any()
    np.testing.assert_array_equal(mask.sum(1), p.num_points)
    np.testing.assert_array_equal(feats[..., :4], p.points)
    # Offsets to the mean average to zero over the real points; offsets to the centre lie inside the cell.
    sums = (feats[..., 4:7] * mask[..., None]).sum(1)
    np.testing.assert_allclose(sums, 0.0, atol=1e-5)
    half = np.array(SMALL.voxel_size) / 2 + 1e-6
    assert np.all(np.abs(feats[..., 7:10][mask]) <= half)


# ----------------------------------------------------------------------------------------------- the grid


def test_grid_from_the_schema_defaults() -> None:
    cfg = TANetPedConfig()
    grid = PillarGrid(tuple(cfg.voxel_size), tuple(cfg.point_cloud_range), cfg.max_points_per_pillar, cfg.max_pillars,
                      cfg.point_sampling)
    assert (grid.nx, grid.ny) == (100, 100) == tuple(cfg.grid_size[:2])
    assert grid == GRID


def test_grid_dict_round_trip() -> None:
    d = json.loads(json.dumps(GRID.to_dict()))
    assert PillarGrid.from_dict(d) == GRID and hash(PillarGrid.from_dict(d)) == hash(GRID)
    with pytest.raises(ValueError, match="missing keys"):
        PillarGrid.from_dict({k: v for k, v in d.items() if k != "max_pillars"})
    with pytest.raises(ValueError, match="unknown keys"):
        PillarGrid.from_dict({**d, "extra": 1})
    # metadata written before point_sampling existed: those models were trained with the first-T rule
    legacy = PillarGrid.from_dict({k: v for k, v in d.items() if k != "point_sampling"})
    assert legacy.point_sampling == "first" and legacy.max_points_per_pillar == GRID.max_points_per_pillar
    with pytest.raises(ValueError, match="point_sampling"):
        PillarGrid.from_dict({**d, "point_sampling": "random"})


@pytest.mark.parametrize("kwargs, match", [
    (dict(voxel_size=(0.3, 0.2, 3.0)), "not a multiple"),
    (dict(voxel_size=(0.2, 0.2, 1.0)), "one z slab"),
    (dict(voxel_size=(0.2, 0.2)), "needs 3"),
    (dict(max_pillars=0), ">= 1"),
    (dict(point_cloud_range=(10, -10, -0.6, -10, 10, 2.4)), "x_max > x_min"),
    (dict(voxel_size=(float("nan"), 0.2, 3.0)), "non-finite"),
])
def test_grid_validation(kwargs: dict, match: str) -> None:
    base = dict(voxel_size=(0.2, 0.2, 3.0), point_cloud_range=(-10, -10, -0.6, 10, 10, 2.4),
                max_points_per_pillar=100, max_pillars=12000, point_sampling="even")
    with pytest.raises(ValueError, match=match):
        PillarGrid(**{**base, **kwargs})


# ----------------------------------------------------------------------------------- PillarBuffers (fast path)


def _clouds_for_buffers() -> list[np.ndarray]:
    """Clouds that exercise every rule: NaN / inf / zero returns, points on and just off the range edges, pillars
    over T points, more pillars than max_pillars, an empty and an out-of-range cloud."""
    rng = np.random.default_rng(7)
    dense = np.column_stack([rng.uniform(-12, 12, (65536, 2)), rng.uniform(-1, 3, 65536),
                             rng.uniform(0, 1, 65536)]).astype(np.float32)
    dense[::97] = np.nan
    dense[1::89, 3] = np.inf
    dense[2::83, :3] = 0.0
    edges = np.array([[-10.0, -10.0, -0.6, 0.5], [10.0, 0.0, 0.0, 0.1], [9.9999995, 0.0, 0.0, 0.2],
                      [0.0, -9.8, 2.3999999, 0.3], [-9.8000001, 1.0, 0.0, 0.4]], np.float32)
    crowd = np.tile(np.array([[1.05, 2.05, 0.5, 0.5]], np.float32), (300, 1)) + rng.normal(0, 0.01, (300, 4)).astype(
        np.float32)
    far = np.array([[50.0, 0.0, 0.0, 0.1]], np.float32)
    return [dense, np.concatenate([edges, crowd]), np.zeros((0, 4), np.float32), far, dense[:5000].astype(np.float64),
            np.column_stack([dense[:3000], np.ones(3000, np.float32)])]


@pytest.mark.parametrize("sampling", ["first", "even"])
@pytest.mark.parametrize("max_pillars", [12000, 700])
def test_pillar_buffers_equal_pillar_inputs_bit_for_bit(max_pillars: int, sampling: str) -> None:
    from runtime.detector3d import pillar_inputs
    from runtime.voxelize import PillarBuffers

    grid = PillarGrid(GRID.voxel_size, GRID.point_cloud_range, GRID.max_points_per_pillar, max_pillars, sampling)
    buffers = PillarBuffers(grid)
    clouds = _clouds_for_buffers()
    for cloud in clouds + clouds[::-1]:  # big then small: the buffers must be cleared between calls
        ref, fast = pillar_inputs(cloud, grid), buffers.build(cloud)
        assert (ref is None) == (fast is None)
        if ref is None:
            continue
        for k in ("features", "mask", "means", "coords"):
            assert fast[k].dtype == ref[k].dtype and fast[k].shape == ref[k].shape, k
            assert np.array_equal(fast[k], ref[k]), k
        assert int(buffers.mask.sum()) == int(ref["mask"].sum())  # nothing left over from an earlier cloud
