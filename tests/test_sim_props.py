"""Props (hard negatives) and the outdoor-like scene kind of the simulator (datasets/sim/props.py, scene.py)."""
from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from datasets.sim import meshes as M
from datasets.sim import props as P
from datasets.sim.config import SimConfig, config_hash, small_test_config
from datasets.sim.lidar import beam_directions
from datasets.sim.raycast import FrameWorld
from datasets.sim.scene import StaticScene, build_static_scene
from datasets.sim.simulator import SequenceSimulator

INDOOR_PROPS = ("coat_rack", "floor_lamp", "bin", "bicycle", "sign")
PROP_RATES = tuple(f"{k}_per_100m2" for k in ("coat_racks", "floor_lamps", "bins", "bicycles", "signs"))


def _is_closed(mesh: M.Mesh) -> bool:
    """Watertight and consistently wound: after welding coincident vertices every directed edge appears once and
    its reverse once; and the enclosed volume is positive (outward normals)."""
    _, inv = np.unique(np.round(mesh.vertices, 9), axis=0, return_inverse=True)
    F = inv.reshape(-1)[mesh.triangles]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    edges = Counter(map(tuple, np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]).tolist()))
    manifold = all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items())
    v, f = mesh.vertices, mesh.triangles
    volume = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    return manifold and volume > 0


def _prop_cfg(rate: float = 2.0) -> SimConfig:
    """A 10 m x 10 m room holding only the new props, ``rate`` of each per 100 m^2."""
    cfg = SimConfig()
    cfg.room = replace(cfg.room, corridor_prob=0.0, room_length=(10.0, 10.0), room_width=(10.0, 10.0))
    zero = (0.0, 0.0)
    cfg.furniture = replace(cfg.furniture, pillars_per_100m2=zero, tables_per_100m2=zero, cabinets_per_100m2=zero,
                            plants_per_100m2=zero, glass_panels_per_100m2=zero,
                            **{f: (rate, rate) for f in PROP_RATES})
    return cfg


def _outdoor_cfg(cfg: SimConfig | None = None) -> SimConfig:
    """Outdoor scenes with every kind of outdoor prop guaranteed (enough of each)."""
    cfg = cfg or SimConfig()
    cfg.room = replace(cfg.room, outdoor_prob=1.0)
    cfg.outdoor = replace(cfg.outdoor, cars=(3.0, 6.0), bollard_rows_per_100m2=(1.0, 1.0), trees_per_100m2=(1.0, 1.5),
                          poles_per_100m2=(0.6, 1.0), bushes_per_100m2=(1.0, 2.0), kerb_sides=(1.0, 2.0))
    return cfg


def _lidar_material_hits(scene: StaticScene, cfg: SimConfig, seed: int, poses: int = 8) -> Counter:
    """Noise-free LiDAR hits per material name from ``poses`` free positions (static scene only)."""
    world = FrameWorld(scene.mesh.vertices, scene.mesh.triangles, scene.tri_material, [],
                       np.array([m.glass for m in scene.materials]))
    dirs = beam_directions(cfg.lidar)
    rng = np.random.default_rng(seed)
    comp = scene.nav.main_component(cfg.robot.clearance)
    hits: Counter = Counter()
    for xy in scene.nav.sample_free(rng, cfg.robot.clearance, n=poses, component=comp):
        h = world.cast(np.array([xy[0], xy[1], cfg.lidar.height]), dirs)
        ok = np.isfinite(h.t) & (h.t <= cfg.lidar.max_range)
        hits.update(scene.materials[k].name for k in h.material[ok])
    return hits


