"""Random static scenes: an indoor room or corridor (walls, floor, ceiling, doors, furniture, props) or an
outdoor-like open area (ground, facades and low walls with gaps, pavements with kerbs, street furniture).

World frame: floor / ground top at ``z = 0``, the walkable area spans ``[0, length] x [0, width]`` in (x, y),
metres. A :class:`StaticScene` holds the merged static mesh with a material id per triangle, the chairs people
may sit on, and a navigation occupancy grid (free space for walkers and the robot, with a distance map to
obstacles). Props (hard negatives: coat racks, lamps, bins, bicycles, signs, trees, bushes, bollards, cars,
poles) come from :mod:`datasets.sim.props`; they block the grid like furniture, so people walk around them.

This module holds the indoor builders (materials, shell with doors, pillars, tables with chairs, cabinets,
plants, glass panels, indoor props) and :func:`build_static_scene`; the outdoor kind is built in
:mod:`datasets.sim.outdoor`, the shared blocks (builder, random helpers, palettes, prop placement, the scene
types re-exported here, the navigation grid) live in :mod:`datasets.sim.scene_builder`.
"""
from __future__ import annotations

import numpy as np

from . import meshes as M
from .config import SimConfig
from .materials import Material
from .outdoor import outdoor_scene
from .scene_builder import (PROP_BUILDERS, Builder, Chair, NavGrid, Palette, StaticScene, T, count, dark, finish,
                            glass_material, pastel, place_in, place_prop, prop_palette, uniform)

__all__ = ["Chair", "NavGrid", "StaticScene", "build_static_scene"]


def _materials(b: Builder) -> dict[str, int]:
    cfg, rng = b.cfg.materials, b.rng
    tex = lambda: (uniform(rng, cfg.texture_scale), uniform(rng, cfg.texture_contrast))  # noqa: E731
    s, c = tex()
    ids = {
        "wall": b.material(Material("wall", pastel(rng), rng.choice(["noise", "stripes", "plain"]), s * 2, c * 0.5,
                                    (1.0, 0.0, 0.0) if rng.random() < 0.5 else (0.0, 0.0, 1.0),
                                    uniform(rng, cfg.wall_reflectivity), texture_phase=uniform(rng, (0, 6.28)))),
        "floor": b.material(Material("floor", pastel(rng, 0.25, 0.7), rng.choice(["tiles", "noise", "wood"]),
                                     uniform(rng, (0.3, 0.8)), uniform(rng, (0.1, 0.35)),
                                     (0.0, 0.0, 1.0) if rng.random() < 0.7 else (1.0, 0.0, 0.0),
                                     uniform(rng, cfg.floor_reflectivity))),
        "ceiling": b.material(Material("ceiling", pastel(rng, 0.8, 0.95), "tiles", 0.6, 0.1, (0.0, 0.0, 1.0),
                                       uniform(rng, cfg.wall_reflectivity))),
        "door": b.material(Material("door", dark(rng), "wood", 0.08, 0.15, (0.0, 0.0, 1.0),
                                    uniform(rng, cfg.furniture_reflectivity))),
        "pillar": b.material(Material("pillar", pastel(rng, 0.5, 0.9), "noise", 0.4, 0.08, (0, 0, 1),
                                      uniform(rng, cfg.wall_reflectivity))),
        "table": b.material(Material("table", pastel(rng, 0.3, 0.8), "wood", 0.05, 0.2, (1.0, 0.0, 0.0),
                                     uniform(rng, cfg.furniture_reflectivity))),
        "metal": b.material(Material("metal", pastel(rng, 0.2, 0.6), "plain", 1.0, 0.0, (0, 0, 1),
                                     uniform(rng, cfg.furniture_reflectivity))),
        "cabinet": b.material(Material("cabinet", pastel(rng, 0.3, 0.9), "wood", 0.1, 0.12, (0.0, 0.0, 1.0),
                                       uniform(rng, cfg.furniture_reflectivity))),
        "chair": b.material(Material("chair", dark(rng), "noise", 0.05, 0.1, (0, 0, 1),
                                     uniform(rng, cfg.furniture_reflectivity))),
        "pot": b.material(Material("pot", dark(rng), "plain", 1.0, 0.0, (0, 0, 1),
                                   uniform(rng, cfg.furniture_reflectivity))),
        "leaves": b.material(Material("leaves", (0.12 + 0.1 * rng.random(), 0.35 + 0.2 * rng.random(), 0.1),
                                      "noise", 0.06, 0.35, (0, 0, 1), 0.3)),
        "glass": b.material(glass_material(cfg)),
        "frame": b.material(Material("frame", pastel(rng, 0.2, 0.5), "plain", 1.0, 0.0, (0, 0, 1), 0.5)),
    }
    return ids


