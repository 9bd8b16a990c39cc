"""Pillar voxelisation and PointPillars/TANet point decoration (numpy only).

Shared by training (the torch dataset calls these functions) and the robot runtime, so both see bit-identical
pillars. Frame: the LiDAR frame of :mod:`runtime.boxes` (x forward, y left, z up, metres).

**Cells.** Along each axis the cell index of a coordinate ``p`` is ``floor((p - min) / size)``, evaluated in
float64 on the float32 point. A point within ``EDGE_TOL`` cells (2 um for 0.2 m pillars) of a cell edge is
snapped onto the edge, so a float32 coordinate that *means* a decimal edge such as ``-9.8`` or ``-0.6`` is
treated as lying on it. A point on an edge belongs to the upper cell; the range is therefore half-open,
``[min, max)``, on x, y and z: a point at ``x_min`` is kept, one at ``x_max`` dropped. NaN/inf points are
dropped too.

**Layout.** ``Pillars.coords`` is ``(iy, ix)``: row ``iy`` (along y), column ``ix`` (along x) of the
``(ny, nx)`` BEV canvas, i.e. the scatter target is ``canvas[:, iy, ix]``, matching the anchor grid of
:func:`runtime.anchors.make_anchors` (``(ny, nx, R, 7)``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping, TypeVar

import numpy as np

__all__ = [
    "EDGE_TOL", "DECORATED_FEATURES", "POINT_SAMPLING", "PillarGrid", "Pillars", "PillarBuffers", "voxelize", "decorate", "pillar_means",
    "point_mask", "pillar_centres",
]

#: Coordinates within this many cells of a cell edge are snapped onto it (see the module docstring).
EDGE_TOL = 1e-5
#: Channels of :func:`decorate`: x, y, z, r, 3 offsets to the pillar mean, 3 offsets to the pillar centre.
DECORATED_FEATURES = 10
#: One decorated point row (10 float32) as a single void item, for fast 1-D scatters.
_ROW = np.dtype((np.void, 4 * DECORATED_FEATURES))
#: The values of ``PillarGrid.point_sampling``.
POINT_SAMPLING = ("even", "first")
#: Relative tolerance on ``extent / size`` being a whole number of cells (as ``configs.schema`` checks).
_DIVISIBILITY_TOL = 1e-6

_D = TypeVar("_D")


def _fields_from_dict(cls: type[_D], d: Mapping[str, Any], added: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The constructor kwargs of dataclass ``cls`` taken from ``d``; a missing or unknown key raises ValueError.

    ``added``: fields that came after files were written without them, each with the value that reproduces what
    those files' models did; a ``d`` that lacks one gets that value. Shared (privately) by the runtime parameter
    dataclasses' ``from_dict`` (ONNX-metadata round trips).
    """
    if not isinstance(d, Mapping):
        raise ValueError(f"{cls.__name__}.from_dict: expected a mapping, got {type(d).__name__}")
    d = {**(added or {}), **d}
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    missing = [n for n in names if n not in d]
    unknown = sorted(set(d) - set(names))
    if missing or unknown:
        raise ValueError(f"{cls.__name__}.from_dict: missing keys {missing}, unknown keys {unknown}")
    return {n: d[n] for n in names}


