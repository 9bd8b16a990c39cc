"""Shared building blocks of the simulator's static scenes (:mod:`datasets.sim.scene` indoors,
:mod:`datasets.sim.outdoor` outdoors).

World frame: floor / ground top at ``z = 0``, the walkable area spans ``[0, length] x [0, width]`` in (x, y),
metres. Holds the scene types (:class:`StaticScene`, :class:`Chair`, :class:`NavGrid`; re-exported by
:mod:`datasets.sim.scene`), the random helpers (uniform / Poisson / integer draws, colours), the
:class:`Builder` that accumulates meshes, materials and obstacle footprints, plain and glass materials,
placement in a world rectangle, the prop palette and prop placement (props from :mod:`datasets.sim.props`,
blocking the grid like furniture), and :func:`finish`: merge the meshes and build the navigation grid.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import ndimage

from . import meshes as M
from . import props as P
from .config import FurnitureConfig, MaterialConfig, SimConfig
from .materials import Material

__all__ = ["Builder", "Chair", "NavGrid", "PROP_BUILDERS", "Palette", "StaticScene", "T", "add_prop", "count",
           "dark", "finish", "glass_material", "nav_grid", "pastel", "place_in", "place_prop", "plain",
           "prop_palette", "randint", "rect_box", "uniform", "vivid"]

log = logging.getLogger(__package__ + ".scene")  # the scene's debug line keeps the logger it always had


# ------------------------------------------------------------------------------------------------------- types
@dataclass
class Chair:
    """A chair people can sit on: seat centre (world, metres; z = seat height) and the yaw a sitter faces."""

    position: np.ndarray
    yaw: float
    seat_height: float


@dataclass
class NavGrid:
    """Occupancy grid in the world x-y plane: ``free[i, j]`` for cell centre ``origin + (i + .5, j + .5) * cell``.

    ``dist`` is the distance (metres) of each cell centre to the nearest occupied cell.
    """

    origin: np.ndarray
    cell: float
    free: np.ndarray
    dist: np.ndarray

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin) / self.cell).astype(int)
        i = np.clip(ij[:, 0], 0, self.free.shape[0] - 1)
        j = np.clip(ij[:, 1], 0, self.free.shape[1] - 1)
        return i, j

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance to the nearest obstacle at ``xy`` ``(N, 2)`` (nearest-cell lookup), metres."""
        i, j = self.index(xy)
        return self.dist[i, j]

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """Unit-less gradient of the distance map at ``xy`` (points away from obstacles), ``(N, 2)``."""
        i, j = self.index(xy)
        gx, gy = self._grad
        return np.column_stack([gx[i, j], gy[i, j]])

    def __post_init__(self) -> None:
        gx, gy = np.gradient(self.dist, self.cell)
        self._grad = (gx, gy)

    def segment_clear(self, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
        """True when every point of the segment ``a``-``b`` keeps ``clearance`` metres from obstacles."""
        n = max(2, int(np.linalg.norm(np.asarray(b) - np.asarray(a)) / (self.cell * 0.5)) + 1)
        pts = np.linspace(a, b, n)
        return bool(np.all(self.distance(pts) >= clearance))

    def sample_free(self, rng: np.random.Generator, clearance: float, n: int = 1,
                    component: np.ndarray | None = None) -> np.ndarray:
        """``n`` random world points (N, 2) whose cells keep ``clearance`` from obstacles (and lie in ``component``)."""
        ok = self.dist >= clearance
        if component is not None:
            ok &= component
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            raise ValueError(f"no free cell with clearance {clearance} m")
        pick = rng.choice(idx, size=n)
        i, j = np.unravel_index(pick, ok.shape)
        jitter = rng.uniform(-0.5, 0.5, size=(n, 2)) * self.cell
        return self.origin + (np.column_stack([i, j]) + 0.5) * self.cell + jitter

    def main_component(self, clearance: float) -> np.ndarray:
        """Boolean mask of the largest connected region of cells with ``clearance``."""
        lab, n = ndimage.label(self.dist >= clearance)
        if n == 0:
            return np.zeros_like(self.free)
        sizes = ndimage.sum(np.ones_like(lab), lab, index=np.arange(1, n + 1))
        return lab == (int(np.argmax(sizes)) + 1)


@dataclass
class StaticScene:
    """The static world of one sequence."""

    kind: str  # "room", "corridor" or "outdoor"
    length: float
    width: float
    ceiling: float  # ceiling height; outdoors (no ceiling) the top of the tallest static object
    mesh: M.Mesh
    tri_material: np.ndarray  # (T,) material id per triangle (index into ``materials``)
    materials: list[Material]
    chairs: list[Chair] = field(default_factory=list)
    nav: NavGrid | None = None
    object_counts: dict[str, int] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------------ random
def uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    """A float drawn uniformly in ``[low, high)``."""
    return float(rng.uniform(r[0], r[1]))


def count(rng: np.random.Generator, r: tuple[float, float], scale: float) -> int:
    """A Poisson count whose mean is a rate drawn in ``r`` times ``scale`` (e.g. per 100 m^2 times the area)."""
    return int(rng.poisson(max(0.0, uniform(rng, r) * scale)))


def randint(rng: np.random.Generator, r: tuple[float, float]) -> int:
    """An integer drawn uniformly in ``[low, high]``."""
    return int(rng.integers(int(r[0]), int(r[1]) + 1))


def pastel(rng: np.random.Generator, lo: float = 0.55, hi: float = 0.92) -> tuple[float, float, float]:
    base = rng.uniform(lo, hi)
    tint = rng.normal(0, 0.06, 3)
    return tuple(np.clip(base + tint, 0.05, 1.0).tolist())


def dark(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(np.clip(rng.uniform(0.08, 0.55) + rng.normal(0, 0.08, 3), 0.03, 1.0).tolist())


def vivid(rng: np.random.Generator) -> tuple[float, float, float]:
    """A saturated random colour (bike frames, bins, sign plates)."""
    return tuple(np.clip(rng.dirichlet((0.7, 0.7, 0.7)) * rng.uniform(1.0, 2.2), 0.03, 0.95).tolist())


# ----------------------------------------------------------------------------------------------------- builder
class Builder:
    """Accumulates meshes with materials and obstacle footprints."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.meshes: list[M.Mesh] = []
        self.mat_of_mesh: list[int] = []
        self.materials: list[Material] = []
        self.footprints: list[tuple[float, float, float, float]] = []  # x0, y0, x1, y1 obstacles
        self.nav_blocks: list[tuple[float, float, float, float]] = []  # not walkable, but props may stand there
        self.counts: dict[str, int] = {}

    def material(self, m: Material) -> int:
        self.materials.append(m)
        return len(self.materials) - 1

    def add(self, mesh: M.Mesh, mat: int, kind: str | None = None) -> None:
        self.meshes.append(mesh)
        self.mat_of_mesh.append(mat)
        if kind:
            self.tally(kind)

    def tally(self, kind: str) -> None:
        """Count one object of ``kind`` (``StaticScene.object_counts``)."""
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def block(self, x0: float, y0: float, x1: float, y1: float, solid: bool = True) -> None:
        """Mark a world rectangle as obstacle; ``solid=False``: only for walkers (a raised pavement), not for
        the overlap test of placement."""
        rect = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
        (self.footprints if solid else self.nav_blocks).append(rect)

    def overlaps(self, x0: float, y0: float, x1: float, y1: float, gap: float) -> bool:
        for a0, b0, a1, b1 in self.footprints:
            if x0 < a1 + gap and x1 > a0 - gap and y0 < b1 + gap and y1 > b0 - gap:
                return True
        return False


def plain(name: str, rgb: tuple[float, float, float], reflectivity: float) -> Material:
    """An untextured material (metal, paint, plastic)."""
    return Material(name, rgb, "plain", 1.0, 0.0, (0, 0, 1), reflectivity)


def glass_material(cfg: MaterialConfig) -> Material:
    """See-through glass (panels, windows): low LiDAR return probability, tinted for the cameras."""
    return Material("glass", cfg.glass_tint, "plain", 1.0, 0.0, (0, 0, 1), cfg.glass_reflectivity,
                    return_prob=cfg.glass_return_prob, glass=True)


def place_in(b: Builder, rect: tuple[float, float, float, float], sx: float, sy: float, gap: float,
             along_wall: bool, margin: float) -> tuple[float, float] | None:
    """Centre (x, y) of a free ``sx`` x ``sy`` footprint inside the world rectangle ``rect`` = (x0, y0, x1, y1)
    keeping ``gap`` from other footprints: against one of its sides (``along_wall``) or at least ``margin``
    from all of them; None after 30 tries."""
    x0, y0, x1, y1 = rect
    L, W = x1 - x0, y1 - y0
    m = margin
    for _ in range(30):
        if along_wall:
            side = int(b.rng.integers(4))
            inset = 0.03
            x = uniform(b.rng, (sx / 2 + 0.1, max(sx / 2 + 0.11, L - sx / 2 - 0.1)))
            y = uniform(b.rng, (sy / 2 + 0.1, max(sy / 2 + 0.11, W - sy / 2 - 0.1)))
            x, y = ((x, sy / 2 + inset), (x, W - sy / 2 - inset), (sx / 2 + inset, y), (L - sx / 2 - inset, y))[side]
        else:
            if L - 2 * m - sx <= 0 or W - 2 * m - sy <= 0:
                return None
            x = uniform(b.rng, (m + sx / 2, L - m - sx / 2))
            y = uniform(b.rng, (m + sy / 2, W - m - sy / 2))
        x, y = x + x0, y + y0
        if not b.overlaps(x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2, gap):
            return x, y
    return None


def T(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """4x4 world pose: translation ``(x, y, z)``, heading ``yaw`` about +z."""
    return M.pose(x, y, z, yaw)


def rect_box(rect: tuple[float, float, float, float], z0: float, z1: float) -> M.Mesh:
    """Axis-aligned box over the world rectangle ``rect`` from ``z0`` to ``z1``."""
    x0, y0, x1, y1 = rect
    return M.box((x1 - x0, y1 - y0, z1 - z0), ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))


# ------------------------------------------------------------------------------------------------------ props
class Palette:
    """Material ids by key: ``shared`` materials were made once; ``fresh`` keys get a new material per object
    (a colour per car, coat, bin or facade)."""

    def __init__(self, b: Builder, shared: dict[str, int], fresh: dict[str, Callable[[], Material]]) -> None:
        self.b, self.shared, self.fresh = b, shared, fresh

    def __call__(self, key: str, instance: dict[str, int] | None = None) -> int:
        """The id for ``key``; ``instance`` (one dict per object) makes all parts of an object share a fresh one."""
        if key not in self.fresh:
            return self.shared[key]
        if instance is None:
            return self.b.material(self.fresh[key]())
        if key not in instance:
            instance[key] = self.b.material(self.fresh[key]())
        return instance[key]


def prop_palette(b: Builder, shared: dict[str, int]) -> Palette:
    """The scene's materials (``shared``) plus those of the props (metal poles, shades, tyres, coats, bins ...)."""
    mc, rng = b.cfg.materials, b.rng
    ids = dict(shared)
    ids.update({
        "pole": b.material(plain("pole", pastel(rng, 0.25, 0.8), uniform(rng, mc.pole_reflectivity))),
        "shade": b.material(Material("shade", pastel(rng, 0.6, 0.95), "noise", 0.05, 0.1, (0, 0, 1),
                                     uniform(rng, mc.furniture_reflectivity))),
        "bike_frame": b.material(plain("bike_frame", vivid(rng), uniform(rng, mc.pole_reflectivity))),
        "tyre": b.material(Material("tyre", (0.05, 0.05, 0.05), "noise", 0.03, 0.1, (0, 0, 1),
                                    uniform(rng, mc.rubber_reflectivity))),
    })
    fresh: dict[str, Callable[[], Material]] = {
        "coat": lambda: Material("coat", dark(rng), "noise", 0.08, 0.15, (0, 0, 1),
                                 uniform(rng, mc.cloth_reflectivity)),
        "bin": lambda: plain("bin", vivid(rng) if rng.random() < 0.5 else pastel(rng, 0.25, 0.8),
                             uniform(rng, mc.furniture_reflectivity)),
        "board": lambda: plain("board", pastel(rng, 0.8, 0.97) if rng.random() < 0.6 else vivid(rng),
                               uniform(rng, mc.furniture_reflectivity)),
        "sign": lambda: plain("sign", vivid(rng), uniform(rng, mc.sign_reflectivity)),
    }
    return Palette(b, ids, fresh)


def add_prop(b: Builder, pal: Palette, prop: P.Prop, x: float, y: float, z: float, yaw: float) -> None:
    """Add ``prop`` standing on ``(x, y, z)`` (world) with heading ``yaw``; its footprint blocks walkers."""
    instance: dict[str, int] = {}
    for part in prop.placed(x, y, z, yaw):
        b.add(part.mesh, pal(part.material, instance))
    b.tally(prop.kind)
    b.block(*prop.footprint(x, y, yaw))


def place_prop(b: Builder, pal: Palette, rect: tuple[float, float, float, float], prop: P.Prop, gap: float,
               along_wall: bool, margin: float, z: float = 0.0) -> bool:
    """Find a free spot for ``prop`` in the world rectangle ``rect`` (see :func:`place_in`) and add it there.

    Against a wall the prop is turned parallel or perpendicular to it, elsewhere its heading is uniform.
    """
    yaw = float(b.rng.integers(4)) * np.pi / 2 if along_wall else uniform(b.rng, (-np.pi, np.pi))
    hx, hy = P.aabb_half_extent(prop.half_extent, yaw)
    pos = place_in(b, rect, 2 * hx, 2 * hy, gap, along_wall, margin)
    if pos is None:
        return False
    add_prop(b, pal, prop, pos[0], pos[1], z, yaw)
    return True


# Indoor prop builders: sizes drawn from FurnitureConfig (also used outdoors for bins, bicycles and signs).
PROP_BUILDERS: dict[str, Callable[[np.random.Generator, FurnitureConfig], P.Prop]] = {
    "coat_rack": lambda rng, fc: P.coat_rack(rng, uniform(rng, fc.coat_rack_height), randint(rng, fc.coats_per_rack)),
    "floor_lamp": lambda rng, fc: P.floor_lamp(rng, uniform(rng, fc.floor_lamp_height)),
    "bin": lambda rng, fc: P.waste_bin(rng, uniform(rng, fc.bin_height), uniform(rng, fc.bin_diameter)),
    "bicycle": lambda rng, fc: P.bicycle(rng, uniform(rng, fc.bicycle_wheel_diameter)),
    "sign": lambda rng, fc: P.standing_sign(rng, uniform(rng, fc.sign_width), uniform(rng, fc.sign_height)),
}


# ------------------------------------------------------------------------------------------------------ finish
def nav_grid(b: Builder, L: float, W: float) -> NavGrid:
    """Occupancy grid of ``[0, L] x [0, W]`` (one cell of border) blocked by the builder's footprints."""
    cell = b.cfg.furniture.nav_cell
    nx, ny = int(np.ceil(L / cell)) + 2, int(np.ceil(W / cell)) + 2
    origin = np.array([-cell, -cell])
    occ = np.zeros((nx, ny), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    xs = origin[0] + (np.arange(nx) + 0.5) * cell
    ys = origin[1] + (np.arange(ny) + 0.5) * cell
    occ |= (xs[:, None] <= 0) | (xs[:, None] >= L) | (ys[None, :] <= 0) | (ys[None, :] >= W)
    for x0, y0, x1, y1 in b.footprints + b.nav_blocks:
        occ |= (xs[:, None] >= x0) & (xs[:, None] <= x1) & (ys[None, :] >= y0) & (ys[None, :] <= y1)
    dist = ndimage.distance_transform_edt(~occ) * cell
    return NavGrid(origin=origin, cell=cell, free=~occ, dist=dist)


def finish(b: Builder, kind: str, L: float, W: float, ceiling: float | None, chairs: list[Chair]) -> StaticScene:
    """Merge the builder's meshes and make the navigation grid; ``ceiling`` None: the top of the tallest object."""
    mesh, src = M.merge(b.meshes)
    tri_mat = np.asarray(b.mat_of_mesh, dtype=np.int32)[src]
    nav = nav_grid(b, L, W)
    H = float(mesh.vertices[:, 2].max()) if ceiling is None else ceiling
    log.debug("scene %s %.1f x %.1f x %.1f m: %s", kind, L, W, H, b.counts)
    return StaticScene(kind=kind, length=L, width=W, ceiling=H, mesh=mesh, tri_material=tri_mat,
                       materials=b.materials, chairs=chairs, nav=nav, object_counts=b.counts)