def _shell(b: Builder, L: float, W: float, H: float, mats: dict[str, int]) -> None:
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
            dw, dh = uniform(b.rng, rc.door_width), uniform(b.rng, rc.door_height)
            if span < dw + 1.0:
                continue
            s = uniform(b.rng, (0.5 + dw / 2, span - 0.5 - dw / 2))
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


def _place(b: Builder, L: float, W: float, sx: float, sy: float, gap: float, along_wall: bool) -> tuple[float, float] | None:
    return place_in(b, (0.0, 0.0, L, W), sx, sy, gap, along_wall, b.cfg.furniture.wall_clearance)


def _pillar(b: Builder, L: float, W: float, H: float, mats: dict[str, int]) -> None:
    s = uniform(b.rng, b.cfg.furniture.pillar_size)
    pos = _place(b, L, W, s, s, 1.2, along_wall=False)
    if pos is None:
        return
    if b.rng.random() < 0.5:
        b.add(M.box((s, s, H), (pos[0], pos[1], H / 2)), mats["pillar"], "pillar")
    else:
        cyl = M.tapered_cylinder(H, (s / 2, s / 2), (s / 2, s / 2), n_seg=16)
        b.add(M.transform(cyl, T(pos[0], pos[1], H)), mats["pillar"], "pillar")
    b.block(pos[0] - s / 2, pos[1] - s / 2, pos[0] + s / 2, pos[1] + s / 2)


def _chair(b: Builder, x: float, y: float, yaw: float, mats: dict[str, int]) -> Chair:
    seat_h, seat = 0.45, 0.44
    parts = [M.box((seat, seat, 0.05), (0, 0, seat_h - 0.025)),
             M.box((0.05, seat, 0.45), (-seat / 2 + 0.025, 0, seat_h + 0.225))]
    for dx in (-1, 1):
        for dy in (-1, 1):
            parts.append(M.box((0.04, 0.04, seat_h - 0.05), (dx * (seat / 2 - 0.03), dy * (seat / 2 - 0.03),
                                                              (seat_h - 0.05) / 2)))
    mesh, _ = M.merge(parts)
    b.add(M.transform(mesh, T(x, y, 0.0, yaw)), mats["chair"], "chair")
    b.block(x - seat / 2, y - seat / 2, x + seat / 2, y + seat / 2)
    return Chair(position=np.array([x, y, seat_h]), yaw=yaw, seat_height=seat_h)


def _table(b: Builder, L: float, W: float, mats: dict[str, int], chairs: list[Chair]) -> None:
    fc = b.cfg.furniture
    sx, sy = uniform(b.rng, fc.table_size), uniform(b.rng, (0.7, 1.0))
    if b.rng.random() < 0.5:
        sx, sy = sy, sx
    h = uniform(b.rng, fc.table_height)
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


def _cabinet(b: Builder, L: float, W: float, mats: dict[str, int]) -> None:
    fc = b.cfg.furniture
    sx, sy, h = uniform(b.rng, fc.cabinet_size), uniform(b.rng, (0.35, 0.6)), uniform(b.rng, fc.cabinet_height)
    if b.rng.random() < 0.5:
        sx, sy = sy, sx
    pos = _place(b, L, W, sx, sy, 0.3, along_wall=True)
    if pos is None:
        return
    b.add(M.box((sx, sy, h), (pos[0], pos[1], h / 2)), mats["cabinet"], "cabinet")
    b.block(pos[0] - sx / 2, pos[1] - sy / 2, pos[0] + sx / 2, pos[1] + sy / 2)


