"""Fault-injection soak of the robot runtime (``runtime.pipeline.Pipeline``); prints ONE JSON line.

    .venv/bin/python bench/soak_runtime.py [--frames 10000] [--seed 0] [--json out.json]

A synthetic world (people walking at 0.5-1.5 m/s around the robot, which drives slowly) is sensed like the rig:
a LiDAR cloud of the floor and the people's surfaces (10 Hz) and, every third sweep, five camera images with
aligned uint16 depth images. The detectors are oracles that see only what the sensors delivered: the LiDAR
"detector" returns the people with at least 20 points of the cloud it was given, the camera "detector" the
projections of the people whose centre pixel the depth image measures at their depth. So a faulted input hurts
the detections exactly as much as it removes information, and the rest of the pipeline (input checks, point
cleaning, conversion, fusion, tracker) runs for real.

The same frames run twice: fault-free, and with faults injected at random (seeded): cameras dropping out,
depth frames missing or in the wrong unit, clouds empty / all-NaN / truncated to a sector / without intensity,
timestamps jittered / repeated / going backwards, gaps of 1-20 s, poses missing, a 2-million-point cloud.
Reported: exceptions escaping ``step`` (must be 0), RSS at start / end, p95 step latency of both runs, the
faults of each kind, and the recovery: the tracked recall over the 2 s after each fault ends, faulted run vs
fault-free run on the same frames (a track within 0.5 m of a person counts), over the windows in which no other
fault starts.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import resource
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from runtime.boxes import points_in_boxes, transform_boxes  # noqa: E402
from runtime.calib import RigCalib, default_jackal_rig  # noqa: E402
from runtime.config import RuntimeConfig  # noqa: E402
from runtime.pipeline import Frame, Pipeline  # noqa: E402

FAULTS = ("camera_dropout", "depth_missing", "depth_wrong_unit", "cloud_empty", "cloud_nan", "cloud_sector",
          "cloud_no_intensity", "timestamp_jitter", "timestamp_repeat", "timestamp_backwards", "gap", "pose_missing",
          "cloud_huge")
PERSON = np.array([0.6, 0.6, 1.7])  # l, w, h (m)
LIDAR_HEIGHT = 0.5


# ------------------------------------------------------------------------------------------------- world
@dataclasses.dataclass
class World:
    """People walking in a 16 m x 16 m room (world frame), the robot at the centre turning slowly."""

    start: np.ndarray  # (P, 2)
    vel: np.ndarray    # (P, 2) m/s

    @classmethod
    def make(cls, rng: np.random.Generator, n: int = 8) -> "World":
        ang = rng.uniform(0, 2 * np.pi, n)
        speed = rng.uniform(0.5, 1.5, n)
        return cls(rng.uniform(-6, 6, (n, 2)), np.column_stack([np.cos(ang), np.sin(ang)]) * speed[:, None])

    def people(self, t: float) -> np.ndarray:
        """World-frame boxes ``(P, 7)`` at time ``t``: straight walks reflected at the walls of +-7 m."""
        p = self.start + self.vel * t
        p = 7.0 - np.abs(np.mod(p + 7.0, 28.0) - 14.0)  # triangle wave in [-7, 7]
        z = -LIDAR_HEIGHT + PERSON[2] / 2
        n = len(p)
        return np.column_stack([p, np.full(n, z), np.tile(PERSON, (n, 1)), np.zeros(n)])

    @staticmethod
    def pose(t: float) -> np.ndarray:
        """``T_world_from_lidar``: the robot turns at 0.1 rad/s on the spot."""
        a = 0.1 * t
        T = np.eye(4)
        T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        return T


def lidar_cloud(rng: np.random.Generator, people_lidar: np.ndarray) -> np.ndarray:
    """A sweep ``(N, 4)``: floor points within 12 m and ~300 points on each person's near half (LiDAR frame)."""
    r = np.sqrt(rng.uniform(1.0, 144.0, 20000))
    a = rng.uniform(0, 2 * np.pi, 20000)
    floor = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(20000, -LIDAR_HEIGHT), rng.uniform(0, 0.3, 20000)])
    parts = [floor]
    for b in people_lidar:
        d = np.hypot(b[0], b[1])
        if d < 0.5 or d > 12.0:
            continue
        n = int(300 * min(1.0, (4.0 / d) ** 2)) + 30
        u = rng.uniform(-0.5, 0.5, (n, 3)) * b[3:6]
        toward = -b[:2] / d * 0.25  # the near surface
        parts.append(np.column_stack([b[0] + toward[0] + u[:, 0] * 0.3, b[1] + toward[1] + u[:, 1], b[2] + u[:, 2],
                                      rng.uniform(0.2, 0.6, n)]))
    return np.concatenate(parts).astype(np.float32)


