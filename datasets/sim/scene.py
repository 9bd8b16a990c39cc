"""Random static scenes: an indoor room or corridor (walls, floor, ceiling, doors, furniture, props) or an
outdoor-like open area (ground, facades and low walls with gaps, pavements with kerbs, street furniture).

World frame: floor / ground top at ``z = 0``, the walkable area spans ``[0, length] x [0, width]`` in (x, y),
metres. A :class:`StaticScene` holds the merged static mesh with a material id per triangle, the chairs people
may sit on, and a navigation occupancy grid (free space for walkers and the robot, with a distance map to
obstacles). Props (hard negatives: coat racks, lamps, bins, bicycles, signs, trees, bushes, bollards, cars,
poles) come from :mod:`datasets.sim.props`; they block the grid like furniture, so people walk around them.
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

__all__ = ["Chair", "NavGrid", "StaticScene", "build_static_scene"]

log = logging.getLogger(__name__)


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


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _count(rng: np.random.Generator, r: tuple[float, float], scale: float) -> int:
    return int(rng.poisson(max(0.0, _u(rng, r) * scale)))


def _int(rng: np.random.Generator, r: tuple[float, float]) -> int:
    """An integer drawn uniformly in ``[low, high]``."""
    return int(rng.integers(int(r[0]), int(r[1]) + 1))


def _pastel(rng: np.random.Generator, lo: float = 0.55, hi: float = 0.92) -> tuple[float, float, float]:
    base = rng.uniform(lo, hi)
    tint = rng.normal(0, 0.06, 3)
    return tuple(np.clip(base + tint, 0.05, 1.0).tolist())


def _dark(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(np.clip(rng.uniform(0.08, 0.55) + rng.normal(0, 0.08, 3), 0.03, 1.0).tolist())


def _vivid(rng: np.random.Generator) -> tuple[float, float, float]:
    """A saturated random colour (bike frames, bins, sign plates)."""
    return tuple(np.clip(rng.dirichlet((0.7, 0.7, 0.7)) * rng.uniform(1.0, 2.2), 0.03, 0.95).tolist())


class _Builder:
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


def _materials(b: _Builder) -> dict[str, int]:
    cfg, rng = b.cfg.materials, b.rng
    tex = lambda: (_u(rng, cfg.texture_scale), _u(rng, cfg.texture_contrast))  # noqa: E731
    s, c = tex()
    ids = {
        "wall": b.material(Material("wall", _pastel(rng), rng.choice(["noise", "stripes", "plain"]), s * 2, c * 0.5,
                                    (1.0, 0.0, 0.0) if rng.random() < 0.5 else (0.0, 0.0, 1.0),
                                    _u(rng, cfg.wall_reflectivity), texture_phase=_u(rng, (0, 6.28)))),
        "floor": b.material(Material("floor", _pastel(rng, 0.25, 0.7), rng.choice(["tiles", "noise", "wood"]),
                                     _u(rng, (0.3, 0.8)), _u(rng, (0.1, 0.35)), (0.0, 0.0, 1.0) if rng.random() < 0.7
                                     else (1.0, 0.0, 0.0), _u(rng, cfg.floor_reflectivity))),
        "ceiling": b.material(Material("ceiling", _pastel(rng, 0.8, 0.95), "tiles", 0.6, 0.1, (0.0, 0.0, 1.0),
                                       _u(rng, cfg.wall_reflectivity))),
        "door": b.material(Material("door", _dark(rng), "wood", 0.08, 0.15, (0.0, 0.0, 1.0),
                                    _u(rng, cfg.furniture_reflectivity))),
        "pillar": b.material(Material("pillar", _pastel(rng, 0.5, 0.9), "noise", 0.4, 0.08, (0, 0, 1),
                                      _u(rng, cfg.wall_reflectivity))),
        "table": b.material(Material("table", _pastel(rng, 0.3, 0.8), "wood", 0.05, 0.2, (1.0, 0.0, 0.0),
                                     _u(rng, cfg.furniture_reflectivity))),
        "metal": b.material(Material("metal", _pastel(rng, 0.2, 0.6), "plain", 1.0, 0.0, (0, 0, 1),
                                     _u(rng, cfg.furniture_reflectivity))),
        "cabinet": b.material(Material("cabinet", _pastel(rng, 0.3, 0.9), "wood", 0.1, 0.12, (0.0, 0.0, 1.0),
                                       _u(rng, cfg.furniture_reflectivity))),
        "chair": b.material(Material("chair", _dark(rng), "noise", 0.05, 0.1, (0, 0, 1),
                                     _u(rng, cfg.furniture_reflectivity))),
        "pot": b.material(Material("pot", _dark(rng), "plain", 1.0, 0.0, (0, 0, 1), _u(rng, cfg.furniture_reflectivity))),
        "leaves": b.material(Material("leaves", (0.12 + 0.1 * rng.random(), 0.35 + 0.2 * rng.random(), 0.1),
                                      "noise", 0.06, 0.35, (0, 0, 1), 0.3)),
        "glass": b.material(_glass_material(cfg)),
        "frame": b.material(Material("frame", _pastel(rng, 0.2, 0.5), "plain", 1.0, 0.0, (0, 0, 1), 0.5)),
    }
    return ids


def _plain(name: str, rgb: tuple[float, float, float], reflectivity: float) -> Material:
    """An untextured material (metal, paint, plastic)."""
    return Material(name, rgb, "plain", 1.0, 0.0, (0, 0, 1), reflectivity)


def _glass_material(cfg: MaterialConfig) -> Material:
    """See-through glass (panels, windows): low LiDAR return probability, tinted for the cameras."""
    return Material("glass", cfg.glass_tint, "plain", 1.0, 0.0, (0, 0, 1), cfg.glass_reflectivity,
                    return_prob=cfg.glass_return_prob, glass=True)


def _shell(b: _Builder, L: float, W: float, H: float, mats: dict[str, int]) -> None:
    t = b.cfg.room.wall_thickness
    b.add(M.box((L + 2 * t, W + 2 * t, 0.1), (L / 2, W / 2, -0.05)), mats["floor"], "floor")
    b.add(M.box((L + 2 * t, W + 2 * t, 0.1), (L / 2, W / 2, H + 0.05)), mats["ceiling"], "ceiling")
    for cx, cy, sx, sy in ((L / 2, -t / 2, L + 2 * t, t), (L / 2, W + t / 2, L + 2 * t, t),
                           (-t / 2, W / 2, t, W), (L + t / 2, W / 2, t, W)):
        b.add(M.box((sx, sy, H), (cx, cy, H / 2)), mats["wall"], "wall")
    # Doors: panels slightly proud of the wall's inner face (closed; not passable).
    rc = b.cfg.room
    walls = [("y0", L), ("y1", L), ("x0", W), ("x1", W)]
    for name, span in walls:
        n = int(b.rng.integers(int(rc.doors_per_wall[0]), int(rc.doors_per_wall[1]) + 1))
        for _ in range(n):
            dw, dh = _u(b.rng, rc.door_width), _u(b.rng, rc.door_height)
            if span < dw + 1.0:
                continue
            s = _u(b.rng, (0.5 + dw / 2, span - 0.5 - dw / 2))
            proud, thick = 0.02, 0.04
            geom = {"y0": ((s, proud - thick / 2), (dw, thick)), "y1": ((s, W - proud + thick / 2), (dw, thick)),
                    "x0": ((proud - thick / 2, s), (thick, dw)), "x1": ((L - proud + thick / 2, s), (thick, dw))}
            (cx, cy), (sx, sy) = geom[name]
            b.add(M.box((sx, sy, dh), (cx, cy, dh / 2)), mats["door"], "door")
            # frame around the door
            fw = 0.06
            along_x = name in ("y0", "y1")
            for sgn in (-1, 1):
                off = sgn * (dw / 2 + fw / 2)
                fc = (cx + off, cy) if along_x else (cx, cy + off)
                fs = (fw, sy * 1.5) if along_x else (sx * 1.5, fw)
                b.add(M.box((fs[0], fs[1], dh + fw), (fc[0], fc[1], (dh + fw) / 2)), mats["frame"])
            b.add(M.box(((dw + 2 * fw) if along_x else sx * 1.5, sy * 1.5 if along_x else (dw + 2 * fw), fw),
                        (cx, cy, dh + fw / 2)), mats["frame"])
            # handle
            hc = (cx + 0.38 * dw, cy + (0.03 if name == "y0" else -0.03)) if along_x else \
                (cx + (0.03 if name == "x0" else -0.03), cy + 0.38 * dw)
            b.add(M.box((0.12, 0.04, 0.03) if along_x else (0.04, 0.12, 0.03), (hc[0], hc[1], 1.0)), mats["metal"])


def _place(b: _Builder, L: float, W: float, sx: float, sy: float, gap: float, along_wall: bool) -> tuple[float, float] | None:
    return _place_in(b, (0.0, 0.0, L, W), sx, sy, gap, along_wall, b.cfg.furniture.wall_clearance)


def _place_in(b: _Builder, rect: tuple[float, float, float, float], sx: float, sy: float, gap: float,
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
            x = _u(b.rng, (sx / 2 + 0.1, max(sx / 2 + 0.11, L - sx / 2 - 0.1)))
            y = _u(b.rng, (sy / 2 + 0.1, max(sy / 2 + 0.11, W - sy / 2 - 0.1)))
            x, y = ((x, sy / 2 + inset), (x, W - sy / 2 - inset), (sx / 2 + inset, y), (L - sx / 2 - inset, y))[side]
        else:
            if L - 2 * m - sx <= 0 or W - 2 * m - sy <= 0:
                return None
            x = _u(b.rng, (m + sx / 2, L - m - sx / 2))
            y = _u(b.rng, (m + sy / 2, W - m - sy / 2))
        x, y = x + x0, y + y0
        if not b.overlaps(x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2, gap):
            return x, y
    return None


def _pillar(b: _Builder, L: float, W: float, H: float, mats: dict[str, int]) -> None:
    s = _u(b.rng, b.cfg.furniture.pillar_size)
    pos = _place(b, L, W, s, s, 1.2, along_wall=False)
    if pos is None:
        return
    if b.rng.random() < 0.5:
        b.add(M.box((s, s, H), (pos[0], pos[1], H / 2)), mats["pillar"], "pillar")
    else:
        cyl = M.tapered_cylinder(H, (s / 2, s / 2), (s / 2, s / 2), n_seg=16)
        b.add(M.transform(cyl, _T(pos[0], pos[1], H)), mats["pillar"], "pillar")
    b.block(pos[0] - s / 2, pos[1] - s / 2, pos[0] + s / 2, pos[1] + s / 2)


def _T(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return M.pose(x, y, z, yaw)


def _chair(b: _Builder, x: float, y: float, yaw: float, mats: dict[str, int]) -> Chair:
    seat_h, seat = 0.45, 0.44
    parts = [M.box((seat, seat, 0.05), (0, 0, seat_h - 0.025)),
             M.box((0.05, seat, 0.45), (-seat / 2 + 0.025, 0, seat_h + 0.225))]
    for dx in (-1, 1):
        for dy in (-1, 1):
            parts.append(M.box((0.04, 0.04, seat_h - 0.05), (dx * (seat / 2 - 0.03), dy * (seat / 2 - 0.03),
                                                              (seat_h - 0.05) / 2)))
    mesh, _ = M.merge(parts)
    b.add(M.transform(mesh, _T(x, y, 0.0, yaw)), mats["chair"], "chair")
    b.block(x - seat / 2, y - seat / 2, x + seat / 2, y + seat / 2)
    return Chair(position=np.array([x, y, seat_h]), yaw=yaw, seat_height=seat_h)


def _table(b: _Builder, L: float, W: float, mats: dict[str, int], chairs: list[Chair]) -> None:
    fc = b.cfg.furniture
    sx, sy = _u(b.rng, fc.table_size), _u(b.rng, (0.7, 1.0))
    if b.rng.random() < 0.5:
        sx, sy = sy, sx
    h = _u(b.rng, fc.table_height)
    pos = _place(b, L, W, sx + 1.2, sy + 1.2, 0.9, along_wall=False)
    if pos is None:
        return
    x, y = pos
    parts = [M.box((sx, sy, 0.04), (x, y, h - 0.02))]
    for dx in (-1, 1):
        for dy in (-1, 1):
            parts.append(M.box((0.05, 0.05, h - 0.04), (x + dx * (sx / 2 - 0.06), y + dy * (sy / 2 - 0.06), (h - 0.04) / 2)))
    top, _ = M.merge(parts[:1])
    legs, _ = M.merge(parts[1:])
    b.add(top, mats["table"], "table")
    b.add(legs, mats["metal"])
    b.block(x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2)
    n_ch = int(b.rng.integers(int(fc.chairs_per_table[0]), int(fc.chairs_per_table[1]) + 1))
    sides = b.rng.permutation(4)[:n_ch]
    for side in sides:
        # chair beside the table, facing it (+x of the chair points to the table)
        off = 0.45
        cx, cy, yaw = ((x - sx / 2 - off, y, 0.0), (x + sx / 2 + off, y, np.pi),
                       (x, y - sy / 2 - off, np.pi / 2), (x, y + sy / 2 + off, -np.pi / 2))[int(side)]
        chairs.append(_chair(b, cx, cy, yaw, mats))


def _cabinet(b: _Builder, L: float, W: float, mats: dict[str, int]) -> None:
    fc = b.cfg.furniture
    sx, sy, h = _u(b.rng, fc.cabinet_size), _u(b.rng, (0.35, 0.6)), _u(b.rng, fc.cabinet_height)
    if b.rng.random() < 0.5:
        sx, sy = sy, sx
    pos = _place(b, L, W, sx, sy, 0.3, along_wall=True)
    if pos is None:
        return
    b.add(M.box((sx, sy, h), (pos[0], pos[1], h / 2)), mats["cabinet"], "cabinet")
    b.block(pos[0] - sx / 2, pos[1] - sy / 2, pos[0] + sx / 2, pos[1] + sy / 2)


def _plant(b: _Builder, L: float, W: float, mats: dict[str, int]) -> None:
    h = _u(b.rng, b.cfg.furniture.plant_height)
    r = 0.18 + 0.1 * b.rng.random()
    pos = _place(b, L, W, 2 * r + 0.2, 2 * r + 0.2, 0.4, along_wall=b.rng.random() < 0.6)
    if pos is None:
        return
    x, y = pos
    pot_h = 0.25 + 0.15 * b.rng.random()
    b.add(M.transform(M.tapered_cylinder(pot_h, (r, r), (r * 0.75, r * 0.75), n_seg=12), _T(x, y, pot_h)), mats["pot"],
          "plant")
    leaves = []
    for _ in range(int(b.rng.integers(3, 7))):
        c = np.array([x, y, pot_h + (h - pot_h) * (0.3 + 0.6 * b.rng.random())]) + np.r_[b.rng.normal(0, r * 0.5, 2), 0]
        rad = np.array([r, r, r * 1.3]) * (0.7 + 0.6 * b.rng.random())
        leaves.append(M.ellipsoid(rad, c, n_lat=5, n_lon=7))
    mesh, _ = M.merge(leaves)
    b.add(mesh, mats["leaves"])
    b.block(x - r * 1.5, y - r * 1.5, x + r * 1.5, y + r * 1.5)


def _glass(b: _Builder, L: float, W: float, mats: dict[str, int]) -> None:
    fc = b.cfg.furniture
    ln, h = _u(b.rng, fc.glass_panel_length), _u(b.rng, fc.glass_panel_height)
    along_x = b.rng.random() < 0.5
    sx, sy = (ln, 0.02) if along_x else (0.02, ln)
    pos = _place(b, L, W, sx, sy, 1.0, along_wall=False)
    if pos is None:
        pos = _place(b, L, W, sx, sy, 0.8, along_wall=True)
    if pos is None:
        return
    x, y = pos
    b.add(M.box((sx, sy, h), (x, y, h / 2)), mats["glass"], "glass")
    # a thin metal rail at the bottom and top (the visible frame of the panel)
    b.add(M.box((sx + 0.04, sy + 0.04, 0.05), (x, y, 0.025)), mats["frame"])
    b.add(M.box((sx + 0.04, sy + 0.04, 0.04), (x, y, h + 0.02)), mats["frame"])
    b.block(x - sx / 2 - 0.05, y - sy / 2 - 0.05, x + sx / 2 + 0.05, y + sy / 2 + 0.05)


# ------------------------------------------------------------------------------------------------------ props
class _Palette:
    """Material ids by key: ``shared`` materials were made once; ``fresh`` keys get a new material per object
    (a colour per car, coat, bin or facade)."""

    def __init__(self, b: _Builder, shared: dict[str, int], fresh: dict[str, Callable[[], Material]]) -> None:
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


def _prop_palette(b: _Builder, shared: dict[str, int]) -> _Palette:
    """The scene's materials (``shared``) plus those of the props (metal poles, shades, tyres, coats, bins ...)."""
    mc, rng = b.cfg.materials, b.rng
    ids = dict(shared)
    ids.update({
        "pole": b.material(_plain("pole", _pastel(rng, 0.25, 0.8), _u(rng, mc.pole_reflectivity))),
        "shade": b.material(Material("shade", _pastel(rng, 0.6, 0.95), "noise", 0.05, 0.1, (0, 0, 1),
                                     _u(rng, mc.furniture_reflectivity))),
        "bike_frame": b.material(_plain("bike_frame", _vivid(rng), _u(rng, mc.pole_reflectivity))),
        "tyre": b.material(Material("tyre", (0.05, 0.05, 0.05), "noise", 0.03, 0.1, (0, 0, 1),
                                    _u(rng, mc.rubber_reflectivity))),
    })
    fresh: dict[str, Callable[[], Material]] = {
        "coat": lambda: Material("coat", _dark(rng), "noise", 0.08, 0.15, (0, 0, 1), _u(rng, mc.cloth_reflectivity)),
        "bin": lambda: _plain("bin", _vivid(rng) if rng.random() < 0.5 else _pastel(rng, 0.25, 0.8),
                             _u(rng, mc.furniture_reflectivity)),
        "board": lambda: _plain("board", _pastel(rng, 0.8, 0.97) if rng.random() < 0.6 else _vivid(rng),
                               _u(rng, mc.furniture_reflectivity)),
        "sign": lambda: _plain("sign", _vivid(rng), _u(rng, mc.sign_reflectivity)),
    }
    return _Palette(b, ids, fresh)


