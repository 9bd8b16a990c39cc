"""Benchmark of the TANet-ped forward pass (CPU, eval, default widths); prints ONE JSON line.

Input: one synthetic OS1-64 sweep (64 beams over -16.6..16.6 deg x 1024 columns = 65,536 rays, sensor 0.50 m
above the floor) ray-cast in a 16 m x 12 m room with a 2.8 m ceiling and eight standing people (cylinders);
every ray returns (floor, ceiling, wall or person) with 1.5 cm range noise. The sweep is voxelised with
``runtime.voxelize`` (the shared path, :func:`models.tanet.batching.prepare_sample`); the voxelisation itself is
*not* timed (see ``bench/bench_voxelize.py``).

Two grids, same network (:class:`models.tanet.arch.TANetArch` defaults: 64/128/256 x 3/5/5, strides 1-2-2):

* ``ped``: TANet-ped, ``TANetPedConfig`` defaults (0.20 m pillars, +-10 m: 100 x 100 cells);
* ``kitti``: TANet's original KITTI grid (0.16 m pillars, x 0..70.4 m, y +-40 m, z -3..1 m: 440 x 500 cells),
  the same sweep voxelised on it (the room's front half lies inside).

Per grid: ``forward_ms`` (whole ``TANetPed.forward``), ``pillar_net_ms`` (stacked triple attention + PFN) and
``dense_ms`` (scatter + backbone + PSA + heads, the part that scales with the grid); medians over ``--repeats``
runs after one warm-up run, all in one process. Ratios are kitti / ped. ``--threads`` sets torch's intra-op threads
(default 1: reproducible on a shared machine; the load average is reported).

Usage: ``.venv/bin/python bench/bench_tanet_forward.py [--repeats 3] [--threads 1]``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Dict, List

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from configs.schema import TANetPedConfig  # noqa: E402
from models.tanet import TANetArch, TANetPed, build_grid, collate_samples, prepare_sample  # noqa: E402
from models.tanet.batching import PillarBatch  # noqa: E402
from runtime.voxelize import PillarGrid  # noqa: E402

#: TANet's KITTI pillar grid (PointPillars' car/pedestrian setting with 0.16 m pillars).
KITTI_GRID = dict(voxel_size=(0.16, 0.16, 4.0), point_cloud_range=(0.0, -40.0, -3.0, 70.4, 40.0, 1.0))


def _median(times: List[float]) -> float:
    return round(float(np.median(times)) * 1e3, 1)


def os1_room_sweep(rng: np.random.Generator, lidar_height: float = 0.5) -> np.ndarray:
    """``(65536, 4)`` float32 x, y, z, intensity of a ray-cast OS1-64 sweep in a room (LiDAR frame)."""
    elev = np.radians(np.linspace(16.6, -16.6, 64))
    az = 2 * np.pi * np.arange(1024) / 1024
    d = np.stack([np.cos(elev)[:, None] * np.cos(az), np.cos(elev)[:, None] * np.sin(az),
                  np.broadcast_to(np.sin(elev)[:, None], (64, 1024))], axis=-1).reshape(-1, 3)
    big = 1e9
    with np.errstate(divide="ignore"):
        t_floor = np.where(d[:, 2] < 0, -lidar_height / d[:, 2], big)
        t_ceil = np.where(d[:, 2] > 0, (2.8 - lidar_height) / d[:, 2], big)
        tx = np.where(d[:, 0] != 0, np.where(d[:, 0] > 0, 9.0, -7.0) / d[:, 0], big)  # sensor off-centre
        ty = np.where(d[:, 1] != 0, np.where(d[:, 1] > 0, 5.5, -6.5) / d[:, 1], big)
    t = np.minimum.reduce([t_floor, t_ceil, tx, ty])
    people = rng.uniform([-6.0, -5.5], [8.0, 4.5], (8, 2))
    for cx, cy in people:  # vertical cylinders r = 0.25 m from the floor to 1.75 m
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = -2 * (d[:, 0] * cx + d[:, 1] * cy)
        c = cx * cx + cy * cy - 0.25 ** 2
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore"):
            tc = (-b - np.sqrt(disc)) / (2 * a)
        z = tc * d[:, 2]
        hit = (disc > 0) & (tc > 0) & (z > -lidar_height) & (z < 1.75 - lidar_height) & (tc < t)
        t = np.where(hit, tc, t)
    t = t + rng.normal(0, 0.015, len(t))
    pts = d * t[:, None]
    return np.column_stack([pts, rng.uniform(0, 1, len(t))]).astype(np.float32)


def _timings(model: TANetPed, batch: PillarBatch, repeats: int, warmup: int = 1) -> Dict[str, float]:
    """Median ms of the whole forward and, in separate runs, of its two stages."""
    f, m, mu, c, B = batch.as_args()
    fwd, pillar, dense = [], [], []
    with torch.no_grad():
        for i in range(warmup + repeats):
            t0 = time.perf_counter()
            model(f, m, mu, c, B)
            t1 = time.perf_counter()
            pf = model.pillar_net(f, m, mu)
            t2 = time.perf_counter()
            coarse, blocks = model.backbone(model.scatter(pf, c, B))
            model.coarse_head(coarse), model.fine_head(model.psa(coarse, blocks))
            t3 = time.perf_counter()
            if i >= warmup:
                fwd.append(t1 - t0)
                pillar.append(t2 - t1)
                dense.append(t3 - t2)
    return {"forward_ms": _median(fwd), "pillar_net_ms": _median(pillar), "dense_ms": _median(dense)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = TANetPedConfig()
    arch = TANetArch()
    sweep = os1_room_sweep(np.random.default_rng(0), lidar_height=cfg.lidar_height)
    grids = {
        "ped": build_grid(cfg),
        "kitti": PillarGrid(max_points_per_pillar=cfg.max_points_per_pillar, max_pillars=cfg.max_pillars,
                            point_sampling=cfg.point_sampling, **KITTI_GRID),
    }
    result: Dict[str, object] = {}
    for name, grid in grids.items():
        batch = collate_samples([prepare_sample(sweep, grid)])
        model = TANetPed(nx=grid.nx, ny=grid.ny, num_points=grid.max_points_per_pillar,
                         num_anchors=len(cfg.anchor.rotations), arch=arch).eval()
        result[name] = {"grid_nx_ny": [grid.nx, grid.ny], "pillars": len(batch.features),
                        "points_in_pillars": int(batch.mask.sum()), **_timings(model, batch, args.repeats)}
    ped, kitti = result["ped"], result["kitti"]
    assert isinstance(ped, dict) and isinstance(kitti, dict)
    result["ratio_forward_kitti_over_ped"] = round(kitti["forward_ms"] / ped["forward_ms"], 2)
    result["ratio_dense_kitti_over_ped"] = round(kitti["dense_ms"] / ped["dense_ms"], 2)
    result["ratio_cells"] = round(440 * 500 / (100 * 100), 2)
    result.update({
        "points": len(sweep), "params": sum(p.numel() for p in model.parameters()), "repeats": args.repeats,
        "threads": torch.get_num_threads(), "load_avg_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(), "torch": torch.__version__, "python": platform.python_version(),
        "machine": platform.machine(),
    })
    print(json.dumps(result))


if __name__ == "__main__":
    main()