def camera_frame(rig: RigCalib, people_lidar: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list]:
    """Per camera: an RGB image, a uint16 mm depth image (background 6 m, each person at its depth) and the
    people's projected 2D boxes ``(K, 4)`` x1, y1, x2, y2 (the oracle camera detector's answer)."""
    images, depths, boxes2d = [], [], []
    corners = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])
    for cam in rig.cameras:
        img = np.full((cam.height, cam.width, 3), 90, np.uint8)
        depth = np.full((cam.height, cam.width), 6000, np.uint16)
        found = []
        order = np.argsort(-np.hypot(people_lidar[:, 0], people_lidar[:, 1]))  # far first, near painted over
        for b in people_lidar[order]:
            pts = b[:3] + corners * b[3:6]
            uv, z = cam.project_lidar(pts)
            if (z <= 0.3).any():
                continue
            x1, y1 = np.clip(uv.min(axis=0), 0, [cam.width - 1, cam.height - 1]).astype(int)
            x2, y2 = np.clip(uv.max(axis=0), 0, [cam.width - 1, cam.height - 1]).astype(int)
            if x2 - x1 < 4 or y2 - y1 < 8:
                continue
            zc = float(cam.project_lidar(b[None, :3])[1][0])
            depth[y1:y2, x1:x2] = int(max(zc - 0.15, 0.3) * 1000)
            img[y1:y2, x1:x2] = (200, 60, 60)
            found.append([x1, y1, x2, y2])
        images.append(img)
        depths.append(depth)
        boxes2d.append(np.array(found, np.float64).reshape(-1, 4))
    return images, depths, boxes2d


class OracleLidar:
    """LiDAR detector: the people (LiDAR frame, set per sweep) with at least 20 points in the given cloud."""

    def __init__(self) -> None:
        self.people = np.zeros((0, 7))

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if len(self.people) == 0 or len(points) == 0:
            return np.zeros((0, 7)), np.zeros(0)
        n = points_in_boxes(points, self.people, margin=0.1).sum(axis=0)
        keep = n >= 20
        return self.people[keep], np.full(int(keep.sum()), 0.9)