def _add_prop(b: _Builder, pal: _Palette, prop: P.Prop, x: float, y: float, z: float, yaw: float) -> None:
    """Add ``prop`` standing on ``(x, y, z)`` (world) with heading ``yaw``; its footprint blocks walkers."""
    instance: dict[str, int] = {}
    for part in prop.placed(x, y, z, yaw):
        b.add(part.mesh, pal(part.material, instance))
    b.tally(prop.kind)
    b.block(*prop.footprint(x, y, yaw))


def _place_prop(b: _Builder, pal: _Palette, rect: tuple[float, float, float, float], prop: P.Prop, gap: float,
                along_wall: bool, margin: float, z: float = 0.0) -> bool:
    """Find a free spot for ``prop`` in the world rectangle ``rect`` (see :func:`_place_in`) and add it there.

    Against a wall the prop is turned parallel or perpendicular to it, elsewhere its heading is uniform.
    """
    yaw = float(b.rng.integers(4)) * np.pi / 2 if along_wall else _u(b.rng, (-np.pi, np.pi))
    hx, hy = P.aabb_half_extent(prop.half_extent, yaw)
    pos = _place_in(b, rect, 2 * hx, 2 * hy, gap, along_wall, margin)
    if pos is None:
        return False
    _add_prop(b, pal, prop, pos[0], pos[1], z, yaw)
    return True


