"""One simulated sequence: scene, crowd, robot, sensors and labels, yielded frame by frame as Samples.

Random streams are independent per concern (scene, people, motion, LiDAR noise, camera noise, mocap noise),
all derived from the sequence seed, so e.g. changing the camera stride does not change the LiDAR data.
Time: frame ``f`` is at ``f / lidar.rate_hz`` seconds; motion is integrated with ``substeps`` steps per frame.
"""
from __future__ import annotations

import csv
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from runtime.calib import RigCalib, default_jackal_rig
from runtime.transforms import make_se3, rot_to_quat, rot_x, rot_y, rot_z

from datasets.sample import Boxes3D, CameraFrame, Sample

from .camera import CameraRender, Lighting, NoiseBank, draw_lighting, pixel_rays, render_rig
from .config import SimConfig
from .labels import PersonInstant, boxes3d_world, label_2d, label_3d
from .lidar import LidarScan, beam_directions, simulate_lidar
from .materials import MaterialTable
from .motion import Crowd, RobotDriver
from .pedestrians import PersonModel, PersonSpec, draw_person_spec
from .randomise import SensorDraw, draw_sensor, fov_mask, kitti_draw, nominal_draw
from .raycast import FrameWorld, PersonGeometry
from .scene import StaticScene, build_static_scene

__all__ = ["SimTruth", "SimFrame", "SequenceSimulator", "make_rig", "MOCAP_COLUMNS"]

log = logging.getLogger(__name__)

MOCAP_COLUMNS = ["timestamp", "body", "x", "y", "z", "qx", "qy", "qz", "qw"]


def make_rig(cfg: SimConfig) -> RigCalib:
    """The simulated rig: ``default_jackal_rig`` with the configured LiDAR height and camera intrinsics."""
    c = cfg.camera
    return default_jackal_rig(lidar_height=cfg.lidar.height, width=c.width, height=c.height, hfov_deg=c.hfov_deg,
                              vfov_deg=c.vfov_deg, tilt_up_deg=c.tilt_up_deg)


@dataclass
class SimTruth:
    """Ground truth behind one Sample (not written to disk).

    Attributes:
        lidar: the scan with noise-free points and per-point person index.
        people: every person of the scene at this instant.
        label_person: person index of each 3D label (``sample.boxes`` row order).
        boxes_world: ``(P, 7)`` world boxes of every person (floor at z = 0).
        renders: per-camera renders (instance masks, clean depth) or None on LiDAR-only frames.
    """

    lidar: LidarScan
    people: list[PersonInstant]
    label_person: np.ndarray
    boxes_world: np.ndarray
    renders: list[CameraRender] | None = None


@dataclass
class SimFrame:
    sample: Sample
    truth: SimTruth


@dataclass
class _Person:
    spec: PersonSpec
    model: PersonModel
    mat_ids: np.ndarray  # (T,) material id per triangle in the scene's table
    track_id: int


@dataclass
class _MocapBuffer:
    times: list[float] = field(default_factory=list)
    robot: list[np.ndarray] = field(default_factory=list)  # T_world_from_lidar per sample
    people: list[np.ndarray] = field(default_factory=list)  # (P, 3): x, y, heading per sample
    frame_times: list[float] = field(default_factory=list)
    apex: list[np.ndarray] = field(default_factory=list)  # (P, 3) head apex in the person frame per frame


