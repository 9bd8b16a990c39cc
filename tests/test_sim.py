"""Tests of the sensor-rig simulator (datasets/sim): labels from the ray casts, depth model, generation."""
from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from runtime.boxes import points_in_boxes

from datasets.sim.config import SimConfig, SplitConfig, config_hash, small_test_config
from datasets.sim.simulator import SequenceSimulator

log = logging.getLogger(__name__)


@pytest.fixture(scope="module")
def cam_frames() -> list:
    """Three frames of a crowded scene with cameras at 160 x 120 (fast)."""
    cfg = small_test_config(frames=3, width=160, height=120, people=(10.0, 14.0))
    return list(SequenceSimulator(cfg, seed=11, frames=3, camera_stride=1))


@pytest.fixture(scope="module")
def lidar_frames() -> list:
    """LiDAR-only frames from several scenes."""
    cfg = small_test_config(people=(8.0, 14.0))
    frames = []
    for seed in (1, 2, 3):
        frames.extend(SequenceSimulator(cfg, seed=seed, frames=3, camera_stride=0))
    return frames


def test_points_format(lidar_frames: list) -> None:
    for fr in lidar_frames:
        p = fr.sample.points
        assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 4
        assert 30_000 < len(p) <= 64 * 1024
        assert np.all(np.isfinite(p))
        assert not np.any(np.all(p[:, :3] == 0, axis=1))
        assert p[:, 3].min() >= 0 and p[:, 3].max() <= 1


def test_lidar_hits_of_each_person_lie_in_its_box(lidar_frames: list) -> None:
    """Exact on the noise-free hits (margin 0); the noisy points outside are counted and reported."""
    checked = outside_noisy = total_noisy = 0
    for fr in lidar_frames:
        b, tr = fr.sample.boxes, fr.truth
        for j, k in enumerate(tr.label_person):
            mine = tr.lidar.instance == k
            assert b.num_points[j] == int(mine.sum())
            if b.num_points[j] < 10:
                continue
            inside = points_in_boxes(tr.lidar.clean[mine], b.boxes[j:j + 1], margin=0.0)[:, 0]
            assert inside.all(), f"{fr.sample.frame_id} track {b.track_ids[j]}: {(~inside).sum()} clean hits outside"
            noisy = points_in_boxes(fr.sample.points[mine], b.boxes[j:j + 1], margin=0.0)[:, 0]
            outside_noisy += int((~noisy).sum())
            total_noisy += len(noisy)
            checked += 1
    assert checked >= 20
    frac = outside_noisy / total_noisy
    print(f"\n[sim] {checked} boxes: all clean hits inside; noisy points outside (range noise): "
          f"{outside_noisy}/{total_noisy} = {frac:.1%}")
    assert frac < 0.25  # noise of 1.5 cm along the ray pushes only the surface-grazing hits out


def test_boxes_are_sane(lidar_frames: list) -> None:
    for fr in lidar_frames:
        b = fr.sample.boxes
        assert len(b) > 0
        ped = b.classes == "Pedestrian"
        assert np.all((b.boxes[ped, 5] >= 1.50) & (b.boxes[ped, 5] <= 1.95 + 1e-9))
        # boxes stand on the floor: bottom at -lidar_height in the LiDAR frame
        assert np.allclose(b.boxes[:, 2] - b.boxes[:, 5] / 2, -0.5, atol=1e-9)
        assert np.all(b.boxes[:, 3] > 0.1) and np.all(b.boxes[:, 4] > 0.2)
        assert np.all(b.boxes[:, 3] < 1.4) and np.all(b.boxes[:, 4] < 1.2)
        assert np.all((b.occlusion >= 0) & (b.occlusion <= 1))
        assert len(set(b.track_ids.tolist())) == len(b)
        assert np.array_equal(b.ignore, b.classes == "Person_sitting")