# Indoor prop builders: sizes drawn from FurnitureConfig (also used outdoors for bins, bicycles and signs).
_PROP_BUILDERS: dict[str, Callable[[np.random.Generator, FurnitureConfig], P.Prop]] = {
    "coat_rack": lambda rng, fc: P.coat_rack(rng, _u(rng, fc.coat_rack_height), _int(rng, fc.coats_per_rack)),
    "floor_lamp": lambda rng, fc: P.floor_lamp(rng, _u(rng, fc.floor_lamp_height)),
    "bin": lambda rng, fc: P.waste_bin(rng, _u(rng, fc.bin_height), _u(rng, fc.bin_diameter)),
    "bicycle": lambda rng, fc: P.bicycle(rng, _u(rng, fc.bicycle_wheel_diameter)),
    "sign": lambda rng, fc: P.standing_sign(rng, _u(rng, fc.sign_width), _u(rng, fc.sign_height)),
}
# (kind, FurnitureConfig count field, probability of standing against a wall)
_INDOOR_PROPS = (("coat_rack", "coat_racks_per_100m2", 0.5), ("floor_lamp", "floor_lamps_per_100m2", 0.6),
                 ("bin", "bins_per_100m2", 0.6), ("bicycle", "bicycles_per_100m2", 0.8),
                 ("sign", "signs_per_100m2", 0.3))


