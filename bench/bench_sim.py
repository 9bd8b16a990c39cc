"""Benchmark of the sensor-rig simulator; prints ONE JSON line.

Fields: ``lidar_fps`` (LiDAR-only frames per second: motion, posing, scene build, OS1-64 sweep, 3D labels),
``lidar_fps_randomised`` (the same for domain-randomised sequences: LiDAR models, heights, mixed pixels, scene
mix; :mod:`datasets.sim.randomise`), ``lidar_fps_kitti`` (the KITTI-AGV geometry: HDL-64, 2048 columns, crop),
``rig_fps`` (full rig: LiDAR + five 640 x 480 RGB-D cameras + 2D labels), both medians over ``--repeats``
runs of ``--frames`` frames in one process; ``scene_build_ms`` (rebuilding the RaycastingScene with the static
room and every person), ``lidar_cast_ms`` and ``rig_cast_ms`` (one decoded cast of 65 536 / 1 536 000 rays);
``estimated_build_s`` (default train/val/test from those rates with ``generation.workers`` processes) and,
when the default dataset exists, ``measured_build_s`` (from its DONE markers).

Usage: ``python bench/bench_sim.py [--frames 6] [--repeats 3]``
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see datasets/sim/generate.py

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datasets.sim.config import SimConfig  # noqa: E402
from datasets.sim.generate import sequence_specs, split_root  # noqa: E402
from datasets.sim.raycast import FrameWorld  # noqa: E402
from datasets.sim.simulator import SequenceSimulator  # noqa: E402


def _fps(cfg: SimConfig, seed: int, frames: int, stride: int, **kw: bool) -> float:
    sim = SequenceSimulator(cfg, seed=seed, frames=frames + 1, camera_stride=stride, hard_negative=False, **kw)
    it = iter(sim)
    next(it)  # warm-up frame (first BVH build, imports)
    t0 = time.perf_counter()
    for _ in it:
        pass
    return frames / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    cfg = SimConfig()
    cfg.crowd.count = (10.0, 10.0)  # a mid-size crowd: the default draws 0-20
    lidar = [_fps(cfg, 100 + r, args.frames, 0) for r in range(args.repeats)]
    rig = [_fps(cfg, 100 + r, max(2, args.frames // 2), 1) for r in range(args.repeats)]
    # randomised draws differ per seed (model, scene kind): more, shorter runs
    rand = [_fps(cfg, 200 + r, max(2, args.frames // 2), 0, randomise=True) for r in range(2 * args.repeats)]
    kitti = [_fps(cfg, 300 + r, args.frames, 0, kitti_geometry=True) for r in range(args.repeats)]
    sim = SequenceSimulator(cfg, seed=100, frames=1, camera_stride=0, hard_negative=False)
    people, geoms = sim._pose_people(0.0)
    st = sim.static
    t0 = time.perf_counter()
    for _ in range(20):
        world = FrameWorld(st.mesh.vertices, st.mesh.triangles, st.tri_material, geoms, sim.table.glass)
    build_ms = (time.perf_counter() - t0) / 20 * 1000
    o = sim.T_world_from_lidar()[:3, 3]
    world.cast(o, sim.dirs_lidar)
    t0 = time.perf_counter()
    for _ in range(5):
        world.cast(o, sim.dirs_lidar)
    lidar_cast_ms = (time.perf_counter() - t0) / 5 * 1000
    D = np.concatenate(sim.rays_cam)
    t0 = time.perf_counter()
    world.cast(o.astype(np.float32), D, precise=False)
    rig_cast_ms = (time.perf_counter() - t0) * 1000
    lfps, rfps = float(np.median(lidar)), float(np.median(rig))
    dfps, kfps = float(np.median(rand)), float(np.median(kitti))
    t_r = 1 / rfps
    cpu = 0.0
    measured = 0.0
    have_all = True
    default = SimConfig()
    for split in default.generation.splits:
        done = split_root(default, split) / "DONE"
        if done.is_file():
            measured += float(json.loads(done.read_text()).get("seconds", 0.0))
        else:
            have_all = False
        for s in sequence_specs(default, split):
            n_cam = len(range(0, s.frames, s.camera_stride)) if s.camera_stride else 0
            t_l = 1 / (kfps if s.kitti_geometry else dfps if s.randomise else lfps)
            cpu += (s.frames - n_cam) * t_l + n_cam * t_r
    workers = max(1, min(default.generation.workers, os.cpu_count() or 1))
    out = {"lidar_fps": round(lfps, 2), "lidar_fps_randomised": round(dfps, 2), "lidar_fps_kitti": round(kfps, 2),
           "rig_fps": round(rfps, 3), "lidar_fps_runs": [round(x, 2) for x in lidar],
           "lidar_fps_randomised_runs": [round(x, 2) for x in rand],
           "rig_fps_runs": [round(x, 3) for x in rig], "scene_build_ms": round(build_ms, 2),
           "lidar_cast_ms": round(lidar_cast_ms, 2), "rig_cast_ms": round(rig_cast_ms, 1),
           "people": len(people), "estimated_build_cpu_s": round(cpu, 1),
           "estimated_build_s": round(cpu / workers, 1), "workers": workers,
           "measured_build_s": round(measured, 1) if have_all else None}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
