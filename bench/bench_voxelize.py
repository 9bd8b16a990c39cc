"""Benchmark of the shared numpy pre/post-processing of TANet-ped; prints ONE JSON line.

* ``voxelize_decorate_ms``: :func:`runtime.voxelize.voxelize` + :func:`runtime.voxelize.decorate` on a 65,536-point
  OS1-64-sized cloud (uniform in x, y within +-20 m, z in [-0.5, 2.5] m, so about a quarter lies in the
  +-10 m range: a dense worst case of ~8k pillars, far more than a real indoor scan fills).
* ``voxelize_ms`` / ``decorate_ms``: the two stages alone (for the split; their sum need not equal the total).
* ``postprocess_3d_ms``: :func:`runtime.postprocess3d.postprocess_3d` on the 100 x 100 x 2 stride-1 anchors with
  mostly negative logits (N(-4, 2): ~2 % of the anchors above 0.5).
* ``postprocess_3d_saturated_ms``: the same with N(0, 2) logits, half the anchors above the threshold, so the
  NMS runs on the full ``pre_nms_top_k`` (bounds the post-processing time).
* The robot's LiDAR path per sweep, on the dense cloud and on a simulated OS1-64 sweep (``sim_*``, an indoor
  scene with people, ``datasets.sim``): ``lidar_input_ms`` = the pipeline's ``clean_points`` + the detector's
  :class:`runtime.voxelize.PillarBuffers` (clean, crop, voxelise, decorate, means: the graph inputs);
  ``lidar_input_reference_ms`` = ``clean_points`` + :func:`runtime.detector3d.pillar_inputs` (the same result
  with fresh arrays, the path before the buffers).
* ``decode_nms_ms``: :func:`runtime.detector3d.decode_tanet_outputs` (coarse + fine decoding, direction, top-k,
  rotated NMS) on both heads' outputs with the sparse logits; ``decode_nms_saturated_ms`` with the saturated ones;
  ``decode_nms_stride2_ms`` the sparse case on the 50 x 50 x 2 anchors of the ``tanet_cpu`` preset (stride 2).

Grid, anchor and thresholds come from ``configs.schema.TANetPedConfig`` defaults; ``pre_nms_top_k``,
``max_detections`` and ``dir_offset`` are not in the schema yet and are set here (see ``_BENCH_ONLY``).
Usage: ``python bench/bench_voxelize.py [--repeats N]``.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _timing import median_ms as _median_ms  # noqa: E402

from configs.schema import TANetPedConfig  # noqa: E402
from runtime.anchors import AnchorSpec, make_anchors  # noqa: E402
from runtime.postprocess3d import PostProcess3DParams, postprocess_3d  # noqa: E402
from runtime.detector3d import decode_tanet_outputs, pillar_inputs  # noqa: E402
from runtime.points import clean_points  # noqa: E402
from runtime.voxelize import PillarBuffers, PillarGrid, decorate, voxelize  # noqa: E402

N_POINTS = 65_536  # OS1-64: 64 beams x 1024 columns
#: Post-processing values without a home in the schema yet (bench-only until they get one).
_BENCH_ONLY = {"pre_nms_top_k": 1000, "max_detections": 100, "dir_offset": float(np.pi / 4), "num_dir_bins": 2}


def _cloud(rng: np.random.Generator) -> np.ndarray:
    """``(N_POINTS, 4)`` float32 x, y in +-20 m, z in [-0.5, 2.5] m, intensity in [0, 1)."""
    return np.column_stack([rng.uniform(-20, 20, (N_POINTS, 2)), rng.uniform(-0.5, 2.5, N_POINTS),
                            rng.uniform(0, 1, N_POINTS)]).astype(np.float32)


def _head_outputs(rng: np.random.Generator, n: int, logit_mean: float) -> tuple[np.ndarray, ...]:
    """Random (cls_logits (n,), box_deltas (n, 7), dir_logits (n, 2)) float32."""
    return (rng.normal(logit_mean, 2.0, n).astype(np.float32), rng.normal(0, 0.1, (n, 7)).astype(np.float32),
            rng.normal(0, 1, (n, 2)).astype(np.float32))


def _two_heads(rng: np.random.Generator, n: int, logit_mean: float) -> dict[str, np.ndarray]:
    """Batch-of-one TANet outputs: coarse ``box`` residuals and the fine head (``cls_fine``, ``box_fine``,
    ``dir_fine``), as ``runtime.detector3d.decode_tanet_outputs`` takes them."""
    cls, box, dirs = _head_outputs(rng, n, logit_mean)
    return {"box": rng.normal(0, 0.1, (1, n, 7)).astype(np.float32), "cls_fine": cls[None],
            "box_fine": box[None], "dir_fine": dirs[None]}


def _sim_sweep() -> np.ndarray:
    """One OS1-64 sweep of the simulator (first frame of a crowded indoor scene, no cameras)."""
    import dataclasses

    from datasets.sim.config import SimConfig
    from datasets.sim.simulator import SequenceSimulator

    cfg = SimConfig()
    cfg.crowd = dataclasses.replace(cfg.crowd, count=(8.0, 12.0), hard_negative_ratio=0.0)
    return next(iter(SequenceSimulator(cfg, seed=3, frames=1, camera_stride=0))).sample.points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    cfg = TANetPedConfig()
    grid = PillarGrid(tuple(cfg.voxel_size), tuple(cfg.point_cloud_range), cfg.max_points_per_pillar,
                      cfg.max_pillars, cfg.point_sampling)
    spec = AnchorSpec((cfg.anchor.l, cfg.anchor.w, cfg.anchor.h), tuple(cfg.anchor.rotations), cfg.anchor_z_centre)
    params = PostProcess3DParams(score_threshold=cfg.score_threshold, nms_iou=cfg.nms_iou, vote_iou=cfg.vote_iou,
                                 iou_alpha=cfg.iou_score_alpha, **_BENCH_ONLY)
    rng = np.random.default_rng(0)
    cloud = _cloud(rng)
    anchors = make_anchors(grid, spec, stride=1).reshape(-1, 7)  # 100 x 100 x 2

    pillars = voxelize(cloud, grid)
    vox_ms = _median_ms(lambda: decorate(voxelize(cloud, grid), grid), args.repeats)
    vox_only_ms = _median_ms(lambda: voxelize(cloud, grid), args.repeats)
    dec_only_ms = _median_ms(lambda: decorate(pillars, grid), args.repeats)
    sparse = _head_outputs(rng, len(anchors), -4.0)
    saturated = _head_outputs(rng, len(anchors), 0.0)
    post_ms = _median_ms(lambda: postprocess_3d(*sparse, anchors, params), args.repeats)
    post_sat_ms = _median_ms(lambda: postprocess_3d(*saturated, anchors, params), args.repeats)
    n_cand = int((sparse[0] >= 0).sum())  # sigmoid >= 0.5 <=> logit >= 0
    lidar = {}
    for name, pts in (("", cloud), ("sim_", _sim_sweep())):
        buffers = PillarBuffers(grid)
        lidar[f"{name}lidar_input_ms"] = round(_median_ms(lambda: buffers.build(clean_points(pts)[0]),
                                                          args.repeats), 3)
        lidar[f"{name}lidar_input_reference_ms"] = round(_median_ms(lambda: pillar_inputs(clean_points(pts)[0], grid),
                                                                    args.repeats), 3)
        lidar[f"{name}points"] = len(pts)
        lidar[f"{name}pillars"] = len(buffers.build(pts)["coords"])
    heads = {s: _two_heads(rng, len(anchors), m) for s, m in (("sparse", -4.0), ("saturated", 0.0))}
    dec_ms = _median_ms(lambda: decode_tanet_outputs(heads["sparse"], anchors, params), args.repeats)
    dec_sat_ms = _median_ms(lambda: decode_tanet_outputs(heads["saturated"], anchors, params), args.repeats)
    # the trainer=tanet_cpu preset's output stride 2: 50 x 50 x 2 anchors, the same logit distribution
    anchors2 = make_anchors(grid, spec, stride=2).reshape(-1, 7)
    heads2 = _two_heads(rng, len(anchors2), -4.0)
    dec2_ms = _median_ms(lambda: decode_tanet_outputs(heads2, anchors2, params), args.repeats)
    print(json.dumps({
        **lidar, "decode_nms_ms": round(dec_ms, 3), "decode_nms_saturated_ms": round(dec_sat_ms, 3),
        "decode_nms_stride2_ms": round(dec2_ms, 3), "anchors_stride2": len(anchors2),
        "voxelize_decorate_ms": round(vox_ms, 3),
        "voxelize_ms": round(vox_only_ms, 3), "decorate_ms": round(dec_only_ms, 3),
        "postprocess_3d_ms": round(post_ms, 3),
        "postprocess_3d_saturated_ms": round(post_sat_ms, 3),
        "points": N_POINTS, "points_kept": int(pillars.num_points.sum()), "pillars": len(pillars),
        "anchors": len(anchors), "candidates": n_cand, "params": params.to_dict(), "repeats": args.repeats,
        "numpy": np.__version__, "python": platform.python_version(), "machine": platform.machine(),
    }))


if __name__ == "__main__":
    main()