def _indoor_props(b: _Builder, L: float, W: float, area: float, pal: _Palette) -> None:
    """Coat racks, floor lamps, bins, bicycles and signs: ``FurnitureConfig.*_per_100m2`` times ``area``."""
    fc = b.cfg.furniture
    for kind, rate, wall_prob in _INDOOR_PROPS:
        for _ in range(_count(b.rng, getattr(fc, rate), area)):
            prop = _PROP_BUILDERS[kind](b.rng, fc)
            along = b.rng.random() < wall_prob
            _place_prop(b, pal, (0.0, 0.0, L, W), prop, fc.prop_gap, along, fc.wall_clearance)


# ---------------------------------------------------------------------------------------------------- outdoor
_SIDES = ("y0", "y1", "x0", "x1")  # the area's edges: y = 0, y = W, x = 0, x = L
_CAR_COLOURS = ((0.9, 0.9, 0.9), (0.6, 0.62, 0.65), (0.3, 0.31, 0.33), (0.05, 0.05, 0.06), (0.55, 0.06, 0.05),
                (0.08, 0.15, 0.45), (0.2, 0.3, 0.2), (0.75, 0.7, 0.6))


def _side_point(side: str, L: float, W: float, s: float, n: float) -> tuple[float, float]:
    """World (x, y) of the point ``s`` metres along edge ``side`` and ``n`` metres inward (negative: outside)."""
    return {"y0": (s, n), "y1": (s, W - n), "x0": (n, s), "x1": (L - n, s)}[side]


