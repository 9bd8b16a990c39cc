"""Labels from the simulation itself: 3D boxes, LiDAR point counts/occlusion, 2D boxes, truncation, occlusion.

Definitions (also in docs/sim.md):

* **3D box** (LiDAR frame, project convention ``(x, y, z, l, w, h, yaw)``): yaw is the person's heading
  (body facing, smoothed walking direction; chair direction for sitters). In the person's heading frame ``l``/
  ``w`` are the extents of every mesh vertex (body and carried object) along/across the heading, grown by
  ``LabelConfig.box_pad`` per side: with ``box_style: tight`` (the default) of this frame's pose (``l`` follows
  the stride); with ``envelope``, of the person's whole gait cycle at full amplitude and this frame's pose, so a
  standing or walking person keeps one size along the track, as KITTI's annotators draw pedestrians. Vertically
  the box spans floor to stature, ``[0, H]`` in the world (the posed mesh always lies in ``[foot_clearance, H]``); sitting people span floor to their highest vertex + pad.
  Since the mesh is a union of convex parts whose vertices are inside the box, every surface point is too.
* **num_points**: returned LiDAR points whose ray hit that person's geometry.
* **3D occlusion**: ``1 - visible / unoccluded`` LiDAR rays (noise-free, before dropout), where unoccluded rays
  are those that intersect the person's mesh anywhere along the ray (as if it were alone in the scene).
  Truncation (3D) = -1 (the LiDAR sees 360 degrees).
* **2D box**: tight ``(x1, y1, x2, y2)`` around the person's visible pixels (instance mask from geometry ids),
  in continuous pixel coordinates (pixel ``u`` spans ``[u, u + 1)``).
* **2D occlusion**: ``1 - visible_px / unoccluded_in_image_px`` where the unoccluded silhouette is cast
  against a scene with only that person; **truncation**: fraction of the full silhouette (cast over an image
  plane extended beyond the borders) that falls outside the image. Silhouettes of large people are cast on a
  pixel grid with stride ``s`` (so at most ``silhouette_max_rays`` rays); counts are weighted by ``s^2``.
* **ignore**: sitting people (class ``Person_sitting``, KITTI style); 2D boxes lower than
  ``ignore_below_height_px``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from runtime.boxes import box_corners, limit_period
from runtime.calib import CameraCalib
from runtime.transforms import invert_se3

from datasets.sample import Boxes2D, Boxes3D

from .config import LabelConfig
from .raycast import FrameWorld

__all__ = ["PersonInstant", "boxes3d_world", "label_3d", "label_2d", "SITTING_CLASS"]

SITTING_CLASS = "Person_sitting"


@dataclass
class PersonInstant:
    """One person at one frame: posed vertices in the person frame and the person's world pose."""

    track_id: int
    local_vertices: np.ndarray  # (V, 3) person frame
    position: np.ndarray  # (2,) world x, y of the person frame origin
    heading: float  # world yaw
    height: float  # stature
    sitting: bool
    #: ``(lo (2,), hi (2,))`` person-frame xy extents of the whole gait cycle (:meth:`PersonModel.gait_envelope`);
    #: ``None``: unknown (the tight extents are used).
    envelope: tuple[np.ndarray, np.ndarray] | None = None


def boxes3d_world(people: list[PersonInstant], cfg: LabelConfig) -> np.ndarray:
    """World-frame boxes ``(P, 7)`` (z up from the floor) following the module's definition."""
    out = np.zeros((len(people), 7))
    for k, p in enumerate(people):
        v = p.local_vertices
        lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
        if cfg.box_style == "envelope" and not p.sitting and p.envelope is not None:
            lo, hi = np.minimum(lo, p.envelope[0]), np.maximum(hi, p.envelope[1])  # this frame's mesh stays inside
        lo, hi = lo - cfg.box_pad, hi + cfg.box_pad
        top = float(v[:, 2].max() + cfg.box_pad) if p.sitting else max(p.height, float(v[:, 2].max() + cfg.box_pad))
        mid = (lo + hi) / 2
        c, s = np.cos(p.heading), np.sin(p.heading)
        cx = p.position[0] + c * mid[0] - s * mid[1]
        cy = p.position[1] + s * mid[0] + c * mid[1]
        out[k] = [cx, cy, top / 2, hi[0] - lo[0], hi[1] - lo[1], top, p.heading]
    return out