def _plant(b: Builder, L: float, W: float, mats: dict[str, int]) -> None:
    h = uniform(b.rng, b.cfg.furniture.plant_height)
    r = 0.18 + 0.1 * b.rng.random()
    pos = _place(b, L, W, 2 * r + 0.2, 2 * r + 0.2, 0.4, along_wall=b.rng.random() < 0.6)
    if pos is None:
        return
    x, y = pos
    pot_h = 0.25 + 0.15 * b.rng.random()
    b.add(M.transform(M.tapered_cylinder(pot_h, (r, r), (r * 0.75, r * 0.75), n_seg=12), T(x, y, pot_h)), mats["pot"],
          "plant")
    leaves = []
    for _ in range(int(b.rng.integers(3, 7))):
        c = np.array([x, y, pot_h + (h - pot_h) * (0.3 + 0.6 * b.rng.random())]) + np.r_[b.rng.normal(0, r * 0.5, 2), 0]
        rad = np.array([r, r, r * 1.3]) * (0.7 + 0.6 * b.rng.random())
        leaves.append(M.ellipsoid(rad, c, n_lat=5, n_lon=7))
    mesh, _ = M.merge(leaves)
    b.add(mesh, mats["leaves"])
    b.block(x - r * 1.5, y - r * 1.5, x + r * 1.5, y + r * 1.5)


def _glass(b: Builder, L: float, W: float, mats: dict[str, int]) -> None:
    fc = b.cfg.furniture
    ln, h = uniform(b.rng, fc.glass_panel_length), uniform(b.rng, fc.glass_panel_height)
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


# (kind, FurnitureConfig count field, probability of standing against a wall)
_INDOOR_PROPS = (("coat_rack", "coat_racks_per_100m2", 0.5), ("floor_lamp", "floor_lamps_per_100m2", 0.6),
                 ("bin", "bins_per_100m2", 0.6), ("bicycle", "bicycles_per_100m2", 0.8),
                 ("sign", "signs_per_100m2", 0.3))


def _indoor_props(b: Builder, L: float, W: float, area: float, pal: Palette) -> None:
    """Coat racks, floor lamps, bins, bicycles and signs: ``FurnitureConfig.*_per_100m2`` times ``area``."""
    fc = b.cfg.furniture
    for kind, rate, wall_prob in _INDOOR_PROPS:
        for _ in range(count(b.rng, getattr(fc, rate), area)):
            prop = PROP_BUILDERS[kind](b.rng, fc)
            along = b.rng.random() < wall_prob
            place_prop(b, pal, (0.0, 0.0, L, W), prop, fc.prop_gap, along, fc.wall_clearance)


def build_static_scene(cfg: SimConfig, rng: np.random.Generator) -> StaticScene:
    """Draw a room or corridor with furniture and props, or (probability ``room.outdoor_prob``) an outdoor area,
    from ``rng``; returns the merged static mesh and navigation grid."""
    rc, fc = cfg.room, cfg.furniture
    if rng.random() < rc.outdoor_prob:
        return outdoor_scene(cfg, rng)
    b = Builder(cfg, rng)
    corridor = rng.random() < rc.corridor_prob
    if corridor:
        L, W = uniform(rng, rc.corridor_length), uniform(rng, rc.corridor_width)
    else:
        L, W = uniform(rng, rc.room_length), uniform(rng, rc.room_width)
    if rng.random() < 0.5:  # orientation of the long side
        L, W = W, L
    H = uniform(rng, rc.ceiling_height)
    mats = _materials(b)
    _shell(b, L, W, H, mats)
    area = L * W / 100.0 * (fc.corridor_scale if corridor else 1.0)
    chairs: list[Chair] = []
    for _ in range(count(rng, fc.pillars_per_100m2, area)):
        _pillar(b, L, W, H, mats)
    for _ in range(count(rng, fc.tables_per_100m2, area)):
        _table(b, L, W, mats, chairs)
    for _ in range(count(rng, fc.cabinets_per_100m2, area)):
        _cabinet(b, L, W, mats)
    for _ in range(count(rng, fc.plants_per_100m2, area)):
        _plant(b, L, W, mats)
    for _ in range(count(rng, fc.glass_panels_per_100m2, area)):
        _glass(b, L, W, mats)
    _indoor_props(b, L, W, area, prop_palette(b, mats))
    return finish(b, "corridor" if corridor else "room", L, W, H, chairs)