def _side_rect(side: str, L: float, W: float, s0: float, s1: float, n0: float, n1: float
               ) -> tuple[float, float, float, float]:
    """World rectangle (x0, y0, x1, y1) spanning ``[s0, s1]`` along edge ``side`` and ``[n0, n1]`` inward."""
    (ax, ay), (bx, by) = _side_point(side, L, W, s0, n0), _side_point(side, L, W, s1, n1)
    return min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)


def _side_yaw(side: str) -> float:
    """Heading (rad) along edge ``side``."""
    return 0.0 if side[0] == "y" else np.pi / 2


def _rect_box(rect: tuple[float, float, float, float], z0: float, z1: float) -> M.Mesh:
    """Axis-aligned box over the world rectangle ``rect`` from ``z0`` to ``z1``."""
    x0, y0, x1, y1 = rect
    return M.box((x1 - x0, y1 - y0, z1 - z0), ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))


def _inside(rect: tuple[float, float, float, float], region: tuple[float, float, float, float]) -> bool:
    """True when the rectangle ``rect`` lies within ``region`` (both (x0, y0, x1, y1))."""
    return rect[0] >= region[0] and rect[1] >= region[1] and rect[2] <= region[2] and rect[3] <= region[3]


@dataclass
class _Layout:
    """An outdoor area ``[0, L] x [0, W]``: pavement depth per edge that has one (its inner edge is a kerb of
    height ``kerb``), and the walkable open rectangle between the pavements."""

    L: float
    W: float
    pavements: dict[str, float]
    kerb: float

    @property
    def open_rect(self) -> tuple[float, float, float, float]:
        p = self.pavements
        return p.get("x0", 0.0), p.get("y0", 0.0), self.L - p.get("x1", 0.0), self.W - p.get("y1", 0.0)

    def open_extent(self, side: str) -> tuple[float, float]:
        """The open rectangle's extent along edge ``side`` (metres along it)."""
        x0, y0, x1, y1 = self.open_rect
        return (x0, x1) if side[0] == "y" else (y0, y1)

    def pavement_rect(self, side: str) -> tuple[float, float, float, float]:
        """World rectangle of the pavement along ``side``."""
        span = self.L if side[0] == "y" else self.W
        return _side_rect(side, self.L, self.W, 0.0, span, 0.0, self.pavements[side])


def _car_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """One of the common car colours, slightly jittered."""
    base = np.asarray(_CAR_COLOURS[int(rng.integers(len(_CAR_COLOURS)))])
    return tuple(np.clip(base + rng.normal(0, 0.03, 3), 0.02, 0.98).tolist())