class OracleCamera:
    """Camera detector: per image, the projected boxes whose centre pixel has a depth below the background."""

    def __init__(self) -> None:
        self.boxes: list[np.ndarray] = []
        self.index: dict[int, int] = {}

    def __call__(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for img in images:
            b = self.boxes[self.index[id(img)]] if id(img) in self.index else np.zeros((0, 4))
            out.append((b, np.full(len(b), 0.8)))
        return out


# ------------------------------------------------------------------------------------------------ faults
class Injector:
    """Seeded fault episodes: one starts with probability ``rate`` per frame, lasting 1-30 frames (timestamp and
    gap faults: one frame). ``apply`` changes a clean frame in place and returns the active fault (or None)."""

    def __init__(self, rng: np.random.Generator, rate: float = 0.03) -> None:
        self.rng, self.rate = rng, rate
        self.kind: str | None = None
        self.left = 0
        self.counts: Counter = Counter()
        self.ended: list[float] = []  # times at which an episode ended
        self.offset = 0.0  # accumulated time gaps (s)
        self.last_t = 0.0

    def apply(self, frame: Frame, t_clean: float) -> str | None:
        if self.left == 0:
            if self.kind is not None:
                self.ended.append((t_clean, self.kind))
                self.kind = None
            if self.rng.uniform() < self.rate:
                self.kind = str(self.rng.choice(FAULTS))
                one = self.kind.startswith(("timestamp", "gap", "cloud_huge"))
                self.left = 1 if one else int(self.rng.integers(1, 31))
                self.counts[self.kind] += 1
                if self.kind == "gap":
                    self.offset += float(self.rng.uniform(1.0, 20.0))
        frame.timestamp = t_clean + self.offset
        kind = self.kind
        if kind is not None:
            self.left -= 1
            getattr(self, "_" + kind)(frame)
        self.last_t = frame.timestamp
        return kind

    def _camera_dropout(self, f: Frame) -> None:
        if f.images is not None:
            for i in self.rng.choice(len(f.images), size=int(self.rng.integers(1, len(f.images) + 1)), replace=False):
                f.images[i] = None

    def _depth_missing(self, f: Frame) -> None:
        if f.depths is not None:
            f.depths[int(self.rng.integers(len(f.depths)))] = None

    def _depth_wrong_unit(self, f: Frame) -> None:
        if f.depths is not None:
            i = int(self.rng.integers(len(f.depths)))
            f.depths[i] = (f.depths[i] // 1000).astype(np.uint16)  # metres cast to uint16

    def _cloud_empty(self, f: Frame) -> None:
        f.points = np.zeros((0, 4), np.float32)

    def _cloud_nan(self, f: Frame) -> None:
        f.points = np.full_like(f.points, np.nan)

    def _cloud_sector(self, f: Frame) -> None:
        a = np.arctan2(f.points[:, 1], f.points[:, 0])
        a0 = self.rng.uniform(-np.pi, np.pi)
        f.points = f.points[np.abs(np.angle(np.exp(1j * (a - a0)))) < np.pi / 4]

    def _cloud_no_intensity(self, f: Frame) -> None:
        f.points = np.ascontiguousarray(f.points[:, :3])

    def _cloud_huge(self, f: Frame) -> None:
        f.points = np.repeat(f.points, -(-2_000_000 // len(f.points)), axis=0)

    def _timestamp_jitter(self, f: Frame) -> None:
        f.timestamp += float(self.rng.uniform(-0.03, 0.03))

    def _timestamp_repeat(self, f: Frame) -> None:
        f.timestamp = self.last_t

    def _timestamp_backwards(self, f: Frame) -> None:
        f.timestamp = self.last_t - float(self.rng.uniform(0.05, 1.0))

    def _gap(self, f: Frame) -> None:
        pass  # the offset was added when the episode started

    def _pose_missing(self, f: Frame) -> None:
        f.pose = None


# --------------------------------------------------------------------------------------------------- run
def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _recall(tracks: np.ndarray, people_world: np.ndarray) -> tuple[int, int]:
    """People (within 10 m of the robot, world frame) with a track centre within 0.5 m."""
    if len(people_world) == 0:
        return 0, 0
    if len(tracks) == 0:
        return 0, len(people_world)
    d = np.linalg.norm(people_world[:, None, :2] - tracks["box"][None, :, :2], axis=2)
    return int((d.min(axis=1) < 0.5).sum()), len(people_world)


def _default_tracker() -> dict[str, Any]:
    """The runtime's default tracker (``runtime/tracker=robot`` in configs/runtime/default.yaml)."""
    import configs

    return configs.tracker_preset("robot")


def run(n_frames: int, seed: int, faults: bool, camera_every: int = 3,
        tracker: dict[str, Any] | None = None) -> dict[str, Any]:
    """One pass over the synthetic world; per frame the clean time, recall counts and the step latency."""
    rng = np.random.default_rng(seed)
    world = World.make(rng)
    rig = default_jackal_rig(lidar_height=LIDAR_HEIGHT)
    cfg = dataclasses.asdict(RuntimeConfig())
    cfg["pipeline"]["parallel"] = False
    cfg["tracker"] = tracker if tracker is not None else _default_tracker()
    lidar, camera = OracleLidar(), OracleCamera()
    injector = Injector(np.random.default_rng(seed + 1)) if faults else None
    exceptions: Counter = Counter()
    times, hits, totals, lat, faulted = [], [], [], [], []
    rss_series: list[float] = []
    with Pipeline.from_config(cfg, rig, lidar, camera) as pipe:
        rss0 = None
        for k in range(n_frames):
            t = 0.1 * k
            pose = world.pose(t)
            people_w = world.people(t)
            people_l = transform_boxes(np.linalg.inv(pose), people_w)
            frame = Frame(timestamp=t, points=lidar_cloud(rng, people_l), pose=pose)
            if k % camera_every == 0:
                frame.images, frame.depths, camera.boxes = camera_frame(rig, people_l)
                camera.index = {id(img): i for i, img in enumerate(frame.images)}
            lidar.people = people_l
            faulted.append(injector is not None and injector.apply(frame, t) is not None)
            t0 = time.perf_counter()
            try:
                out = pipe.step(frame)
            except Exception as exc:  # counted, never expected
                exceptions[type(exc).__name__] += 1
                out = pipe.tracks
            lat.append((time.perf_counter() - t0) * 1e3)
            near = people_w[np.hypot(people_l[:, 0], people_l[:, 1]) <= 10.0]
            h, n = _recall(out, near)
            times.append(t)
            hits.append(h)
            totals.append(n)
            if k == min(200, n_frames - 1):
                rss0 = _rss_mb()
            if k % 1000 == 999:
                rss_series.append(round(_rss_mb(), 1))
        rss1 = _rss_mb()
        skips = dict(pipe.skips)
    return {"times": np.array(times), "hits": np.array(hits), "totals": np.array(totals), "lat": np.array(lat),
            "faulted": np.array(faulted, bool),
            "exceptions": dict(exceptions), "rss_mb": [round(rss0 or 0.0, 1), round(rss1, 1)], "skips": skips,
            "rss_series": rss_series,
            "faults": dict(injector.counts) if injector else {}, "ended": injector.ended if injector else []}


def soak(n_frames: int = 10000, seed: int = 0) -> dict[str, Any]:
    """Both runs and the summary (see the module docstring)."""
    clean = run(n_frames, seed, faults=False)
    faulty = run(n_frames, seed, faults=True)
    rec_f = rec_c = 0.0
    windows = 0
    t = clean["times"]
    by_kind: dict[str, list[float]] = {}
    for end, kind in faulty["ended"]:
        w = (t >= end) & (t < end + 2.0)
        if clean["totals"][w].sum() == 0 or faulty["faulted"][w].any():
            continue  # nobody to find, or the next fault already started: not a recovery window
        windows += 1
        f = faulty["hits"][w].sum() / clean["totals"][w].sum()
        c = clean["hits"][w].sum() / clean["totals"][w].sum()
        rec_f += f
        rec_c += c
        by_kind.setdefault(kind, []).append(f - c)
    return {
        "bench": "soak_runtime", "frames": n_frames, "seed": seed,
        "faults": faulty["faults"], "fault_episodes": int(sum(faulty["faults"].values())),
        "exceptions": faulty["exceptions"], "exceptions_clean": clean["exceptions"],
        "rss_mb_start_end": faulty["rss_mb"], "rss_mb_start_end_clean": clean["rss_mb"],
        "rss_mb_every_1000_frames": faulty["rss_series"],
        "p50_ms": round(float(np.median(faulty["lat"])), 2), "p95_ms": round(float(np.percentile(faulty["lat"], 95)), 2),
        "p95_ms_clean": round(float(np.percentile(clean["lat"], 95)), 2),
        "recovery_windows": windows,
        "recall_after_minus_clean_by_kind": {k: round(float(np.mean(v)), 4) for k, v in sorted(by_kind.items())},
        "recall_after_faults": round(rec_f / max(windows, 1), 4),
        "recall_after_faults_clean": round(rec_c / max(windows, 1), 4),
        "recall_overall": round(float(faulty["hits"].sum() / max(faulty["totals"].sum(), 1)), 4),
        "recall_overall_clean": round(float(clean["hits"].sum() / max(clean["totals"].sum(), 1)), 4),
        "skips": faulty["skips"],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)  # the rate-limited warnings would flood a 10,000-frame run
    res = soak(args.frames, args.seed)
    line = json.dumps(res)
    print(line)
    if args.json:
        args.json.write_text(line + "\n")
    return res


if __name__ == "__main__":
    main()