# ---------------------------------------------------------------------------------------------------- meshes
def test_new_primitives_are_closed() -> None:
    rng = np.random.default_rng(0)
    for mesh in (M.cylinder(0.2, 1.5, (1, 2, 0)), M.cylinder(0.25, 0.3, top_radius=0.1),
                 M.tube((0, 0, 0), (1, -2, 3), 0.05), M.tube((0, 0, 1), (0, 0, 0), 0.1), M.torus(0.33, 0.02),
                 M.prism([(0, 0), (2, 0), (2, 1), (0.5, 1.4)], 1.8), P.blob(rng, (1.0, 0.7, 0.5), (0, 0, 1))):
        assert np.all(np.isfinite(mesh.vertices)) and _is_closed(mesh)
    t = M.tube((1, 2, 3), (1, 2, 5), 0.1)
    assert np.allclose(t.vertices[:, 2].min(), 3) and np.allclose(t.vertices[:, 2].max(), 5)
    ring = M.torus(0.3, 0.02)
    assert np.allclose(np.hypot(ring.vertices[:, 0], ring.vertices[:, 1]).max(), 0.32)


def _all_props(rng: np.random.Generator) -> list[P.Prop]:
    return [P.coat_rack(rng, 1.8, 3), P.floor_lamp(rng, 1.7), P.waste_bin(rng, 0.8, 0.4), P.bicycle(rng, 0.68),
            P.standing_sign(rng, 1.5, 1.9), P.standing_sign(rng, 0.5, 1.4), P.tree(rng, 4.5, 0.3, 2.0),
            P.tree(rng, 2.2, 0.2, 2.0), P.bush(rng, 1.2), P.bollard(rng, 0.15, 1.0), P.car(rng, 4.4, 1.8, 1.5),
            P.street_pole(rng, 0.15, 5.0, True), P.street_pole(rng, 0.1, 3.5, False)]


def test_prop_meshes_are_closed_finite_and_stand_on_the_ground() -> None:
    rng = np.random.default_rng(1)
    for _ in range(4):
        for prop in _all_props(rng):
            V = np.concatenate([p.mesh.vertices for p in prop.parts])
            assert np.all(np.isfinite(V)), prop.kind
            assert all(_is_closed(p.mesh) for p in prop.parts), prop.kind
            assert -0.3 < V[:, 2].min() < 0.05, prop.kind  # on the ground (bushes sink in a little)
            assert min(prop.half_extent) > 0 and np.all(np.abs(V[:, :2]).max(axis=0) < 3.5), prop.kind
    assert np.isclose(P.coat_rack(rng, 1.8, 2).height, 1.8) and np.isclose(P.floor_lamp(rng, 1.7).height, 1.7)
    assert np.isclose(P.standing_sign(rng, 1.2, 1.9).height, 1.9) and np.isclose(P.bollard(rng, 0.15, 0.9).height, 0.9)
    car = P.car(rng, 4.4, 1.8, 1.5)
    V = np.concatenate([p.mesh.vertices for p in car.parts])
    assert np.allclose(V.max(axis=0) - V.min(axis=0), (4.4, 1.88, 1.5), atol=0.05)
    assert {p.material for p in car.parts} >= {"car_paint", "glass", "tyre"}
    tall = P.tree(np.random.default_rng(2), 5.0, 0.4, 2.5)
    canopy = [p.mesh for p in tall.parts if p.material == "canopy"]
    assert canopy and canopy[0].vertices[:, 2].min() >= P.CANOPY_MIN_HEIGHT
    assert not [p for p in P.tree(rng, 2.0, 0.2, 2.5).parts if p.material == "canopy"]  # too short for a canopy


def test_prop_placement_transforms_and_footprints() -> None:
    bike = P.bicycle(np.random.default_rng(3), 0.7)
    x0, y0, x1, y1 = bike.footprint(5.0, 2.0, np.pi / 2)
    assert np.isclose(x1 - x0, 2 * bike.half_extent[1]) and np.isclose(y1 - y0, 2 * bike.half_extent[0])
    V = np.concatenate([p.mesh.vertices for p in bike.placed(5.0, 2.0, 0.15, np.pi / 2)])
    assert np.isclose(V[:, 2].min(), 0.15) and abs(V[:, 0].mean() - 5.0) < 0.2 and abs(V[:, 1].mean() - 2.0) < 0.3