def _to_jsonable(d: dict[str, Any]) -> dict[str, Any]:
    """``dataclasses.asdict`` output with tuples turned into lists (JSON / ONNX metadata friendly)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


@dataclass(frozen=True)
class PillarGrid:
    """The BEV pillar grid: one z slab, ``ny x nx`` cells.

    Attributes:
        voxel_size: ``(vx, vy, vz)`` metres; ``vz`` must equal the z extent of the range (one pillar layer).
        point_cloud_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres, LiDAR frame; each extent a
            whole number of cells.
        max_points_per_pillar: ``T``, points kept per pillar.
        max_pillars: ``P_max``, pillars kept per cloud.
        point_sampling: which ``T`` points a pillar with ``n > T`` points keeps, in input order: ``"even"``
            the points of ranks ``floor(k * n / T)``, ``k = 0 .. T-1`` (spread over the whole input order: a
            ring-major sweep keeps every beam of a dense pillar, not only its first ones), ``"first"`` the first
            ``T`` (PointPillars' rule; exports made before this field existed used it).

    No defaults on purpose: the values live in ``configs.schema.TANetPedConfig``.
    """

    voxel_size: tuple[float, float, float]
    point_cloud_range: tuple[float, float, float, float, float, float]
    max_points_per_pillar: int
    max_pillars: int
    point_sampling: str

    def __post_init__(self) -> None:
        vs = tuple(float(v) for v in self.voxel_size)
        pcr = tuple(float(v) for v in self.point_cloud_range)
        object.__setattr__(self, "voxel_size", vs)
        object.__setattr__(self, "point_cloud_range", pcr)
        object.__setattr__(self, "max_points_per_pillar", int(self.max_points_per_pillar))
        object.__setattr__(self, "max_pillars", int(self.max_pillars))
        self._validate()

    def _validate(self) -> None:
        """Raise ValueError on an inconsistent grid (wrong lengths, sizes, non-divisible extents, nz != 1)."""
        vs, pcr = self.voxel_size, self.point_cloud_range
        if len(vs) != 3 or len(pcr) != 6:
            raise ValueError(f"PillarGrid: voxel_size needs 3 and point_cloud_range 6 values, got {vs}, {pcr}")
        if not all(math.isfinite(v) for v in (*vs, *pcr)):
            raise ValueError(f"PillarGrid: non-finite voxel_size or point_cloud_range: {vs}, {pcr}")
        if self.point_sampling not in POINT_SAMPLING:
            raise ValueError(f"PillarGrid: point_sampling={self.point_sampling!r}, expected one of {POINT_SAMPLING}")
        if self.max_points_per_pillar < 1 or self.max_pillars < 1:
            raise ValueError("PillarGrid: max_points_per_pillar and max_pillars must be >= 1, got "
                             f"{self.max_points_per_pillar}, {self.max_pillars}")
        for i, axis in enumerate("xyz"):
            extent = pcr[i + 3] - pcr[i]
            if not (vs[i] > 0 and extent > 0):
                raise ValueError(f"PillarGrid: need voxel_size[{i}] > 0 and {axis}_max > {axis}_min, got {vs}, {pcr}")
            n = extent / vs[i]
            if abs(n - round(n)) > _DIVISIBILITY_TOL:
                raise ValueError(f"PillarGrid: the {axis} extent {extent:g} m is not a multiple of {vs[i]:g} m")
        if round((pcr[5] - pcr[2]) / vs[2]) != 1:
            raise ValueError(f"PillarGrid: pillars need one z slab: voxel_size z ({vs[2]:g}) must equal the "
                             f"z extent of point_cloud_range ({pcr[5] - pcr[2]:g})")

    @property
    def nx(self) -> int:
        """Number of cells along x (columns of the BEV canvas)."""
        return int(round((self.point_cloud_range[3] - self.point_cloud_range[0]) / self.voxel_size[0]))

    @property
    def ny(self) -> int:
        """Number of cells along y (rows of the BEV canvas)."""
        return int(round((self.point_cloud_range[4] - self.point_cloud_range[1]) / self.voxel_size[1]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (lists for the tuples); inverse of :meth:`from_dict`."""
        return _to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PillarGrid":
        """Build from :meth:`to_dict` output; missing or unknown keys raise ValueError.

        A dict without ``point_sampling`` (ONNX metadata written before the field existed) gets ``"first"``,
        the rule those models were trained with.
        """
        return cls(**_fields_from_dict(cls, d, added={"point_sampling": "first"}))


@dataclass
class Pillars:
    """The non-empty pillars of one cloud, ``P <= max_pillars`` of them, in first-appearance order.

    Attributes:
        points: ``(P, T, 4)`` float32 raw ``x, y, z, intensity`` (LiDAR frame, metres), zero-padded after
            ``num_points[p]`` real points.
        coords: ``(P, 2)`` int32 ``(iy, ix)`` cell of each pillar.
        num_points: ``(P,)`` int32 real points per pillar, in ``[1, T]``.
    """

    points: np.ndarray
    coords: np.ndarray
    num_points: np.ndarray

    def __len__(self) -> int:
        return int(self.num_points.shape[0])


def _as_cloud(points: np.ndarray) -> np.ndarray:
    """``(N, >=4)`` input -> contiguous float32 ``(N, 4)`` x, y, z, intensity; ValueError on other shapes."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 4:
        if pts.size == 0:
            return np.zeros((0, 4), dtype=np.float32)
        raise ValueError(f"voxelize: expected an (N, >=4) x, y, z, intensity array, got shape {pts.shape}")
    return np.ascontiguousarray(pts[:, :4], dtype=np.float32)


def _cell_indices(xyz: np.ndarray, grid: PillarGrid) -> tuple[np.ndarray, np.ndarray]:
    """Linear cell id ``iy * nx + ix`` of the in-range points and the in-range mask.

    ``floor(rel + EDGE_TOL)`` with ``rel = (p - min) / size`` is exactly "snap onto an edge within EDGE_TOL,
    then floor" (a coordinate just above an edge floors to the same cell either way).

    Args:
        xyz: ``(N, 3)`` float32 coordinates (m).
    Returns:
        ``ids`` ``(M,)`` int64 for the ``M`` kept points, ``inside`` ``(N,)`` bool.
    """
    inside = np.ones(len(xyz), dtype=bool)
    idx = []
    for axis, n in enumerate((grid.nx, grid.ny, 1)):  # per column: 1-D ops are much faster than (N, 3) ones
        rel = (xyz[:, axis].astype(np.float64) - grid.point_cloud_range[axis]) / grid.voxel_size[axis]
        i = np.floor(rel + EDGE_TOL)  # NaN stays NaN and fails both tests
        inside &= (i >= 0) & (i < n)
        idx.append(i)
    ix, iy = idx[0][inside].astype(np.int64), idx[1][inside].astype(np.int64)
    return iy * grid.nx + ix, inside


def _select_pillars(n_pillars: int, max_pillars: int, rng: np.random.Generator | None) -> np.ndarray:
    """Indices (appearance ranks, ascending) of the pillars to keep: all, the first ``max_pillars``, or a
    random subset of that size when ``rng`` is given."""
    if n_pillars <= max_pillars:
        return np.arange(n_pillars)
    if rng is None:
        return np.arange(max_pillars)
    return np.sort(rng.choice(n_pillars, size=max_pillars, replace=False))


def _empty_pillars(T: int) -> Pillars:
    return Pillars(points=np.zeros((0, T, 4), np.float32), coords=np.zeros((0, 2), np.int32),
                   num_points=np.zeros(0, np.int32))


def voxelize(points: np.ndarray, grid: PillarGrid, rng: np.random.Generator | None = None) -> Pillars:
    """Group a point cloud into pillars (fully vectorised: one stable sort, no loop over points).

    Args:
        points: ``(N, >=4)`` x, y, z, intensity (extra columns ignored), LiDAR frame, metres; cast to float32.
        grid: the pillar grid; points outside its range (x, y or z, half-open, see the module docstring) are
            dropped.
        rng: ``None`` (deterministic, inference): with more than ``max_pillars`` pillars the first
            ``max_pillars`` in appearance order are kept. A generator (training): a uniformly random subset
            of ``max_pillars`` pillars is kept, still in appearance order.
    Returns:
        :class:`Pillars`, ordered by each pillar's first point in the input order; each keeps at most
        ``T = grid.max_points_per_pillar`` points, chosen by ``grid.point_sampling``, in input order. Empty input
        gives ``P = 0`` arrays.
    """
    T = grid.max_points_per_pillar
    pts = _as_cloud(points)
    ids, inside = _cell_indices(pts[:, :3], grid)
    pts = pts[inside]
    if len(ids) == 0:
        return _empty_pillars(T)
    cells = _group_cells(ids, grid, rng)
    P = len(cells.groups)
    num, in_sorted = _kept_points(cells, grid)
    pillar = np.repeat(np.arange(P), num)
    slot = np.arange(len(pillar)) - np.repeat(np.cumsum(num) - num, num)
    out = np.zeros((P, T, 4), dtype=np.float32)
    out[pillar, slot] = pts[cells.perm[in_sorted]]
    return Pillars(points=out, coords=cells.coords, num_points=num.astype(np.int32))


@dataclass
class _Cells:
    """The points grouped by cell: ``perm`` sorts the points by cell id (stable), ``starts`` / ``counts`` are the
    runs of each cell in that order, ``groups`` the kept cells' run indices in pillar order (first appearance),
    ``coords`` ``(P, 2)`` int32 ``(iy, ix)`` of the kept cells."""

    perm: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    groups: np.ndarray
    coords: np.ndarray


def _group_cells(ids: np.ndarray, grid: PillarGrid, rng: np.random.Generator | None) -> _Cells:
    """Group points by their linear cell ids ``(M,)`` (one stable sort) and pick the pillars to keep."""
    # Small grids sort as uint16 (numpy uses a radix sort for those); stability keeps point order per cell.
    key = ids.astype(np.uint16) if grid.nx * grid.ny <= np.iinfo(np.uint16).max + 1 else ids
    perm = np.argsort(key, kind="stable")
    sorted_ids = ids[perm]
    starts = np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])
    counts = np.diff(np.r_[starts, len(sorted_ids)])
    by_appearance = np.argsort(perm[starts])  # perm[starts]: first (smallest) point index of each cell
    groups = by_appearance[_select_pillars(len(starts), grid.max_pillars, rng)]
    cell = sorted_ids[starts[groups]]
    coords = np.stack([cell // grid.nx, cell % grid.nx], axis=1).astype(np.int32)
    return _Cells(perm, starts, counts, groups, coords)


def _kept_points(cells: _Cells, grid: PillarGrid) -> tuple[np.ndarray, np.ndarray]:
    """``num`` ``(P,)`` int64 points kept per pillar and ``in_sorted`` ``(sum(num),)`` their positions in the
    cell-sorted order (``cells.perm``), pillar-major, input order within a pillar (``grid.point_sampling``)."""
    T = grid.max_points_per_pillar
    counts = cells.counts[cells.groups].astype(np.int64)
    num = np.minimum(counts, T)
    off = np.cumsum(num) - num
    rank = np.arange(int(num.sum())) - np.repeat(off, num)  # 0 .. num-1 within each pillar
    if grid.point_sampling == "even":
        rank = rank * np.repeat(counts, num) // np.repeat(num, num)  # floor(k * n / T) for n > T, k otherwise
    return num, np.repeat(cells.starts[cells.groups], num) + rank


def point_mask(pillars: Pillars) -> np.ndarray:
    """``(P, T)`` bool: slot holds a real point (``slot < num_points``)."""
    T = pillars.points.shape[1]
    return np.arange(T)[None, :] < pillars.num_points[:, None]


def pillar_means(pillars: Pillars) -> np.ndarray:
    """``(P, 3)`` float32 mean x, y, z (m, LiDAR frame) of each pillar's real (kept) points.

    TANet's voxel-wise attention input; also the ``*_mean`` of :func:`decorate`.
    """
    p, t = _real_slots(pillars)
    return _means64(pillars, p, pillars.points[p, t, :3]).astype(np.float32)


def _real_slots(pillars: Pillars) -> tuple[np.ndarray, np.ndarray]:
    """``(pillar, slot)`` index arrays of the real points, pillar-major (same as ``np.nonzero(point_mask)``)."""
    num = pillars.num_points.astype(np.int64)
    p = np.repeat(np.arange(len(num)), num)
    start = np.cumsum(num) - num
    return p, np.arange(len(p)) - np.repeat(start, num)


def _means64(pillars: Pillars, p: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """``(P, 3)`` float64 mean of the real points ``xyz`` ``(n_real, 3)`` belonging to pillars ``p``."""
    P = len(pillars.num_points)
    n = np.maximum(pillars.num_points, 1).astype(np.float64)
    return np.stack([np.bincount(p, weights=xyz[:, k], minlength=P) / n for k in range(3)], axis=1)


def pillar_centres(pillars: Pillars, grid: PillarGrid) -> np.ndarray:
    """``(P, 3)`` float64 centre of each pillar's cell (m): x, y at the cell centre, z at the slab's centre."""
    x0, y0, z0, _, _, z1 = grid.point_cloud_range
    iy, ix = pillars.coords[:, 0].astype(np.float64), pillars.coords[:, 1].astype(np.float64)
    xc = x0 + (ix + 0.5) * grid.voxel_size[0]
    yc = y0 + (iy + 0.5) * grid.voxel_size[1]
    return np.stack([xc, yc, np.full_like(xc, 0.5 * (z0 + z1))], axis=1)


def decorate(pillars: Pillars, grid: PillarGrid) -> tuple[np.ndarray, np.ndarray]:
    """PointPillars decoration of the pillar points.

    Args:
        pillars: output of :func:`voxelize` with the same ``grid``.
    Returns:
        ``features`` ``(P, T, 10)`` float32: ``x, y, z, r, x - x_mean, y - y_mean, z - z_mean, x - x_c,
        y - y_c, z - z_c`` (m; means over the pillar's real points, ``(x_c, y_c)`` the cell centre and ``z_c``
        the centre of the z slab), all zero at padded slots; ``mask`` ``(P, T)`` bool of real points.
    """
    P, T = pillars.points.shape[:2]
    mask = point_mask(pillars)
    feats = np.zeros((P, T, DECORATED_FEATURES), dtype=np.float32)
    p, t = _real_slots(pillars)  # only the real points are written: cheaper than masking all P x T slots
    feats[p, t] = _decorated_rows(pillars.points[p, t], p, pillars, grid)[0]
    return feats, mask


def _decorated_rows(real: np.ndarray, p: np.ndarray, pillars: Pillars, grid: PillarGrid
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The :func:`decorate` rows ``(n_real, 10)`` float32 of the real points ``real`` ``(n_real, 4)`` (pillar-major,
    pillar index ``p``) and the pillar means ``(P, 3)`` float64 (:func:`pillar_means` before its cast)."""
    P = len(pillars.num_points)
    n = np.maximum(pillars.num_points, 1).astype(np.float64)
    centres = pillar_centres(pillars, grid)
    means = np.empty((P, 3))
    rows = np.empty((len(p), DECORATED_FEATURES), dtype=np.float32)
    rows[:, 0:4] = real
    for k in range(3):  # column by column (the same float64 arithmetic as on (n_real, 3) arrays, less memory)
        x = real[:, k].astype(np.float64)
        mean_k = np.bincount(p, weights=x, minlength=P) / n
        means[:, k] = mean_k
        rows[:, 4 + k] = x - np.take(mean_k, p)  # 1-D take: ~3x a 2-D (p, k) fancy index
        rows[:, 7 + k] = x - np.take(np.ascontiguousarray(centres[:, k]), p)
    return rows, means


class PillarBuffers:
    """The TANet-ped graph inputs of one cloud, built in reused buffers (the robot's fast path).

    :meth:`build` gives exactly what ``runtime.detector3d.pillar_inputs`` gives (clean, crop, deterministic
    voxelisation, decoration, pillar means; a test checks bit equality) but writes only the real points into
    persistent ``(max_pillars, T, 10)`` / ``(max_pillars, T)`` zero buffers and clears them again on the next call,
    instead of allocating and zeroing ``P x T x 10`` floats each sweep. The arrays returned are views into the
    buffers, valid until the next :meth:`build`; one instance per detector, not shared between threads.
    """

    def __init__(self, grid: PillarGrid) -> None:
        self.grid = grid
        shape = (grid.max_pillars, grid.max_points_per_pillar)
        self.features = np.zeros(shape + (DECORATED_FEATURES,), np.float32)
        self.mask = np.zeros(shape, bool)
        self._written = np.zeros(0, np.int64)  # flat (pillar * T + slot) indices written by the last build
        #: Non-empty pillars the last cloud had beyond ``max_pillars`` (not kept; 0 when none).
        self.last_pillars_dropped = 0

    def build(self, points: np.ndarray) -> dict[str, np.ndarray] | None:
        """``{"features" (P, T, 10) float32, "mask" (P, T) bool, "means" (P, 3) float32, "coords" (P, 3) int64}``
        of ``points`` ``(N, >=4)`` (x, y, z, intensity, LiDAR frame, m), or ``None`` when no point lands in a pillar.

        Rows with a NaN / inf in the first four columns or x = y = z = 0 are dropped, then the points outside
        ``point_cloud_range`` (half-open) or its cells (:func:`voxelize`'s edge rule).
        """
        T = self.grid.max_points_per_pillar
        # views with one element per slot: a 40-byte void per feature row scatters ~1.5x faster than 2-D rows
        flat_features = self.features.reshape(-1, DECORATED_FEATURES).view(_ROW)[:, 0]
        flat_mask = self.mask.reshape(-1)
        flat_features[self._written] = np.zeros((), _ROW)
        flat_mask[self._written] = False
        self._written = self._written[:0]
        pillars, real, n_total = _grouped(points, self.grid)
        self.last_pillars_dropped = max(n_total - self.grid.max_pillars, 0)
        if pillars is None:
            return None
        p, t = _real_slots(pillars)
        rows, means = _decorated_rows(real, p, pillars, self.grid)
        slots = p * T + t
        flat_features[slots] = rows.view(_ROW)[:, 0]
        flat_mask[slots] = True
        self._written = slots
        P = len(pillars)
        coords = np.zeros((P, 3), dtype=np.int64)
        coords[:, 1:] = pillars.coords
        return {"features": self.features[:P], "mask": self.mask[:P], "means": means.astype(np.float32),
                "coords": coords}


def _grouped(points: np.ndarray, grid: PillarGrid) -> tuple[Pillars | None, np.ndarray, int]:
    """The pillars of ``points`` after cleaning and cropping (as ``pillar_inputs``), without their padded point
    array (``Pillars.points`` is left empty), the real points ``(n_real, 4)`` pillar-major, and the number of
    non-empty pillars before the ``max_pillars`` cut.

    Column-wise passes only (1-D numpy ops are several times faster than ``(N, 4)`` axis reductions), the crop and
    the cell test share one float64 copy of each coordinate, and the points are gathered once at the end.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 4:
        if pts.size == 0:
            return None, np.zeros((0, 4), np.float32), 0
        raise ValueError(f"expected an (N, 4) x, y, z, intensity point array (more columns: ignored), got shape "
                         f"{pts.shape}")
    pts = pts[:, :4].astype(np.float32, copy=False)
    keep = np.isfinite(pts[:, 3])
    pcr, vs = grid.point_cloud_range, grid.voxel_size
    cells = []
    for k, n in enumerate((grid.nx, grid.ny, 1)):
        c = pts[:, k].astype(np.float64)
        i = np.subtract(c, pcr[k])  # _cell_indices' rule, floor((c - min) / size + EDGE_TOL), in place
        i /= vs[k]
        i += EDGE_TOL
        np.floor(i, out=i)
        # crop_to_range (min <= c < max) and the cell test (0 <= i < n) together: c >= min gives i >= 0, and
        # i < n gives c < max; NaN and -inf fail the first test, +inf the second (clean_points' non-finite rows)
        keep &= c >= pcr[k]
        keep &= i < n
        cells.append(i)
    cells[1] *= grid.nx
    cells[1] += cells[0]  # the linear cell id iy * nx + ix, exact in float64
    idx = np.flatnonzero(keep)
    ids = np.take(cells[1], idx).astype(np.int64)
    idx, ids = _drop_zero_returns(pts, idx, ids, grid)  # clean_points' x = y = z = 0 rows
    if len(idx) == 0:
        return None, np.zeros((0, 4), np.float32), 0
    T = grid.max_points_per_pillar
    c = _group_cells(ids, grid, None)
    num, in_sorted = _kept_points(c, grid)
    pillars = Pillars(points=np.zeros((len(c.groups), T, 0), np.float32), coords=c.coords,
                      num_points=num.astype(np.int32))
    real = np.take(pts, np.take(idx, np.take(c.perm, in_sorted)), axis=0)  # take: ~8x a fancy row index
    return pillars, real, len(c.starts)


def _drop_zero_returns(pts: np.ndarray, idx: np.ndarray, ids: np.ndarray, grid: PillarGrid
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``idx`` / ``ids`` (kept point indices and their cell ids) without the points at x = y = z = 0.

    Such a point can only lie in the one cell that holds the origin, so only that cell's points are tested.
    """
    origin = [math.floor((0.0 - grid.point_cloud_range[k]) / grid.voxel_size[k] + EDGE_TOL) for k in range(3)]
    if not all(0 <= o < n for o, n in zip(origin, (grid.nx, grid.ny, 1))) or not all(
            grid.point_cloud_range[k] <= 0.0 for k in range(3)):
        return idx, ids  # the origin is cropped: no zero return survived
    suspects = np.flatnonzero(ids == origin[1] * grid.nx + origin[0])
    if len(suspects) == 0:
        return idx, ids
    zero = ~np.any(pts[idx[suspects], :3] != 0.0, axis=1)
    if not zero.any():
        return idx, ids
    drop = suspects[zero]
    return np.delete(idx, drop), np.delete(ids, drop)
