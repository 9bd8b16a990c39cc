"""The outdoor-like scene kind of the simulator: an open area without a ceiling.

World frame: ground top at ``z = 0``, the area spans ``[0, length] x [0, width]`` in (x, y), metres. The ground
plane reaches beyond it; raised pavements with kerbs run along some edges (not walkable); each edge is cut into
building facades (with glass windows and pilasters), low walls and gaps; cars park along one or two edges;
bollard rows, trees, poles, bushes, bins, bicycles and signs stand on the pavements or in the open rectangle
where people walk. Built with :mod:`datasets.sim.scene_builder`; :func:`datasets.sim.scene.build_static_scene`
draws this kind with probability ``room.outdoor_prob``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import meshes as M
from . import props as P
from .config import SimConfig
from .materials import Material
from .scene_builder import (PROP_BUILDERS, Builder, Palette, StaticScene, add_prop, count, dark, finish,
                            glass_material, pastel, place_prop, plain, prop_palette, randint, rect_box, uniform)

__all__ = ["outdoor_scene"]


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


def _outdoor_palette(b: Builder) -> Palette:
    """Materials of an outdoor scene: ground, pavement, kerb, walls, vegetation, street furniture, cars."""
    mc, rng = b.cfg.materials, b.rng
    green = lambda: (0.08 + 0.12 * rng.random(), 0.25 + 0.25 * rng.random(), 0.05 + 0.1 * rng.random())  # noqa: E731
    concrete = lambda: uniform(rng, mc.concrete_reflectivity)  # noqa: E731
    shared = {
        "ground": b.material(Material("ground", pastel(rng, 0.15, 0.4), str(rng.choice(["noise", "tiles"])),
                                      uniform(rng, (0.3, 1.2)), uniform(rng, (0.05, 0.25)), (0, 0, 1),
                                      uniform(rng, mc.ground_reflectivity))),
        "pavement": b.material(Material("pavement", pastel(rng, 0.4, 0.75), "tiles", uniform(rng, (0.3, 0.6)), 0.15,
                                        (0, 0, 1), concrete())),
        "kerb": b.material(Material("kerb", pastel(rng, 0.55, 0.85), "noise", 0.2, 0.1, (0, 0, 1), concrete())),
        "low_wall": b.material(Material("low_wall", pastel(rng, 0.35, 0.8), "noise", 0.3, 0.12, (0, 0, 1),
                                        concrete())),
        "bark": b.material(Material("bark", tuple((np.array([0.3, 0.2, 0.12]) * rng.uniform(0.6, 1.3)).tolist()),
                                    "noise", 0.05, 0.3, (0, 0, 1), uniform(rng, mc.bark_reflectivity))),
        "canopy": b.material(Material("canopy", green(), "noise", 0.15, 0.35, (0, 0, 1),
                                      uniform(rng, mc.vegetation_reflectivity))),
        "bush": b.material(Material("bush", green(), "noise", 0.08, 0.35, (0, 0, 1),
                                    uniform(rng, mc.vegetation_reflectivity))),
        "bollard": b.material(plain("bollard", dark(rng), uniform(rng, mc.pole_reflectivity))),
        "reflector": b.material(plain("reflector", (0.9, 0.9, 0.85) if rng.random() < 0.6 else (0.8, 0.1, 0.08),
                                      uniform(rng, mc.sign_reflectivity))),
        "lamp": b.material(plain("lamp", pastel(rng, 0.5, 0.9), uniform(rng, mc.pole_reflectivity))),
        "car_interior": b.material(Material("car_interior", dark(rng), "noise", 0.05, 0.1, (0, 0, 1),
                                            uniform(rng, mc.rubber_reflectivity))),
        "glass": b.material(glass_material(mc)),
    }
    pal = prop_palette(b, shared)
    pal.fresh.update({
        "facade": lambda: Material("facade", pastel(rng, 0.35, 0.9), str(rng.choice(["noise", "stripes", "plain"])),
                                   uniform(rng, mc.texture_scale) * 2, uniform(rng, mc.texture_contrast) * 0.5,
                                   (0, 0, 1), uniform(rng, mc.facade_reflectivity),
                                   texture_phase=uniform(rng, (0, 6.28))),
        "car_paint": lambda: plain("car_paint", _car_colour(rng), uniform(rng, mc.car_paint_reflectivity)),
    })
    return pal


def _ground_and_pavements(b: Builder, pal: Palette) -> _Layout:
    """The ground plane (reaching ``ground_margin`` beyond the area) and raised pavements with kerbs along
    ``kerb_sides`` edges; pavements are not walkable (blocked for the navigation grid only)."""
    oc, rng = b.cfg.outdoor, b.rng
    L, W = uniform(rng, oc.length), uniform(rng, oc.width)
    if rng.random() < 0.5:
        L, W = W, L
    m = oc.ground_margin
    b.add(M.box((L + 2 * m, W + 2 * m, 0.1), (L / 2, W / 2, -0.05)), pal("ground"), "ground")
    n = min(len(_SIDES), randint(rng, oc.kerb_sides))
    sides = [str(s) for s in rng.permutation(_SIDES)[:n]]
    lay = _Layout(L, W, {s: uniform(rng, oc.pavement_depth) for s in sides}, uniform(rng, oc.kerb_height))
    for side, depth in lay.pavements.items():
        rect = lay.pavement_rect(side)
        b.add(rect_box(rect, -0.05, lay.kerb), pal("pavement"), "pavement")
        s0, s1 = lay.open_extent(side)
        b.add(rect_box(_side_rect(side, L, W, s0, s1, depth - 0.15, depth), -0.05, lay.kerb + 0.01), pal("kerb"),
              "kerb")
        b.block(*rect, solid=False)
    return lay


def _edges(b: Builder, lay: _Layout, pal: Palette) -> None:
    """Each edge cut into segments: a building facade, a low wall or a gap (outside the area, inner faces on it)."""
    oc, rng = b.cfg.outdoor, b.rng
    for side in _SIDES:
        span = lay.L if side[0] == "y" else lay.W
        s = 0.0
        while s < span - 0.5:
            seg = min(uniform(rng, oc.segment_length), span - s)
            u = rng.random()
            if u < oc.facade_prob:
                _facade(b, lay, side, s, s + seg, pal)
            elif u < oc.facade_prob + oc.low_wall_prob:
                t, h = uniform(rng, (0.2, 0.35)), uniform(rng, oc.low_wall_height)
                b.add(rect_box(_side_rect(side, lay.L, lay.W, s, s + seg, -t, 0.0), -0.05, h), pal("low_wall"),
                      "low_wall")
            else:
                b.tally("gap")
            s += seg


def _facade(b: Builder, lay: _Layout, side: str, s0: float, s1: float, pal: Palette) -> None:
    """One building facade over ``[s0, s1]`` of ``side``, with glass windows and pilasters on some."""
    oc, rng = b.cfg.outdoor, b.rng
    h, t = uniform(rng, oc.facade_height), uniform(rng, oc.facade_thickness)
    mat = pal("facade")
    b.add(rect_box(_side_rect(side, lay.L, lay.W, s0, s1, -t, 0.0), -0.05, h), mat, "facade")
    if rng.random() < oc.window_prob:
        _windows(b, lay, side, s0, s1, h, pal("glass"))
    if rng.random() < oc.pilaster_prob:
        _pilasters(b, lay, side, s0, s1, h, mat)


def _windows(b: Builder, lay: _Layout, side: str, s0: float, s1: float, h: float, glass: int) -> None:
    """Rows of glass panes 2 cm proud of a facade, one row per storey."""
    rng = b.rng
    pw, ph = uniform(rng, (0.9, 1.6)), uniform(rng, (1.1, 1.6))
    pitch = pw + uniform(rng, (0.6, 1.5))
    n = int((s1 - s0 - 0.4) // pitch)
    storey, z = uniform(rng, (3.0, 3.5)), uniform(rng, (0.7, 1.0))
    start = (s0 + s1) / 2 - (n - 1) * pitch / 2
    while n > 0 and z + ph < h - 0.3:
        for k in range(n):
            c = start + k * pitch
            b.add(rect_box(_side_rect(side, lay.L, lay.W, c - pw / 2, c + pw / 2, 0.0, 0.02), z, z + ph), glass,
                  "window")
        z += storey


def _pilasters(b: Builder, lay: _Layout, side: str, s0: float, s1: float, h: float, mat: int) -> None:
    """Full-height columns standing 0.1-0.3 m proud of a facade at a regular pitch (they block walkers)."""
    rng = b.rng
    pitch, w, proud = uniform(rng, (2.5, 5.0)), uniform(rng, (0.25, 0.5)), uniform(rng, (0.1, 0.3))
    c = s0 + w / 2 + 0.1
    while c + w / 2 < s1:
        rect = _side_rect(side, lay.L, lay.W, c - w / 2, c + w / 2, -0.05, proud)
        b.add(rect_box(rect, -0.05, h), mat, "pilaster")
        b.block(*rect)
        c += pitch


def _parked_cars(b: Builder, lay: _Layout, pal: Palette) -> None:
    """``outdoor.cars`` cars parked in a row along one or two edges, kerb edges first."""
    oc, rng = b.cfg.outdoor, b.rng
    n = randint(rng, oc.cars)
    kerbs = [s for s in _SIDES if s in lay.pavements]
    others = [s for s in _SIDES if s not in lay.pavements]
    sides = [str(s) for s in rng.permutation(kerbs)] + [str(s) for s in rng.permutation(others)]
    placed = 0
    for side in sides[:1 if rng.random() < 0.6 else 2]:
        placed += _car_row(b, lay, pal, side, n - placed)


def _car_row(b: Builder, lay: _Layout, pal: Palette, side: str, n: int) -> int:
    """Up to ``n`` cars along ``side`` (next to its kerb or its edge), gaps ``car_gap``; returns how many."""
    oc, rng = b.cfg.outdoor, b.rng
    s0, s1 = lay.open_extent(side)
    inward = lay.pavements.get(side, 0.0)
    s, k = s0 + uniform(rng, (0.5, 3.0)), 0
    while k < n:
        car = P.car(rng, uniform(rng, oc.car_length), uniform(rng, oc.car_width), uniform(rng, oc.car_height))
        hx, hy = car.half_extent
        if s + 2 * hx > s1 - 0.3:
            break
        x, y = _side_point(side, lay.L, lay.W, s + hx, inward + uniform(rng, (0.15, 0.4)) + hy)
        yaw = _side_yaw(side) + (np.pi if rng.random() < 0.5 else 0.0)
        if not b.overlaps(*car.footprint(x, y, yaw), 0.1):
            add_prop(b, pal, car, x, y, 0.0, yaw)
            k += 1
        s += 2 * hx + uniform(rng, oc.car_gap)
    return k


def _bollard_rows(b: Builder, lay: _Layout, pal: Palette, area: float) -> None:
    """Rows of bollards: along a kerb on the pavement, or on an axis-aligned line across the open area."""
    oc, rng = b.cfg.outdoor, b.rng
    for _ in range(count(rng, oc.bollard_rows_per_100m2, area)):
        n, step = randint(rng, oc.bollards_per_row), uniform(rng, oc.bollard_spacing)
        d, h = uniform(rng, oc.bollard_diameter), uniform(rng, oc.bollard_height)
        if lay.pavements and rng.random() < oc.pavement_prop_prob:
            side = str(rng.choice(sorted(lay.pavements)))
            s0, s1 = lay.open_extent(side)
            start = uniform(rng, (s0 + 0.3, max(s0 + 0.31, s1 - 0.3)))
            pts = [_side_point(side, lay.L, lay.W, start + k * step, lay.pavements[side] - 0.35) for k in range(n)]
            region, z = lay.pavement_rect(side), lay.kerb
        else:
            x0, y0, x1, y1 = lay.open_rect
            start = np.array([uniform(rng, (x0 + 0.5, x1 - 0.5)), uniform(rng, (y0 + 0.5, y1 - 0.5))])
            a = float(rng.integers(4)) * np.pi / 2
            pts = [tuple(start + k * step * np.array([np.cos(a), np.sin(a)])) for k in range(n)]
            region, z = lay.open_rect, 0.0
        for x, y in pts:
            prop = P.bollard(rng, d, h)
            fp = prop.footprint(x, y, 0.0)
            if _inside(fp, region) and not b.overlaps(*fp, 0.3):
                add_prop(b, pal, prop, x, y, z, 0.0)


_OUTDOOR_BUILDERS: dict[str, Callable[[np.random.Generator, SimConfig], P.Prop]] = {
    "tree": lambda rng, c: P.tree(rng, uniform(rng, c.outdoor.tree_height), uniform(rng, c.outdoor.tree_diameter),
                                  uniform(rng, c.outdoor.canopy_radius) if rng.random() < c.outdoor.canopy_prob
                                  else None),
    "pole": lambda rng, c: P.street_pole(rng, uniform(rng, c.outdoor.pole_diameter),
                                         uniform(rng, c.outdoor.pole_height),
                                         rng.random() < c.outdoor.street_light_prob),
    "bush": lambda rng, c: P.bush(rng, uniform(rng, c.outdoor.bush_size)),
    "bin": lambda rng, c: PROP_BUILDERS["bin"](rng, c.furniture),
    "bicycle": lambda rng, c: PROP_BUILDERS["bicycle"](rng, c.furniture),
    "sign": lambda rng, c: PROP_BUILDERS["sign"](rng, c.furniture),
}
# (kind, OutdoorConfig count field, may stand on a pavement, probability of standing against an edge)
_OUTDOOR_PROPS = (("tree", "trees_per_100m2", True, 0.0), ("pole", "poles_per_100m2", True, 0.0),
                  ("bush", "bushes_per_100m2", True, 0.5), ("bin", "bins_per_100m2", True, 0.3),
                  ("bicycle", "bicycles_per_100m2", True, 0.5), ("sign", "signs_per_100m2", False, 0.3))


def _outdoor_props(b: Builder, lay: _Layout, pal: Palette, area: float) -> None:
    """Trees, poles, bushes, bins, bicycles and signs (``OutdoorConfig.*_per_100m2`` times ``area``), on a
    pavement (``pavement_prop_prob``) or in the open area."""
    oc, rng = b.cfg.outdoor, b.rng
    for kind, rate, paved, wall_prob in _OUTDOOR_PROPS:
        for _ in range(count(rng, getattr(oc, rate), area)):
            prop = _OUTDOOR_BUILDERS[kind](rng, b.cfg)
            if paved and lay.pavements and rng.random() < oc.pavement_prop_prob:
                side = str(rng.choice(sorted(lay.pavements)))
                if place_prop(b, pal, lay.pavement_rect(side), prop, oc.prop_gap, False, 0.1, z=lay.kerb):
                    continue
            place_prop(b, pal, lay.open_rect, prop, oc.prop_gap, rng.random() < wall_prob, 0.5)


def outdoor_scene(cfg: SimConfig, rng: np.random.Generator) -> StaticScene:
    """An open area without a ceiling: ground, pavements and kerbs, facades / low walls / gaps at the edges,
    parked cars, bollard rows, trees, poles, bushes and other props; people walk in the open rectangle."""
    b = Builder(cfg, rng)
    pal = _outdoor_palette(b)
    lay = _ground_and_pavements(b, pal)
    x0, y0, x1, y1 = lay.open_rect
    area = (x1 - x0) * (y1 - y0) / 100.0
    _edges(b, lay, pal)
    _parked_cars(b, lay, pal)
    _bollard_rows(b, lay, pal, area)
    _outdoor_props(b, lay, pal, area)
    return finish(b, "outdoor", lay.L, lay.W, None, [])