def _outdoor_palette(b: _Builder) -> _Palette:
    """Materials of an outdoor scene: ground, pavement, kerb, walls, vegetation, street furniture, cars."""
    mc, rng = b.cfg.materials, b.rng
    green = lambda: (0.08 + 0.12 * rng.random(), 0.25 + 0.25 * rng.random(), 0.05 + 0.1 * rng.random())  # noqa: E731
    concrete = lambda: _u(rng, mc.concrete_reflectivity)  # noqa: E731
    shared = {
        "ground": b.material(Material("ground", _pastel(rng, 0.15, 0.4), str(rng.choice(["noise", "tiles"])),
                                      _u(rng, (0.3, 1.2)), _u(rng, (0.05, 0.25)), (0, 0, 1),
                                      _u(rng, mc.ground_reflectivity))),
        "pavement": b.material(Material("pavement", _pastel(rng, 0.4, 0.75), "tiles", _u(rng, (0.3, 0.6)), 0.15,
                                        (0, 0, 1), concrete())),
        "kerb": b.material(Material("kerb", _pastel(rng, 0.55, 0.85), "noise", 0.2, 0.1, (0, 0, 1), concrete())),
        "low_wall": b.material(Material("low_wall", _pastel(rng, 0.35, 0.8), "noise", 0.3, 0.12, (0, 0, 1),
                                        concrete())),
        "bark": b.material(Material("bark", tuple((np.array([0.3, 0.2, 0.12]) * rng.uniform(0.6, 1.3)).tolist()),
                                    "noise", 0.05, 0.3, (0, 0, 1), _u(rng, mc.bark_reflectivity))),
        "canopy": b.material(Material("canopy", green(), "noise", 0.15, 0.35, (0, 0, 1),
                                      _u(rng, mc.vegetation_reflectivity))),
        "bush": b.material(Material("bush", green(), "noise", 0.08, 0.35, (0, 0, 1),
                                    _u(rng, mc.vegetation_reflectivity))),
        "bollard": b.material(_plain("bollard", _dark(rng), _u(rng, mc.pole_reflectivity))),
        "reflector": b.material(_plain("reflector", (0.9, 0.9, 0.85) if rng.random() < 0.6 else (0.8, 0.1, 0.08),
                                      _u(rng, mc.sign_reflectivity))),
        "lamp": b.material(_plain("lamp", _pastel(rng, 0.5, 0.9), _u(rng, mc.pole_reflectivity))),
        "car_interior": b.material(Material("car_interior", _dark(rng), "noise", 0.05, 0.1, (0, 0, 1),
                                            _u(rng, mc.rubber_reflectivity))),
        "glass": b.material(_glass_material(mc)),
    }
    pal = _prop_palette(b, shared)
    pal.fresh.update({
        "facade": lambda: Material("facade", _pastel(rng, 0.35, 0.9), str(rng.choice(["noise", "stripes", "plain"])),
                                   _u(rng, mc.texture_scale) * 2, _u(rng, mc.texture_contrast) * 0.5, (0, 0, 1),
                                   _u(rng, mc.facade_reflectivity), texture_phase=_u(rng, (0, 6.28))),
        "car_paint": lambda: _plain("car_paint", _car_colour(rng), _u(rng, mc.car_paint_reflectivity)),
    })
    return pal


def _ground_and_pavements(b: _Builder, pal: _Palette) -> _Layout:
    """The ground plane (reaching ``ground_margin`` beyond the area) and raised pavements with kerbs along
    ``kerb_sides`` edges; pavements are not walkable (blocked for the navigation grid only)."""
    oc, rng = b.cfg.outdoor, b.rng
    L, W = _u(rng, oc.length), _u(rng, oc.width)
    if rng.random() < 0.5:
        L, W = W, L
    m = oc.ground_margin
    b.add(M.box((L + 2 * m, W + 2 * m, 0.1), (L / 2, W / 2, -0.05)), pal("ground"), "ground")
    n = min(len(_SIDES), _int(rng, oc.kerb_sides))
    sides = [str(s) for s in rng.permutation(_SIDES)[:n]]
    lay = _Layout(L, W, {s: _u(rng, oc.pavement_depth) for s in sides}, _u(rng, oc.kerb_height))
    for side, depth in lay.pavements.items():
        rect = lay.pavement_rect(side)
        b.add(_rect_box(rect, -0.05, lay.kerb), pal("pavement"), "pavement")
        s0, s1 = lay.open_extent(side)
        b.add(_rect_box(_side_rect(side, L, W, s0, s1, depth - 0.15, depth), -0.05, lay.kerb + 0.01), pal("kerb"),
              "kerb")
        b.block(*rect, solid=False)
    return lay


def _edges(b: _Builder, lay: _Layout, pal: _Palette) -> None:
    """Each edge cut into segments: a building facade, a low wall or a gap (outside the area, inner faces on it)."""
    oc, rng = b.cfg.outdoor, b.rng
    for side in _SIDES:
        span = lay.L if side[0] == "y" else lay.W
        s = 0.0
        while s < span - 0.5:
            seg = min(_u(rng, oc.segment_length), span - s)
            u = rng.random()
            if u < oc.facade_prob:
                _facade(b, lay, side, s, s + seg, pal)
            elif u < oc.facade_prob + oc.low_wall_prob:
                t, h = _u(rng, (0.2, 0.35)), _u(rng, oc.low_wall_height)
                b.add(_rect_box(_side_rect(side, lay.L, lay.W, s, s + seg, -t, 0.0), -0.05, h), pal("low_wall"),
                      "low_wall")
            else:
                b.tally("gap")
            s += seg


def _facade(b: _Builder, lay: _Layout, side: str, s0: float, s1: float, pal: _Palette) -> None:
    """One building facade over ``[s0, s1]`` of ``side``, with glass windows and pilasters on some."""
    oc, rng = b.cfg.outdoor, b.rng
    h, t = _u(rng, oc.facade_height), _u(rng, oc.facade_thickness)
    mat = pal("facade")
    b.add(_rect_box(_side_rect(side, lay.L, lay.W, s0, s1, -t, 0.0), -0.05, h), mat, "facade")
    if rng.random() < oc.window_prob:
        _windows(b, lay, side, s0, s1, h, pal("glass"))
    if rng.random() < oc.pilaster_prob:
        _pilasters(b, lay, side, s0, s1, h, mat)