# ---------------------------------------------------------------------------------------------------- indoor
def test_indoor_props_follow_the_configured_counts_and_block_walkers() -> None:
    rate, scenes = 2.0, 30
    total: Counter = Counter()
    for seed in range(scenes):
        sc = build_static_scene(_prop_cfg(rate), np.random.default_rng(seed))
        assert sc.kind == "room" and np.isclose(sc.length * sc.width, 100.0)
        total.update({k: sc.object_counts.get(k, 0) for k in INDOOR_PROPS})
        for k in ("pillar", "table", "cabinet", "plant", "glass"):
            assert k not in sc.object_counts
        # Every bin (one material each) stands on blocked navigation cells.
        for mid, m in enumerate(sc.materials):
            if m.name == "bin" and np.any(sc.tri_material == mid):
                xy = sc.mesh.vertices[sc.mesh.triangles[sc.tri_material == mid]].reshape(-1, 3)[:, :2].mean(axis=0)
                assert sc.nav.distance(xy[None])[0] == 0.0
    expected = rate * scenes  # Poisson(rate * area / 100 m^2) per scene, each placed (the room has space)
    for k in INDOOR_PROPS:
        assert abs(total[k] - expected) <= 4 * np.sqrt(expected), (k, total[k])
    none = build_static_scene(_prop_cfg(0.0), np.random.default_rng(0))
    assert not set(none.object_counts) & set(INDOOR_PROPS)


def test_default_rooms_get_props() -> None:
    cfg = SimConfig()
    cfg.room = replace(cfg.room, corridor_prob=0.0)
    counts: Counter = Counter()
    for seed in range(10):
        counts.update(build_static_scene(cfg, np.random.default_rng(seed)).object_counts)
    assert all(counts[k] > 0 for k in INDOOR_PROPS), counts


def test_lidar_returns_on_indoor_props() -> None:
    cfg = _prop_cfg(3.0)
    cfg.furniture.coats_per_rack = (2.0, 3.0)
    seen: Counter = Counter()
    main_material = {"coat_rack": ("coat", "pole"), "floor_lamp": ("shade",), "bin": ("bin",),
                     "bicycle": ("bike_frame", "tyre"), "sign": ("board",)}
    for seed in range(3):
        sc = build_static_scene(cfg, np.random.default_rng(seed))
        hits = _lidar_material_hits(sc, cfg, seed=seed)
        for kind, names in main_material.items():
            if sc.object_counts.get(kind, 0):
                seen[kind] += 1
                assert all(hits[n] > 0 for n in names), (kind, hits)
    assert set(seen) == set(main_material)


# ---------------------------------------------------------------------------------------------------- outdoor
def test_outdoor_is_off_by_default_and_hashed() -> None:
    cfg = SimConfig()
    assert cfg.room.outdoor_prob == 0.0
    assert all(build_static_scene(cfg, np.random.default_rng(s)).kind != "outdoor" for s in range(20))
    other = SimConfig()
    other.outdoor.cars = (1.0, 2.0)
    assert config_hash(other) != config_hash(cfg)
    other = SimConfig()
    other.furniture.bins_per_100m2 = (0.0, 0.0)
    assert config_hash(other) != config_hash(cfg)


def test_outdoor_scene_layout_and_materials() -> None:
    cfg = _outdoor_cfg()
    oc, mc = cfg.outdoor, cfg.materials
    for seed in range(4):
        sc = build_static_scene(cfg, np.random.default_rng(seed))
        c = sc.object_counts
        assert sc.kind == "outdoor" and "ceiling" not in c and "wall" not in c
        assert oc.length[0] <= max(sc.length, sc.width) and min(sc.length, sc.width) <= oc.width[1] + 1e-9
        for k in ("ground", "pavement", "kerb", "car", "tree", "pole", "bush", "bollard"):
            assert c.get(k, 0) > 0, (k, c)
        assert c.get("facade", 0) + c.get("low_wall", 0) > 0 and c.get("gap", 0) + c.get("low_wall", 0) > 0
        assert np.isclose(sc.ceiling, sc.mesh.vertices[:, 2].max())
        assert sc.nav.free.mean() > 0.4 and sc.nav.main_component(cfg.robot.clearance).sum() > 1000
        ranges = {"bark": mc.bark_reflectivity, "canopy": mc.vegetation_reflectivity,
                  "bush": mc.vegetation_reflectivity, "car_paint": mc.car_paint_reflectivity,
                  "pole": mc.pole_reflectivity, "tyre": mc.rubber_reflectivity,
                  "facade": mc.facade_reflectivity, "kerb": mc.concrete_reflectivity, "ground": mc.ground_reflectivity}
        for m in sc.materials:
            if m.name in ranges:
                assert ranges[m.name][0] <= m.reflectivity <= ranges[m.name][1], m.name
        assert any(m.glass for m in sc.materials)