def _to_lidar(boxes_world: np.ndarray, T_world_from_lidar: np.ndarray) -> np.ndarray:
    T = invert_se3(T_world_from_lidar)
    b = boxes_world.copy()
    if len(b):
        b[:, :3] = boxes_world[:, :3] @ T[:3, :3].T + T[:3, 3]
        b[:, 6] = limit_period(boxes_world[:, 6] + np.arctan2(T[1, 0], T[0, 0]))
    return b


def _azimuth_window(box_lidar: np.ndarray, columns: int) -> np.ndarray:
    """Bool mask over LiDAR columns whose azimuth passes through the box's footprint."""
    corners = box_corners(box_lidar[None])[0]
    centre_az = np.arctan2(box_lidar[1], box_lidar[0])
    rel = limit_period(np.arctan2(corners[:, 1], corners[:, 0]) - centre_az)
    if np.hypot(box_lidar[0], box_lidar[1]) < 0.5 * np.hypot(box_lidar[3], box_lidar[4]):
        return np.ones(columns, dtype=bool)  # the sensor is (almost) inside the footprint
    step = 2 * np.pi / columns
    c0 = int(np.floor((centre_az + rel.min()) / step)) - 1
    c1 = int(np.ceil((centre_az + rel.max()) / step)) + 1
    mask = np.zeros(columns, dtype=bool)
    mask[np.arange(c0, c1 + 1) % columns] = True
    return mask


def lidar_occlusions(world: FrameWorld, persons: np.ndarray, boxes_lidar: np.ndarray, dirs_lidar: np.ndarray,
                     columns: int, T_world_from_lidar: np.ndarray, first_hit_instance: np.ndarray) -> np.ndarray:
    """``1 - visible / unoccluded`` LiDAR rays for each person index in ``persons`` (-1: no ray reaches it).

    Unoccluded rays of a person are the rays (of its azimuth window) that intersect its mesh anywhere along
    their length -- the same as casting against a scene holding only that person -- found with one
    ``list_intersections`` call over the union of the windows.
    """
    out = np.full(len(persons), -1.0)
    if len(persons) == 0:
        return out
    cols = np.zeros(columns, dtype=bool)
    for b in boxes_lidar:
        cols |= _azimuth_window(b, columns)
    beams = len(dirs_lidar) // columns
    idx = (np.arange(beams)[:, None] * columns + np.flatnonzero(cols)[None, :]).ravel()
    R, o = T_world_from_lidar[:3, :3], T_world_from_lidar[:3, 3]
    rays = np.empty((len(idx), 6), dtype=np.float32)
    rays[:, :3] = o
    rays[:, 3:] = dirs_lidar[idx] @ R.T
    ans = world.scene.list_intersections(o3d.core.Tensor(rays))
    gid = ans["geometry_ids"].numpy().astype(np.int64)
    rid = ans["ray_ids"].numpy().astype(np.int64)
    person = gid >= 1
    n_geo = len(world.people) + 1
    pairs = np.unique(rid[person] * n_geo + gid[person])
    unocc = np.bincount(pairs % n_geo - 1, minlength=len(world.people))
    vis = np.bincount(first_hit_instance[first_hit_instance >= 0], minlength=len(world.people))
    for j, k in enumerate(persons):
        if unocc[k] > 0:
            out[j] = float(np.clip(1.0 - vis[k] / unocc[k], 0.0, 1.0))
    return out


def label_3d(people: list[PersonInstant], T_world_from_lidar: np.ndarray, point_instance: np.ndarray,
             cfg: LabelConfig, world: FrameWorld | None = None, dirs_lidar: np.ndarray | None = None,
             columns: int = 1024, first_hit_instance: np.ndarray | None = None) -> tuple[Boxes3D, np.ndarray]:
    """3D labels in the LiDAR frame; returns the labels and the person index of each label."""
    bw = boxes3d_world(people, cfg)
    bl = _to_lidar(bw, T_world_from_lidar)
    counts = np.bincount(point_instance[point_instance >= 0], minlength=len(people)) if len(people) else np.zeros(0, int)
    rng_xy = np.hypot(bl[:, 0], bl[:, 1]) if len(bl) else np.zeros(0)
    keep = np.flatnonzero((counts >= cfg.min_points_3d) & (rng_xy <= cfg.max_range_3d))
    occ = np.full(len(keep), -1.0)
    if world is not None and dirs_lidar is not None and first_hit_instance is not None:
        occ = lidar_occlusions(world, keep, bl[keep], dirs_lidar, columns, T_world_from_lidar, first_hit_instance)
    sitting = np.array([people[k].sitting for k in keep], dtype=bool)
    labels = Boxes3D.create(bl[keep], classes=np.where(sitting, SITTING_CLASS, "Pedestrian").astype(object),
                            track_ids=[people[k].track_id for k in keep], ignore=sitting, num_points=counts[keep],
                            occlusion=occ)
    return labels, keep