def test_2d_boxes_agree_with_projected_lidar_points(cam_frames: list) -> None:
    checked = 0
    worst = 0.0
    for fr in cam_frames:
        s, tr = fr.sample, fr.truth
        for cam, cf, rend in zip(s.calib.cameras, s.cameras, tr.renders):
            for j in range(len(cf.boxes2d)):
                tid = cf.boxes2d.track_ids[j]
                k = next(i for i, p in enumerate(tr.people) if p.track_id == tid)
                pts = tr.lidar.clean[tr.lidar.instance == k]
                if len(pts) == 0:
                    continue
                uv, z = cam.project_lidar(pts)
                ok = (z > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
                pix = np.floor(uv[ok]).astype(int)
                seen = rend.instance[pix[:, 1], pix[:, 0]] == k  # the camera sees this person there too
                uv_vis = uv[ok][seen]
                if len(uv_vis) == 0:
                    continue
                x1, y1, x2, y2 = cf.boxes2d.boxes[j]
                over = np.maximum.reduce([x1 - uv_vis[:, 0], uv_vis[:, 0] - x2, y1 - uv_vis[:, 1], uv_vis[:, 1] - y2,
                                          np.zeros(len(uv_vis))])
                worst = max(worst, float(over.max()))
                assert over.max() <= 1.0, f"track {tid} in {cam.name}: a visible point {over.max():.2f} px outside"
                checked += 1
    print(f"\n[sim] {checked} 2D boxes checked against projected LiDAR points; worst overshoot {worst:.3f} px")
    assert checked >= 10


def test_2d_labels_fields(cam_frames: list) -> None:
    n = 0
    for fr in cam_frames:
        for cf in fr.sample.cameras:
            b = cf.boxes2d
            n += len(b)
            assert cf.image.shape == (120, 160, 3) and cf.image.dtype == np.uint8
            assert cf.depth_mm.shape == (120, 160) and cf.depth_mm.dtype == np.uint16
            if len(b):
                assert np.all(b.boxes[:, 2] > b.boxes[:, 0]) and np.all(b.boxes[:, 3] > b.boxes[:, 1])
                assert np.all((b.boxes[:, [0, 2]] >= 0) & (b.boxes[:, [0, 2]] <= 160))
                assert np.all((b.occlusion >= 0) & (b.occlusion <= 1))
                assert np.all((b.truncation >= 0) & (b.truncation <= 1))
                # boxes touching the border are the truncated ones
                touching = (b.boxes[:, 0] <= 0) | (b.boxes[:, 2] >= 160) | (b.boxes[:, 1] <= 0) | (b.boxes[:, 3] >= 120)
                assert np.all(b.truncation[~touching] < 0.05)
    assert n >= 10


@pytest.fixture(scope="module")
def depth_pairs() -> dict[str, np.ndarray]:
    """Noisy camera depth vs the LiDAR's noise-free z at the same surface, full-resolution D455 cameras."""
    cfg = SimConfig()
    cfg.room = replace(cfg.room, corridor_prob=0.0, room_length=(16.0, 20.0), room_width=(14.0, 18.0))
    cfg.crowd = replace(cfg.crowd, count=(4.0, 6.0), hard_negative_ratio=0.0)
    z_l, z_d = [], []
    for fr in SequenceSimulator(cfg, seed=5, frames=1, camera_stride=1):
        s, tr = fr.sample, fr.truth
        for cam, cf, rend in zip(s.calib.cameras, s.cameras, tr.renders):
            uv, z = cam.project_lidar(tr.lidar.clean)
            ok = (z > 0.3) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
            pix = np.floor(uv[ok]).astype(int)
            d = cf.depth_mm[pix[:, 1], pix[:, 0]].astype(np.float64) / 1000.0
            clean = rend.depth_clean[pix[:, 1], pix[:, 0]].astype(np.float64)
            # Same surface: the pixel's noise-free depth matches the LiDAR point (removes occlusion and the
            # sub-pixel offset between the LiDAR point and the pixel centre) and the camera measured something.
            same = (np.abs(clean - z[ok]) < 0.002) & (d > 0)
            z_l.append(z[ok][same])
            z_d.append(d[same])
    return {"lidar": np.concatenate(z_l), "depth": np.concatenate(z_d)}


def test_depth_agrees_with_lidar_and_follows_z2(depth_pairs: dict[str, np.ndarray]) -> None:
    zl, zd = depth_pairs["lidar"], depth_pairs["depth"]
    err = np.abs(zd - zl)
    cfg = SimConfig()
    fx = (cfg.camera.width / 2) / np.tan(np.radians(cfg.camera.hfov_deg) / 2)
    med = {}
    for zc in (2.0, 5.0, 8.0):
        sel = np.abs(zl - zc) < 0.25 * (1 + zc / 4)
        assert sel.sum() >= 150, f"only {sel.sum()} pairs near {zc} m"
        med[zc] = float(np.median(err[sel]))
        sigma = zc ** 2 / (cfg.depth.baseline * fx) * cfg.depth.disparity_error_px
        # median |N(0, sigma)| = 0.674 sigma; sampling error of a median of >= 150 values is < 10 %
        assert 0.674 * sigma * 0.7 < med[zc] < 0.674 * sigma * 1.3, (zc, med[zc], sigma)
    ratio = med[8.0] / med[2.0]
    # z^2 law: 16; each median has ~ 1.17 / sqrt(N) relative error (N >= 150: < 10 %), so the ratio is
    # within about +-30 % at 2 sigma.
    centres = np.arange(1.5, 9.01, 0.5)
    mz, me = [], []
    for zc in centres:
        sel = np.abs(zl - zc) < 0.25
        if sel.sum() >= 50:
            mz.append(np.median(zl[sel]))
            me.append(np.median(err[sel]))
    slope = np.polyfit(np.log(mz), np.log(me), 1)[0]
    print(f"\n[sim] depth vs LiDAR median |error|: 2 m {med[2.0] * 1000:.1f} mm, 5 m {med[5.0] * 1000:.1f} mm, "
          f"8 m {med[8.0] * 1000:.1f} mm; ratio 8/2 = {ratio:.1f} (z^2 law: 16); fitted exponent {slope:.2f}")
    assert 16 * 0.7 < ratio < 16 * 1.3
    assert 1.8 < slope < 2.2


def test_determinism() -> None:
    cfg = small_test_config(frames=2, width=96, height=72)
    a = list(SequenceSimulator(cfg, seed=21, frames=2, camera_stride=1))
    b = list(SequenceSimulator(cfg, seed=21, frames=2, camera_stride=1))
    for fa, fb in zip(a, b):
        assert np.array_equal(fa.sample.points, fb.sample.points)
        assert np.array_equal(fa.sample.boxes.boxes, fb.sample.boxes.boxes)
        assert np.array_equal(fa.sample.T_world_from_lidar, fb.sample.T_world_from_lidar)
        for ca, cb in zip(fa.sample.cameras, fb.sample.cameras):
            assert np.array_equal(ca.image, cb.image) and np.array_equal(ca.depth_mm, cb.depth_mm)
            assert np.array_equal(ca.boxes2d.boxes, cb.boxes2d.boxes)
    c = next(iter(SequenceSimulator(cfg, seed=22, frames=1, camera_stride=0)))
    assert not np.array_equal(c.sample.points, a[0].sample.points)
    # the camera stride does not change the LiDAR stream (independent random streams)
    d = list(SequenceSimulator(cfg, seed=21, frames=2, camera_stride=0))
    assert np.array_equal(d[1].sample.points, a[1].sample.points)


def test_split_seeds_disjoint() -> None:
    from datasets.sim.generate import check_disjoint_seeds, sequence_specs

    cfg = SimConfig()
    seeds = {s: {x.seed for x in sequence_specs(cfg, s)} for s in cfg.generation.splits}
    assert set(seeds) == {"train", "val", "test", "test_kitti"}
    names = sorted(seeds)
    assert all(not (seeds[a] & seeds[b]) for i, a in enumerate(names) for b in names[i + 1:])
    check_disjoint_seeds(cfg)
    bad = SimConfig()
    bad.generation.splits = {"a": SplitConfig(3, 2, 1, 0), "b": SplitConfig(3, 2, 1, 2)}
    with pytest.raises(ValueError, match="seed"):
        check_disjoint_seeds(bad)
    test = cfg.generation.splits["test"]
    assert test.frames == 600  # one minute at 10 Hz
    negatives = [x.name for x in sequence_specs(cfg, "train") if x.hard_negative]
    assert len(negatives) == round(cfg.generation.splits["train"].sequences * cfg.crowd.hard_negative_ratio) >= 1


def test_config_hash_ignores_location_only() -> None:
    a, b = SimConfig(), SimConfig()
    b.generation.data_root, b.generation.workers, b.generation.progress = "/elsewhere", 7, False
    assert config_hash(a) == config_hash(b)
    b.lidar.range_noise_sigma = 0.02
    assert config_hash(a) != config_hash(b)


def _tiny(tmp: Path) -> SimConfig:
    cfg = small_test_config(frames=2, width=96, height=72, people=(3.0, 5.0))
    cfg.generation.data_root = str(tmp)
    cfg.generation.splits = {"val": SplitConfig(sequences=2, frames=2, camera_stride=1, seed_base=1_000_000),
                             "test": SplitConfig(sequences=1, frames=3, camera_stride=2, seed_base=2_000_000)}
    return cfg


def test_generate_cache_reuse_and_regeneration(tmp_path: Path) -> None:
    from datasets.robot_format import RobotSequence
    from datasets.sim.generate import (dataset_root, generate_split, is_split_complete, iter_sequence, load_split,
                                       sequence_specs)

    cfg = _tiny(tmp_path)
    root = generate_split(cfg, "val")
    assert root == dataset_root(cfg) / "val" and is_split_complete(cfg, "val")
    assert root.parent.name == config_hash(cfg) and root.parent.parent == tmp_path / "sim"
    done = root / "DONE"
    stamp = done.stat().st_mtime_ns
    bin0 = root / "val_000" / "velodyne" / "000000.bin"
    bin_stamp = bin0.stat().st_mtime_ns
    assert generate_split(cfg, "val") == root  # reused, nothing rewritten
    assert done.stat().st_mtime_ns == stamp and bin0.stat().st_mtime_ns == bin_stamp
    # An interrupted generation (no DONE, one sequence incomplete) regenerates only what is missing.
    done.unlink()
    (root / "val_001" / ".complete").unlink()
    generate_split(cfg, "val")
    assert is_split_complete(cfg, "val") and bin0.stat().st_mtime_ns == bin_stamp
    assert (root / "val_001" / ".complete").is_file()
    seqs = load_split(cfg, "val")
    assert [len(s) for s in seqs] == [2, 2]
    s = seqs[0][1]
    spec = sequence_specs(cfg, "val")[0]
    assert spec.seed == seqs[0].meta["seed"]
    mem = list(iter_sequence(cfg, spec))[1]
    assert np.array_equal(s.points, mem.sample.points)  # disk == memory
    assert np.allclose(s.boxes.boxes, mem.sample.boxes.boxes)
    assert s.cameras[0].image is not None and s.cameras[0].depth_mm is not None
    assert isinstance(seqs[0], RobotSequence)
    # A changed config hashes differently and generates into a new folder.
    cfg2 = _tiny(tmp_path)
    cfg2.lidar.dropout_prob = 0.05
    assert not is_split_complete(cfg2, "val")
    root2 = generate_split(cfg2, "val")
    assert root2 != root and is_split_complete(cfg2, "val") and is_split_complete(cfg, "val")


def test_coco_export_loads_in_pycocotools(tmp_path: Path) -> None:
    from pycocotools.coco import COCO

    from datasets.sim.generate import generate_split

    cfg = _tiny(tmp_path)
    root = generate_split(cfg, "test")
    coco = COCO(str(root / "coco.json"))
    imgs = coco.loadImgs(coco.getImgIds())
    assert len(imgs) == 2 * 5  # frames 0 and 2 of 3, five cameras
    assert coco.loadCats(coco.getCatIds()) == [{"id": 1, "name": "person", "supercategory": "person"}]
    for img in imgs:
        assert (root / img["file_name"]).is_file()
        assert not Path(img["file_name"]).is_absolute()
    anns = coco.loadAnns(coco.getAnnIds())
    assert anns, "no annotations"
    for a in anns:
        x, y, w, h = a["bbox"]
        assert w > 0 and h > 0 and x >= 0 and y >= 0 and x + w <= 96 + 1e-6 and y + h <= 72 + 1e-6
        assert a["iscrowd"] == a["ignore"]


def test_mocap_csv_drives_the_optitrack_annotator(tmp_path: Path) -> None:
    from datasets.optitrack import MOCAP_COLUMNS, OptiTrackConfig, annotate_scan, read_mocap_csv
    from datasets.sim.generate import generate_split, load_split

    cfg = _tiny(tmp_path)
    root = generate_split(cfg, "test")
    seq_dir = root / "test_000"
    header = (seq_dir / "mocap.csv").read_text().splitlines()[0].split(",")
    assert header == MOCAP_COLUMNS
    mocap = read_mocap_csv(seq_dir / "mocap.csv")
    calib = json.loads((seq_dir / "mocap_calib.json").read_text())
    seq = load_split(cfg, "test", load_images=False, load_depth=False)[0]
    ocfg = OptiTrackConfig(T_robot_from_lidar=calib["T_robot_from_lidar"], helmet_offset=calib["helmet_offset"],
                           lidar_height=calib["lidar_height"])
    for i in range(len(seq)):
        s = seq[i]
        robot = mocap.nearest("jackal", s.timestamp, 0.006)
        if robot is None:  # a dropped mocap sample
            continue
        T = robot @ np.asarray(calib["T_robot_from_lidar"])
        assert np.allclose(T[:3, 3], s.T_world_from_lidar[:3, 3], atol=0.005)  # mm-level marker noise
        res = annotate_scan(s.points, s.timestamp, mocap, ocfg)
        assert res is not None
        boxes, _ = res
        names = [b for b in mocap.bodies if b.startswith("helmet")]
        for j, tid in enumerate(s.boxes.track_ids):
            if s.boxes.ignore[j]:
                continue
            k = [n for n in names].index(f"helmet_{tid:03d}") if f"helmet_{tid:03d}" in names else None
            if k is None or k not in boxes.track_ids:
                continue
            auto = boxes.boxes[list(boxes.track_ids).index(k)]
            gt = s.boxes.boxes[j]
            # The helmet gives the instantaneous head top (stature minus the gait bob); the robot body's
            # orientation noise (0.2 deg) moves far helmets by a centimetre or two.
            assert -0.03 < gt[5] - auto[5] < 0.09
            assert np.hypot(*(auto[:2] - gt[:2])) < 0.35


def test_hard_negative_and_sitting() -> None:
    cfg = small_test_config(frames=1, people=(6.0, 8.0))
    fr = next(iter(SequenceSimulator(cfg, seed=3, frames=1, camera_stride=0, hard_negative=True)))
    assert len(fr.sample.boxes) == 0 and len(fr.truth.people) == 0
    cfg.pedestrians.sitting_prob = 1.0
    cfg.furniture.tables_per_100m2 = (6.0, 6.0)
    cfg.furniture.chairs_per_table = (3.0, 3.0)
    cfg.room.corridor_prob = 0.0
    found = 0
    for seed in (1, 2, 3):
        fr = next(iter(SequenceSimulator(cfg, seed=seed, frames=1, camera_stride=0)))
        b = fr.sample.boxes
        sit = b.classes == "Person_sitting"
        found += int(sit.sum())
        assert np.all(b.ignore[sit])
        assert np.all(b.boxes[sit, 5] < 1.6)  # seated height
    assert found >= 1


def test_motion_speeds() -> None:
    cfg = small_test_config(frames=25, people=(8.0, 10.0))
    sim = SequenceSimulator(cfg, seed=4, frames=25, camera_stride=0)
    pos, robot = [], []
    for fr in sim:
        pos.append(np.array([p.position for p in fr.truth.people]))
        robot.append(fr.sample.T_world_from_lidar[:2, 3].copy())
    pos, robot = np.stack(pos), np.stack(robot)
    v_ped = np.linalg.norm(np.diff(pos, axis=0), axis=2) * 10.0
    v_rob = np.linalg.norm(np.diff(robot, axis=0), axis=1) * 10.0
    assert v_ped.max() <= 1.8 + 1e-6 and v_rob.max() <= 1.5 + 1e-6
    assert v_ped.max() > 0.4  # people do walk
    assert np.allclose(sim.T_world_from_lidar()[2, 3], 0.5)


def test_in_memory_iterator_and_render(tmp_path: Path) -> None:
    from datasets.sim.generate import iter_samples
    from datasets.sim.render import plot_sample

    cfg = _tiny(tmp_path)
    samples = list(iter_samples(cfg, "test"))
    assert len(samples) == 3 and not any(tmp_path.iterdir())  # nothing written
    out = plot_sample(samples[0], tmp_path / "frame.png")
    assert out.is_file() and out.stat().st_size > 10_000


def test_optitrack_check_scores_the_auto_boxes_against_ground_truth(tmp_path: Path) -> None:
    """The end-to-end check (datasets.sim.optitrack_check) on a tiny split: one IoU per labelled person."""
    from datasets.sim.optitrack_check import check_split

    cfg = _tiny(tmp_path)
    assert cfg.labels.box_style == "tight"  # the OptiTrack labeller fits one frame's points: the tight convention
    res = check_split(cfg, "test", progress=False)
    s = res.summary(min_points=30)
    assert len(res.ious) == len(res.num_points) > 0 and res.rejected_scans == 0
    assert s["people"] == sum(s["histogram"].values()) > 0
    assert s["mean_iou"] > 0.5 and s["fraction_iou_ge"] >= 0.75


def _sizes_by_track(cfg: SimConfig, seed: int, frames: int) -> dict:
    out: dict = {}
    for fr in SequenceSimulator(cfg, seed=seed, frames=frames, camera_stride=0):
        b = fr.sample.boxes
        for tid, box, ign in zip(b.track_ids, b.boxes, b.ignore):
            if not ign:
                out.setdefault(int(tid), []).append(box[3:5].copy())
    return {k: np.array(v) for k, v in out.items()}


def test_envelope_boxes_keep_one_size_along_a_track_and_contain_the_tight_ones() -> None:
    """``labels.box_style``: envelope l / w constant per standing or walking person and never smaller than that
    frame's tight extents; tight (the default) l follows the stride."""
    tight_cfg = small_test_config(people=(6.0, 8.0))
    assert tight_cfg.labels.box_style == "tight"
    tight = _sizes_by_track(tight_cfg, seed=4, frames=8)
    cfg = small_test_config(people=(6.0, 8.0))
    cfg.labels.box_style = "envelope"
    env = _sizes_by_track(cfg, seed=4, frames=8)
    assert env.keys() == tight.keys() and len(env) >= 3
    long_tracks = [k for k, v in env.items() if len(v) >= 4]
    assert long_tracks
    for k in long_tracks:
        # constant up to the few mm by which a pose between the 16 sampled phases can pass the envelope (that
        # frame's own pose then widens the box, so the mesh always stays inside)
        assert np.ptp(env[k], axis=0).max() < 0.01, f"track {k} changed size: {env[k]}"
        assert (env[k] >= tight[k] - 1e-12).all()
    assert max(np.ptp(tight[k][:, 0]) for k in long_tracks) > 0.05  # a walker's tight length moves with the gait
    with pytest.raises(ValueError, match="sim.labels.box_style"):
        replace(cfg.labels, box_style="loose")