def test_lidar_returns_on_outdoor_props() -> None:
    cfg = _outdoor_cfg()
    sc = build_static_scene(cfg, np.random.default_rng(7))
    hits = _lidar_material_hits(sc, cfg, seed=1)
    for name in ("ground", "kerb", "pavement", "bark", "bush", "bollard", "car_paint", "tyre", "pole"):
        assert hits[name] > 0, (name, hits)
    assert "ceiling" not in hits


@pytest.fixture(scope="module")
def outdoor_frames() -> tuple[SequenceSimulator, list]:
    cfg = _outdoor_cfg(small_test_config(frames=8, people=(5.0, 8.0)))
    sim = SequenceSimulator(cfg, seed=4, frames=8, camera_stride=0)
    return sim, list(sim)


def test_outdoor_lidar_sees_no_ceiling(outdoor_frames: tuple) -> None:
    sim, frames = outdoor_frames
    cfg = sim.cfg
    top = float(sim.static.mesh.vertices[:, 2].max())
    elev = np.degrees(np.arcsin(beam_directions(cfg.lidar)[:, 2]))
    up = elev > 3.0
    for fr in frames:
        scan = fr.truth.lidar
        T = fr.sample.T_world_from_lidar
        z_world = scan.clean @ T[:3, :3].T[:, 2] + T[2, 3]
        assert z_world.max() <= top + 1e-3  # nothing above the tallest object: no ceiling
        returned_up = np.isin(np.flatnonzero(up), scan.ray_index).mean()
        assert returned_up < 0.85  # many upward rays go to the sky
    indoor = small_test_config(frames=1)
    indoor.room = replace(indoor.room, outdoor_prob=0.0)
    fr = next(iter(SequenceSimulator(indoor, seed=4, frames=1, camera_stride=0)))
    assert np.isin(np.flatnonzero(up), fr.truth.lidar.ray_index).mean() > 0.9  # indoors the ceiling returns them


def test_people_are_placed_and_walk_outdoors(outdoor_frames: tuple) -> None:
    sim, frames = outdoor_frames
    assert sim.static.kind == "outdoor" and frames[0].sample.meta["scene"] == "outdoor"
    pos = np.stack([np.array([p.position for p in fr.truth.people]) for fr in frames])
    assert pos.shape[1] >= 5
    assert np.all(sim.static.nav.distance(pos.reshape(-1, 2)) > 0)  # on walkable cells, never in a prop
    moved = np.linalg.norm(pos[-1] - pos[0], axis=1)
    assert moved.max() > 0.3
    assert max(len(fr.sample.boxes) for fr in frames) >= 1


# ---------------------------------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("outdoor", [False, True])
def test_scenes_are_deterministic_per_seed(outdoor: bool) -> None:
    cfg = _outdoor_cfg() if outdoor else _prop_cfg(2.0)
    a, b = (build_static_scene(cfg, np.random.default_rng(11)) for _ in range(2))
    c = build_static_scene(cfg, np.random.default_rng(12))
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.mesh.triangles, b.mesh.triangles)
    assert np.array_equal(a.tri_material, b.tri_material) and a.object_counts == b.object_counts
    assert [m.reflectivity for m in a.materials] == [m.reflectivity for m in b.materials]
    assert np.array_equal(a.nav.free, b.nav.free)
    assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.array_equal(a.mesh.vertices, c.mesh.vertices)