def _silhouette(world: FrameWorld, k: int, cam: CameraCalib, T_world_from_cam: np.ndarray, box_world: np.ndarray,
                cfg: LabelConfig) -> tuple[float, float]:
    """(pixels of the unoccluded silhouette inside the image, total silhouette pixels), stride-weighted."""
    W, H = cam.width, cam.height
    T_cam_world = invert_se3(T_world_from_cam)
    corners = box_corners(box_world[None])[0]
    pc = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    ext = (-W, -H, 2 * W, 2 * H)  # extended image plane
    if np.all(pc[:, 2] > 0.05):
        u = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx
        v = cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
        m = cfg.silhouette_margin_px
        u0, u1 = max(ext[0], int(np.floor(u.min())) - m), min(ext[2], int(np.ceil(u.max())) + m)
        v0, v1 = max(ext[1], int(np.floor(v.min())) - m), min(ext[3], int(np.ceil(v.max())) + m)
    else:
        u0, v0, u1, v1 = ext
    if u1 <= u0 or v1 <= v0:
        return 0.0, 0.0
    area = (u1 - u0) * (v1 - v0)
    stride = max(1, int(np.ceil(np.sqrt(area / cfg.silhouette_max_rays))))
    us = np.arange(u0, u1, stride)
    vs = np.arange(v0, v1, stride)
    uu, vv = np.meshgrid(us, vs)
    d_cam = np.column_stack([((uu.ravel() + 0.5) - cam.cx) / cam.fx, ((vv.ravel() + 0.5) - cam.cy) / cam.fy,
                             np.ones(uu.size)])
    d = (d_cam @ T_world_from_cam[:3, :3].T).astype(np.float32)
    o = np.broadcast_to(T_world_from_cam[:3, 3], d.shape).astype(np.float32)
    ans = world.person_scene(k).cast_rays(o3d.core.Tensor(np.concatenate([o, d], axis=1)))
    hit = np.isfinite(ans["t_hit"].numpy())
    inside = (uu.ravel() >= 0) & (uu.ravel() < W) & (vv.ravel() >= 0) & (vv.ravel() < H)
    w = float(stride * stride)
    return float((hit & inside).sum()) * w, float(hit.sum()) * w


def label_2d(world: FrameWorld, people: list[PersonInstant], instance: np.ndarray, cam: CameraCalib,
             T_world_from_lidar: np.ndarray, cfg: LabelConfig) -> Boxes2D:
    """2D labels for one camera from its instance mask ``(H, W)`` (person index, -1 none)."""
    flat = instance.ravel()
    sel = np.flatnonzero(flat >= 0)
    if len(sel) == 0 or not people:
        return Boxes2D.create()
    ids = flat[sel].astype(np.int64)
    counts = np.bincount(ids, minlength=len(people))
    rows, cols = np.divmod(sel, instance.shape[1])
    T_world_cam = T_world_from_lidar @ cam.T_lidar_from_cam
    bw = boxes3d_world(people, cfg)
    boxes, tids, ign, trunc, occ, cls = [], [], [], [], [], []
    order = np.argsort(ids, kind="stable")
    ids_s, rows_s, cols_s = ids[order], rows[order], cols[order]
    starts = np.searchsorted(ids_s, np.arange(len(people)))
    ends = np.searchsorted(ids_s, np.arange(len(people)), side="right")
    for k in range(len(people)):
        if counts[k] < cfg.min_visible_px:
            continue
        r, c = rows_s[starts[k]:ends[k]], cols_s[starts[k]:ends[k]]
        box = [float(c.min()), float(r.min()), float(c.max() + 1), float(r.max() + 1)]
        in_img, total = _silhouette(world, k, cam, T_world_cam, bw[k], cfg)
        visible = float(counts[k])
        o = 1.0 - visible / in_img if in_img > 0 else 0.0
        tr = 1.0 - in_img / total if total > 0 else 0.0
        sit = people[k].sitting
        boxes.append(box)
        tids.append(people[k].track_id)
        ign.append(sit or (box[3] - box[1]) < cfg.ignore_below_height_px)
        trunc.append(float(np.clip(tr, 0, 1)))
        occ.append(float(np.clip(o, 0, 1)))
        cls.append(SITTING_CLASS if sit else "Pedestrian")
    return Boxes2D.create(np.asarray(boxes).reshape(-1, 4), classes=np.asarray(cls, dtype=object), track_ids=tids,
                          ignore=ign, truncation=trunc, occlusion=occ)