def _windows(b: _Builder, lay: _Layout, side: str, s0: float, s1: float, h: float, glass: int) -> None:
    """Rows of glass panes 2 cm proud of a facade, one row per storey."""
    rng = b.rng
    pw, ph = _u(rng, (0.9, 1.6)), _u(rng, (1.1, 1.6))
    pitch = pw + _u(rng, (0.6, 1.5))
    n = int((s1 - s0 - 0.4) // pitch)
    storey, z = _u(rng, (3.0, 3.5)), _u(rng, (0.7, 1.0))
    start = (s0 + s1) / 2 - (n - 1) * pitch / 2
    while n > 0 and z + ph < h - 0.3:
        for k in range(n):
            c = start + k * pitch
            b.add(_rect_box(_side_rect(side, lay.L, lay.W, c - pw / 2, c + pw / 2, 0.0, 0.02), z, z + ph), glass,
                  "window")
        z += storey


def _pilasters(b: _Builder, lay: _Layout, side: str, s0: float, s1: float, h: float, mat: int) -> None:
    """Full-height columns standing 0.1-0.3 m proud of a facade at a regular pitch (they block walkers)."""
    rng = b.rng
    pitch, w, proud = _u(rng, (2.5, 5.0)), _u(rng, (0.25, 0.5)), _u(rng, (0.1, 0.3))
    c = s0 + w / 2 + 0.1
    while c + w / 2 < s1:
        rect = _side_rect(side, lay.L, lay.W, c - w / 2, c + w / 2, -0.05, proud)
        b.add(_rect_box(rect, -0.05, h), mat, "pilaster")
        b.block(*rect)
        c += pitch


def _parked_cars(b: _Builder, lay: _Layout, pal: _Palette) -> None:
    """``outdoor.cars`` cars parked in a row along one or two edges, kerb edges first."""
    oc, rng = b.cfg.outdoor, b.rng
    n = _int(rng, oc.cars)
    kerbs = [s for s in _SIDES if s in lay.pavements]
    others = [s for s in _SIDES if s not in lay.pavements]
    sides = [str(s) for s in rng.permutation(kerbs)] + [str(s) for s in rng.permutation(others)]
    placed = 0
    for side in sides[:1 if rng.random() < 0.6 else 2]:
        placed += _car_row(b, lay, pal, side, n - placed)


def _car_row(b: _Builder, lay: _Layout, pal: _Palette, side: str, n: int) -> int:
    """Up to ``n`` cars along ``side`` (next to its kerb or its edge), gaps ``car_gap``; returns how many."""
    oc, rng = b.cfg.outdoor, b.rng
    s0, s1 = lay.open_extent(side)
    inward = lay.pavements.get(side, 0.0)
    s, k = s0 + _u(rng, (0.5, 3.0)), 0
    while k < n:
        car = P.car(rng, _u(rng, oc.car_length), _u(rng, oc.car_width), _u(rng, oc.car_height))
        hx, hy = car.half_extent
        if s + 2 * hx > s1 - 0.3:
            break
        x, y = _side_point(side, lay.L, lay.W, s + hx, inward + _u(rng, (0.15, 0.4)) + hy)
        yaw = _side_yaw(side) + (np.pi if rng.random() < 0.5 else 0.0)
        if not b.overlaps(*car.footprint(x, y, yaw), 0.1):
            _add_prop(b, pal, car, x, y, 0.0, yaw)
            k += 1
        s += 2 * hx + _u(rng, oc.car_gap)
    return k


def _bollard_rows(b: _Builder, lay: _Layout, pal: _Palette, area: float) -> None:
    """Rows of bollards: along a kerb on the pavement, or on an axis-aligned line across the open area."""
    oc, rng = b.cfg.outdoor, b.rng
    for _ in range(_count(rng, oc.bollard_rows_per_100m2, area)):
        n, step = _int(rng, oc.bollards_per_row), _u(rng, oc.bollard_spacing)
        d, h = _u(rng, oc.bollard_diameter), _u(rng, oc.bollard_height)
        if lay.pavements and rng.random() < oc.pavement_prop_prob:
            side = str(rng.choice(sorted(lay.pavements)))
            s0, s1 = lay.open_extent(side)
            start = _u(rng, (s0 + 0.3, max(s0 + 0.31, s1 - 0.3)))
            pts = [_side_point(side, lay.L, lay.W, start + k * step, lay.pavements[side] - 0.35) for k in range(n)]
            region, z = lay.pavement_rect(side), lay.kerb
        else:
            x0, y0, x1, y1 = lay.open_rect
            start = np.array([_u(rng, (x0 + 0.5, x1 - 0.5)), _u(rng, (y0 + 0.5, y1 - 0.5))])
            a = float(rng.integers(4)) * np.pi / 2
            pts = [tuple(start + k * step * np.array([np.cos(a), np.sin(a)])) for k in range(n)]
            region, z = lay.open_rect, 0.0
        for x, y in pts:
            prop = P.bollard(rng, d, h)
            fp = prop.footprint(x, y, 0.0)
            if _inside(fp, region) and not b.overlaps(*fp, 0.3):
                _add_prop(b, pal, prop, x, y, z, 0.0)


_OUTDOOR_BUILDERS: dict[str, Callable[[np.random.Generator, SimConfig], P.Prop]] = {
    "tree": lambda rng, c: P.tree(rng, _u(rng, c.outdoor.tree_height), _u(rng, c.outdoor.tree_diameter),
                                  _u(rng, c.outdoor.canopy_radius) if rng.random() < c.outdoor.canopy_prob else None),
    "pole": lambda rng, c: P.street_pole(rng, _u(rng, c.outdoor.pole_diameter), _u(rng, c.outdoor.pole_height),
                                         rng.random() < c.outdoor.street_light_prob),
    "bush": lambda rng, c: P.bush(rng, _u(rng, c.outdoor.bush_size)),
    "bin": lambda rng, c: _PROP_BUILDERS["bin"](rng, c.furniture),
    "bicycle": lambda rng, c: _PROP_BUILDERS["bicycle"](rng, c.furniture),
    "sign": lambda rng, c: _PROP_BUILDERS["sign"](rng, c.furniture),
}
# (kind, OutdoorConfig count field, may stand on a pavement, probability of standing against an edge)
_OUTDOOR_PROPS = (("tree", "trees_per_100m2", True, 0.0), ("pole", "poles_per_100m2", True, 0.0),
                  ("bush", "bushes_per_100m2", True, 0.5), ("bin", "bins_per_100m2", True, 0.3),
                  ("bicycle", "bicycles_per_100m2", True, 0.5), ("sign", "signs_per_100m2", False, 0.3))


def _outdoor_props(b: _Builder, lay: _Layout, pal: _Palette, area: float) -> None:
    """Trees, poles, bushes, bins, bicycles and signs (``OutdoorConfig.*_per_100m2`` times ``area``), on a
    pavement (``pavement_prop_prob``) or in the open area."""
    oc, rng = b.cfg.outdoor, b.rng
    for kind, rate, paved, wall_prob in _OUTDOOR_PROPS:
        for _ in range(_count(rng, getattr(oc, rate), area)):
            prop = _OUTDOOR_BUILDERS[kind](rng, b.cfg)
            if paved and lay.pavements and rng.random() < oc.pavement_prop_prob:
                side = str(rng.choice(sorted(lay.pavements)))
                if _place_prop(b, pal, lay.pavement_rect(side), prop, oc.prop_gap, False, 0.1, z=lay.kerb):
                    continue
            _place_prop(b, pal, lay.open_rect, prop, oc.prop_gap, rng.random() < wall_prob, 0.5)


def _outdoor_scene(cfg: SimConfig, rng: np.random.Generator) -> StaticScene:
    """An open area without a ceiling: ground, pavements and kerbs, facades / low walls / gaps at the edges,
    parked cars, bollard rows, trees, poles, bushes and other props; people walk in the open rectangle."""
    b = _Builder(cfg, rng)
    pal = _outdoor_palette(b)
    lay = _ground_and_pavements(b, pal)
    x0, y0, x1, y1 = lay.open_rect
    area = (x1 - x0) * (y1 - y0) / 100.0
    _edges(b, lay, pal)
    _parked_cars(b, lay, pal)
    _bollard_rows(b, lay, pal, area)
    _outdoor_props(b, lay, pal, area)
    return _finish(b, "outdoor", lay.L, lay.W, None, [])


def _nav_grid(b: _Builder, L: float, W: float) -> NavGrid:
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


def _finish(b: _Builder, kind: str, L: float, W: float, ceiling: float | None, chairs: list[Chair]) -> StaticScene:
    """Merge the builder's meshes and make the navigation grid; ``ceiling`` None: the top of the tallest object."""
    mesh, src = M.merge(b.meshes)
    tri_mat = np.asarray(b.mat_of_mesh, dtype=np.int32)[src]
    nav = _nav_grid(b, L, W)
    H = float(mesh.vertices[:, 2].max()) if ceiling is None else ceiling
    log.debug("scene %s %.1f x %.1f x %.1f m: %s", kind, L, W, H, b.counts)
    return StaticScene(kind=kind, length=L, width=W, ceiling=H, mesh=mesh, tri_material=tri_mat,
                       materials=b.materials, chairs=chairs, nav=nav, object_counts=b.counts)


def build_static_scene(cfg: SimConfig, rng: np.random.Generator) -> StaticScene:
    """Draw a room or corridor with furniture and props, or (probability ``room.outdoor_prob``) an outdoor area,
    from ``rng``; returns the merged static mesh and navigation grid."""
    rc, fc = cfg.room, cfg.furniture
    if rng.random() < rc.outdoor_prob:
        return _outdoor_scene(cfg, rng)
    b = _Builder(cfg, rng)
    corridor = rng.random() < rc.corridor_prob
    if corridor:
        L, W = _u(rng, rc.corridor_length), _u(rng, rc.corridor_width)
    else:
        L, W = _u(rng, rc.room_length), _u(rng, rc.room_width)
    if rng.random() < 0.5:  # orientation of the long side
        L, W = W, L
    H = _u(rng, rc.ceiling_height)
    mats = _materials(b)
    _shell(b, L, W, H, mats)
    area = L * W / 100.0 * (fc.corridor_scale if corridor else 1.0)
    chairs: list[Chair] = []
    for _ in range(_count(rng, fc.pillars_per_100m2, area)):
        _pillar(b, L, W, H, mats)
    for _ in range(_count(rng, fc.tables_per_100m2, area)):
        _table(b, L, W, mats, chairs)
    for _ in range(_count(rng, fc.cabinets_per_100m2, area)):
        _cabinet(b, L, W, mats)
    for _ in range(_count(rng, fc.plants_per_100m2, area)):
        _plant(b, L, W, mats)
    for _ in range(_count(rng, fc.glass_panels_per_100m2, area)):
        _glass(b, L, W, mats)
    _indoor_props(b, L, W, area, _prop_palette(b, mats))
    return _finish(b, "corridor" if corridor else "room", L, W, H, chairs)