class SequenceSimulator:
    """Simulate one sequence. Iterate to get :class:`SimFrame` objects; then :meth:`write_mocap_csv`.

    Args:
        cfg: the simulator configuration.
        seed: the scene seed (layout, crowd, motion and noise all follow from it).
        frames: number of LiDAR frames (10 Hz by default).
        camera_stride: render the cameras on frames ``f % camera_stride == 0`` (0 = never).
        name: sequence name used in the Samples.
        hard_negative: force an empty scene (True), a crowd (False) or draw from ``crowd.hard_negative_ratio``
            (None; that draw comes first in the people stream, so None and False give different crowds for the
            same seed -- :mod:`datasets.sim.generate` always passes it explicitly).
        randomise: domain randomisation (``cfg.randomisation``, :mod:`datasets.sim.randomise`): the sequence's
            LiDAR model, height, tilt, dropouts, mixed pixels, intensity gain or the KITTI-AGV geometry, and the
            outdoor scene mix, all drawn from a seventh random stream (the other six are unchanged).
        kitti_geometry: the KITTI-AGV geometry alone (:func:`datasets.sim.randomise.kitti_draw`), with the
            outdoor scene mix.
    """

    def __init__(self, cfg: SimConfig, seed: int, frames: int, camera_stride: int = 1, name: str | None = None,
                 hard_negative: bool | None = None, randomise: bool = False, kitti_geometry: bool = False) -> None:
        self.cfg, self.seed, self.frames, self.camera_stride = cfg, int(seed), int(frames), int(camera_stride)
        self.name = name or f"sim_{seed:07d}"
        ss = np.random.SeedSequence([int(seed), 7919])
        r_scene, r_people, r_motion, r_lidar, r_cam, r_mocap, r_dr = (np.random.default_rng(s) for s in ss.spawn(7))
        self.rng_lidar, self.rng_cam, self.rng_mocap = r_lidar, r_cam, r_mocap
        self.rig = make_rig(cfg)
        randomise = bool(randomise and cfg.randomisation.enabled)
        if kitti_geometry:
            self.sensor: SensorDraw = kitti_draw(cfg, r_dr)
        else:
            self.sensor = draw_sensor(cfg, r_dr) if randomise else nominal_draw(cfg)
        scene_cfg = cfg
        if (randomise or kitti_geometry) and r_dr.random() < cfg.randomisation.outdoor_prob:
            scene_cfg = replace(cfg, room=replace(cfg.room, outdoor_prob=1.0))
        self.static: StaticScene = build_static_scene(scene_cfg, r_scene)
        self.table = MaterialTable(self.static.materials)
        self.lighting: Lighting = draw_lighting(cfg.camera, self.static.ceiling, r_scene)
        nav = self.static.nav
        assert nav is not None
        self.comp_robot = nav.main_component(cfg.robot.clearance)
        self.comp_people = nav.main_component(cfg.crowd.person_radius + 0.1)
        if not self.comp_robot.any():
            self.comp_robot = nav.main_component(cfg.crowd.person_radius)
        robot_start = nav.sample_free(r_motion, cfg.robot.clearance * 0.5, component=self.comp_robot)[0]
        stationary = r_motion.random() < cfg.robot.stationary_prob
        self.robot = RobotDriver(cfg.robot, nav, self.comp_robot, r_motion, robot_start,
                                 float(r_motion.uniform(-np.pi, np.pi)), stationary)
        if hard_negative is None:
            hard_negative = bool(r_people.random() < cfg.crowd.hard_negative_ratio)
        self.hard_negative = hard_negative
        self.people: list[_Person] = []
        start, heading, mobile, speed = self._draw_people(r_people, robot_start, 0 if hard_negative else None)
        self.table.refresh()
        self.crowd = Crowd(cfg.crowd, cfg.pedestrians, nav, self.comp_people, r_motion, start, heading, mobile, speed)
        self.heights = np.array([p.spec.height for p in self.people])
        self.dirs_lidar = beam_directions(self.sensor.lidar)
        self.rays_cam = [pixel_rays(c) for c in self.rig.cameras]
        self._mocap = _MocapBuffer()
        self._noise: NoiseBank | None = None
        self._sub_dt = 1.0 / (cfg.lidar.rate_hz * cfg.substeps)
        self._mocap_every = max(1, int(round(cfg.lidar.rate_hz * cfg.substeps / cfg.mocap.rate_hz)))
        log.debug("sequence %s: %s %.1fx%.1f m, %d people, hard_negative=%s", self.name, self.static.kind,
                  self.static.length, self.static.width, len(self.people), hard_negative)

    # ------------------------------------------------------------------ setup
    def _draw_people(self, rng: np.random.Generator, robot_xy: np.ndarray, force_n: int | None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.cfg
        pc = cfg.pedestrians
        n = force_n if force_n is not None else int(rng.integers(int(cfg.crowd.count[0]), int(cfg.crowd.count[1]) + 1))
        chairs = list(self.static.chairs)
        rng.shuffle(chairs)
        nav = self.static.nav
        starts, heads, mobile, speeds = [], [], [], []
        for k in range(n):
            u = rng.random()
            if u < pc.sitting_prob and chairs:
                behaviour = "sit"
            elif u < pc.sitting_prob + pc.standing_prob:
                behaviour = "stand"
            else:
                behaviour = "walk"
            spec = draw_person_spec(pc, cfg.materials, rng, behaviour)
            if behaviour == "sit":
                ch = chairs.pop()
                pos, yaw = ch.position[:2].copy(), ch.yaw
            else:
                pos = None
                for _ in range(40):
                    cand = nav.sample_free(rng, cfg.crowd.person_radius + 0.1, component=self.comp_people)[0]
                    if np.linalg.norm(cand - robot_xy) < 1.5:
                        continue
                    if starts and np.min(np.linalg.norm(np.asarray(starts) - cand, axis=1)) < 0.8:
                        continue
                    pos = cand
                    break
                if pos is None:
                    continue
                yaw = float(rng.uniform(-np.pi, np.pi))
            model = PersonModel(spec, pc)
            if behaviour == "sit":
                model.seat_height = float(ch.position[2])
            mat_index = {key: self.table.add(m) for key, m in model.materials.items()}
            mat_ids = np.array([mat_index[k] for k in model.triangle_material_key], dtype=np.int64)
            self.people.append(_Person(spec=spec, model=model, mat_ids=mat_ids, track_id=len(self.people)))
            starts.append(pos)
            heads.append(yaw)
            mobile.append(behaviour == "walk")
            speeds.append(spec.speed)
        return (np.asarray(starts, dtype=np.float64).reshape(-1, 2), np.asarray(heads, dtype=np.float64),
                np.asarray(mobile, dtype=bool), np.asarray(speeds, dtype=np.float64))

    # ------------------------------------------------------------------ state
    def T_world_from_lidar(self) -> np.ndarray:
        """The robot's reference LiDAR frame (level, ``lidar.height`` above the floor): what samples are in."""
        s = self.robot.state
        return make_se3(rot_z(s.yaw), np.array([s.pos[0], s.pos[1], self.cfg.lidar.height]))

    def T_world_from_sensor(self) -> np.ndarray:
        """The simulated LiDAR itself: the reference frame at the drawn height, pitched and rolled."""
        s, d = self.robot.state, self.sensor
        R = rot_z(s.yaw) @ rot_y(d.pitch) @ rot_x(d.roll)
        return make_se3(R, np.array([s.pos[0], s.pos[1], d.height]))

    def _record_mocap(self, t: float) -> None:
        st = self.crowd.state
        self._mocap.times.append(t)
        self._mocap.robot.append(self.T_world_from_lidar())
        self._mocap.people.append(np.column_stack([st.pos, st.heading]) if len(st.pos) else np.zeros((0, 3)))

    def _advance(self, frame: int) -> None:
        dt = self._sub_dt
        for s in range(self.cfg.substeps):
            self.crowd.step(dt, self.robot.state.pos)
            self.robot.step(dt, self.crowd.state.pos)
            k = (frame - 1) * self.cfg.substeps + s + 1
            if self.cfg.mocap.enabled and k % self._mocap_every == 0:
                self._record_mocap(k * dt)

    def _pose_people(self, t: float) -> tuple[list[PersonInstant], list[PersonGeometry]]:
        st = self.crowd.state
        phase, amp = self.crowd.gait(self.heights) if self.people else (np.zeros(0), np.zeros(0))
        inst, geoms = [], []
        for k, p in enumerate(self.people):
            V = p.model.pose(float(phase[k]), float(amp[k]), t)
            c, s = np.cos(st.heading[k]), np.sin(st.heading[k])
            Vw = V @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + np.array([st.pos[k, 0], st.pos[k, 1], 0.0])
            sitting = p.spec.behaviour == "sit"
            env = None if sitting or self.cfg.labels.box_style != "envelope" else \
                p.model.gait_envelope(self.cfg.labels.envelope_phases)
            inst.append(PersonInstant(track_id=p.track_id, local_vertices=V, position=st.pos[k].copy(),
                                      heading=float(st.heading[k]), height=p.spec.height, sitting=sitting,
                                      envelope=env))
            geoms.append(PersonGeometry(vertices=Vw, triangles=p.model.triangles, tri_material=p.mat_ids))
        return inst, geoms

    # ------------------------------------------------------------------ frames
    def __iter__(self) -> Iterator[SimFrame]:
        cfg = self.cfg
        if cfg.mocap.enabled:
            self._record_mocap(0.0)
        for f in range(self.frames):
            if f > 0:
                self._advance(f)
            t = f / cfg.lidar.rate_hz
            yield self._frame(f, t)

    def _frame(self, f: int, t: float) -> SimFrame:
        cfg = self.cfg
        people, geoms = self._pose_people(t)
        if cfg.mocap.enabled:
            self._mocap.frame_times.append(t)
            self._mocap.apex.append(np.array([p.local_vertices[p.local_vertices[:, 2].argmax()] for p in people])
                                    .reshape(-1, 3))
        world = FrameWorld(self.static.mesh.vertices, self.static.mesh.triangles, self.static.tri_material, geoms,
                           self.table.glass)
        T = self.T_world_from_lidar()
        T_sensor = self.T_world_from_sensor()
        d = self.sensor
        scan = simulate_lidar(world, T_sensor, self.dirs_lidar, self.table, d.lidar,
                              cfg.materials.glass_transmit_prob, self.rng_lidar, draw=d)
        if d.kitti:
            scan = _crop_scan(scan, fov_mask(scan.clean, d.crop_azimuth, d.crop_hfov, d.crop_vfov))
        boxes, keep = label_3d(people, T_sensor, scan.instance, cfg.labels, world, self.dirs_lidar, d.lidar.columns,
                               scan.first_hit_instance)
        if d.kitti:  # KITTI labels only what its camera sees: centres inside the crop's horizontal window
            inside = fov_mask(boxes.boxes[:, :3] * np.array([1.0, 1.0, 0.0]), d.crop_azimuth, d.crop_hfov,
                              (-np.pi / 2, np.pi / 2))
            boxes, keep = boxes.select(inside), keep[inside]
        if d.dz or d.pitch or d.roll:
            scan, boxes = _to_reference(scan, boxes, d.dz)
        cams: list[CameraFrame] = []
        renders = None
        if self.camera_stride > 0 and f % self.camera_stride == 0:
            renders = render_rig(world, T, self.rig, self.rays_cam, self.table, self.lighting, cfg.camera, cfg.depth,
                                 cfg.materials, self.rng_cam, shadows=cfg.camera.shadows, noise=self._noise_bank())
            for cam, r in zip(self.rig.cameras, renders):
                b2 = label_2d(world, people, r.instance, cam, T, cfg.labels)
                cams.append(CameraFrame(name=cam.name, image=r.image, depth_mm=r.depth_mm, boxes2d=b2))
        sample = Sample(sequence=self.name, frame_id=f"{f:06d}", timestamp=float(t), points=scan.points, boxes=boxes,
                        cameras=cams, calib=self.rig, T_world_from_lidar=T,
                        meta={"source": "sim", "seed": self.seed, "scene": self.static.kind,
                              "hard_negative": self.hard_negative, "people": len(self.people),
                              "sensor": d.describe()})
        truth = SimTruth(lidar=scan, people=people, label_person=keep, boxes_world=boxes3d_world(people, cfg.labels),
                         renders=renders)
        return SimFrame(sample=sample, truth=truth)

    def _noise_bank(self) -> NoiseBank:
        if self._noise is None:
            self._noise = NoiseBank(self.rng_cam)
        return self._noise

    # ------------------------------------------------------------------ mocap
    def mocap_rows(self) -> list[tuple]:
        """Mocap samples recorded so far as rows ``(t, body, x, y, z, qx, qy, qz, qw)`` with marker noise."""
        mc, buf, rng = self.cfg.mocap, self._mocap, self.rng_mocap
        if not buf.times:
            return []
        times = np.asarray(buf.times)
        ft = np.asarray(buf.frame_times) if buf.frame_times else np.zeros(1)
        P = len(self.people)
        apex = np.stack(buf.apex) if buf.apex else np.zeros((1, P, 3))
        apex_t = np.stack([np.stack([np.interp(times, ft, apex[:, k, j]) for j in range(3)], axis=1)
                           for k in range(P)]) if P else np.zeros((0, len(times), 3))
        off = make_se3(None, np.asarray(mc.robot_body_offset))
        rows = []
        for i, t in enumerate(times):
            bodies = [(mc.robot_body, buf.robot[i] @ off)]
            for k in range(P):
                x, y, yaw = buf.people[i][k]
                R = rot_z(yaw)
                p = np.array([x, y, 0.0]) + R @ apex_t[k, i] + np.array([0, 0, mc.helmet_offset])
                bodies.append((f"{mc.helmet_prefix}_{self.people[k].track_id:03d}", make_se3(R, p)))
            for name, Tb in bodies:
                if rng.random() < mc.dropout_prob:
                    continue
                pos = Tb[:3, 3] + rng.normal(0, mc.position_noise, 3)
                rv = np.radians(mc.rotation_noise_deg) * rng.normal(size=3)
                R = _rotvec(rv) @ Tb[:3, :3]
                q = rot_to_quat(R)
                rows.append((float(t), name, *pos.tolist(), *q.tolist()))
        return rows

    def write_mocap_csv(self, path: str | Path) -> int:
        """Write the mocap CSV (columns :data:`MOCAP_COLUMNS`); returns the number of rows."""
        rows = self.mocap_rows()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(MOCAP_COLUMNS)
            for r in rows:
                w.writerow([f"{r[0]:.4f}", r[1]] + [f"{v:.5f}" for v in r[2:5]] + [f"{v:.6f}" for v in r[5:]])
        return len(rows)


def _crop_scan(scan: LidarScan, mask: np.ndarray) -> LidarScan:
    """The returns of ``scan`` where ``mask`` ``(N,)`` (``first_hit_instance``, per ray, is kept whole)."""
    return LidarScan(points=scan.points[mask], clean=scan.clean[mask], instance=scan.instance[mask],
                     ray_index=scan.ray_index[mask], first_hit_instance=scan.first_hit_instance)


def _to_reference(scan: LidarScan, boxes: Boxes3D, dz: float) -> tuple[LidarScan, Boxes3D]:
    """Sensor frame -> the robot's reference LiDAR frame: ``+dz`` in z for the points and the box centres (the
    tilt stays in; :mod:`datasets.sim.randomise`)."""
    pts = scan.points.copy()
    pts[:, 2] += np.float32(dz)
    clean = scan.clean + np.array([0.0, 0.0, dz])
    b = boxes.boxes.copy()
    b[:, 2] += dz
    return (LidarScan(points=pts, clean=clean, instance=scan.instance, ray_index=scan.ray_index,
                      first_hit_instance=scan.first_hit_instance), replace(boxes, boxes=b))


def _rotvec(v: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(v))
    if th < 1e-12:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
