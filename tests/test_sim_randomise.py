"""Domain randomisation of the simulated LiDAR (datasets.sim.randomise) and the KITTI-AGV geometry."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from datasets.sim.config import LidarConfig, SimConfig, small_test_config
from datasets.sim.lidar import beam_directions
from datasets.sim.randomise import draw_sensor, fov_mask, kitti_draw, mixed_pixel_ranges, nominal_draw
from datasets.sim.simulator import SequenceSimulator
from runtime.boxes import points_in_boxes


def _cfg(**randomisation: object) -> SimConfig:
    cfg = small_test_config()
    return replace(cfg, randomisation=replace(cfg.randomisation, outdoor_prob=0.0, **randomisation))


def _first(cfg: SimConfig, seed: int, **kw: object):
    return next(iter(SequenceSimulator(cfg, seed=seed, frames=1, camera_stride=0, hard_negative=False, **kw)))


def test_draws_are_seeded_and_follow_the_model_weights() -> None:
    cfg = SimConfig()
    a = [draw_sensor(cfg, np.random.default_rng(s)).describe() for s in range(400)]
    b = [draw_sensor(cfg, np.random.default_rng(s)).describe() for s in range(400)]
    assert a == b
    models = [d["model"] for d in a if not d["kitti_geometry"]]
    weights = {k: m.weight for k, m in cfg.randomisation.models.items()}
    total = sum(weights.values())
    for name, w in weights.items():
        assert abs(models.count(name) / len(models) - w / total) < 0.08, name
    kitti = [d for d in a if d["kitti_geometry"]]
    assert abs(len(kitti) / len(a) - cfg.randomisation.kitti_prob) < 0.06
    assert all(d["model"] == "hdl64" and d["height"] == 1.73 for d in kitti)
    heights = np.array([d["height"] for d in a if not d["kitti_geometry"]])
    lo, hi = cfg.randomisation.height_range
    assert heights.min() >= lo and heights.max() <= hi and np.mean(heights != cfg.lidar.height) > 0.3
    assert nominal_draw(cfg).lidar == cfg.lidar and nominal_draw(cfg).dz == 0.0


def test_an_unrandomised_sequence_is_the_nominal_rig() -> None:
    cfg = _cfg()
    off = replace(cfg, randomisation=replace(cfg.randomisation, enabled=False))
    a = _first(cfg, 3).sample
    b = _first(off, 3, randomise=True).sample
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.boxes.boxes, b.boxes.boxes)
    assert a.meta["sensor"]["model"] == "os1_64" and a.meta["sensor"]["dz"] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 4])
def test_any_mounting_height_lands_the_floor_at_the_reference_height(seed: int) -> None:
    """Points and labels are written in the robot's reference frame whatever the simulated height: the floor at
    -lidar.height, the labelled people's points inside their boxes."""
    cfg = _cfg(height_prob=1.0, tilt_deg=0.0, kitti_prob=0.0, mixed_pixel_prob=(0.0, 0.0))
    fr = _first(cfg, seed, randomise=True)
    s = fr.sample
    assert s.meta["sensor"]["height"] != cfg.lidar.height
    far = np.hypot(s.points[:, 0], s.points[:, 1]) > 1.0
    floor_z = np.percentile(s.points[far, 2], 2)
    assert abs(floor_z + cfg.lidar.height) < 0.05, floor_z
    inside = points_in_boxes(s.points[:, :3], s.boxes.boxes)  # (N, M)
    for k in range(len(s.boxes)):
        assert inside[:, k].sum() >= 0.8 * s.boxes.num_points[k], "a label moved away from its points"


def test_kitti_geometry_crops_to_the_front_view_and_labels_only_inside() -> None:
    cfg = _cfg()
    dr = cfg.randomisation
    for seed in range(4):
        fr = _first(cfg, seed, kitti_geometry=True)
        s, d = fr.sample, fr.sample.meta["sensor"]
        assert d["kitti_geometry"] and d["model"] == "hdl64" and d["height"] == dr.kitti_height
        sensor_xyz = s.points[:, :3] - np.array([0, 0, d["dz"]], np.float32)
        az = np.radians(d["crop_azimuth_deg"])
        assert fov_mask(sensor_xyz, az, np.radians(dr.kitti_hfov_deg) + 1e-3,
                        tuple(np.radians(dr.kitti_vfov_deg) + [-1e-3, 1e-3])).all()
        centre_az = np.arctan2(s.boxes.boxes[:, 1], s.boxes.boxes[:, 0])
        assert np.all(np.abs(np.angle(np.exp(1j * (centre_az - az)))) <= np.radians(dr.kitti_hfov_deg) / 2 + 1e-6)
        assert len(s.points) < 0.5 * 64 * 2048
        floor = s.points[np.hypot(s.points[:, 0], s.points[:, 1]) > 4.5, 2]
        if len(floor):
            assert np.percentile(floor, 2) > -cfg.lidar.height - 0.1  # the ground where the robot sees it
    first = [_first(cfg, seed, kitti_geometry=True).sample.meta["sensor"]["crop_azimuth_deg"] for seed in range(8)]
    assert len(set(first)) > 1 and set(first) <= {0.0, 72.0, 144.0, 216.0, 288.0}


def test_dead_beams_return_nothing_and_models_change_the_pattern() -> None:
    cfg = _cfg(beam_dropout_prob=(0.3, 0.3), kitti_prob=0.0)
    for seed in range(12):
        fr = _first(cfg, seed, randomise=True)
        d = fr.sample.meta["sensor"]
        if d["dead_beams"]:
            break
    else:
        pytest.fail("no sequence drew a dead beam at 30 %")
    sim = SequenceSimulator(cfg, seed=seed, frames=1, camera_stride=0, hard_negative=False, randomise=True)
    dead = np.flatnonzero(sim.sensor.dead_beams)
    beams_hit = np.unique(next(iter(sim)).truth.lidar.ray_index // sim.sensor.lidar.columns)
    assert not set(dead.tolist()) & set(beams_hit.tolist())
    assert len(sim.dirs_lidar) == sim.sensor.lidar.beams * sim.sensor.lidar.columns


def test_explicit_beam_elevations() -> None:
    lidar = LidarConfig(beams=3, columns=4, elevations_deg=(-10.0, 2.0, -1.0))
    d = beam_directions(lidar).reshape(3, 4, 3)
    np.testing.assert_allclose(np.degrees(np.arcsin(d[:, 0, 2])), [2.0, -1.0, -10.0], atol=1e-9)
    with pytest.raises(ValueError, match="elevations_deg"):
        beam_directions(LidarConfig(beams=4, elevations_deg=(1.0, 2.0)))
    hdl = SimConfig().randomisation.models["hdl64"]
    assert len(hdl.elevations_deg) == hdl.beams == 64 and max(hdl.elevations_deg) == 2.0


def test_mixed_pixels_fall_between_the_two_surfaces() -> None:
    rng = np.random.default_rng(0)
    img = np.full((2, 8), 10.0)
    img[:, 2:5] = 2.0  # a person 2 m away in front of a wall at 10 m
    img[1, 7] = np.inf
    out = mixed_pixel_ranges(img.ravel(), 2, 8, jump=0.3, prob=1.0, rng=rng).reshape(2, 8)
    edges = np.zeros_like(img, bool)
    edges[:, [2, 4]] = True
    assert np.all((out[edges] > 2.0) & (out[edges] < 10.0))
    np.testing.assert_array_equal(out[~edges], img[~edges])
    np.testing.assert_array_equal(mixed_pixel_ranges(img.ravel(), 2, 8, 0.3, 0.0, rng), img.ravel())


def test_kitti_draw_alone_randomises_nothing_else() -> None:
    cfg = SimConfig()
    d = kitti_draw(cfg, np.random.default_rng(1))
    assert d.kitti and d.pitch == d.roll == 0.0 and d.mixed_pixel_prob == 0.0 and d.intensity_gain == 1.0
    assert d.dead_beams is None and d.lidar.dropout_prob == cfg.lidar.dropout_prob
    assert abs(d.dz - (1.73 - cfg.lidar.height)) < 1e-12


def test_a_fraction_of_the_randomised_split_is_randomised() -> None:
    from datasets.sim.generate import sequence_specs

    cfg = SimConfig()
    specs = sequence_specs(cfg, "train")
    n = len(specs)
    assert sum(s.randomise for s in specs) == round(n * cfg.randomisation.fraction)
    assert not any(s.randomise for s in sequence_specs(cfg, "val"))
    assert all(s.kitti_geometry for s in sequence_specs(cfg, "test_kitti"))
    full = replace(cfg, randomisation=replace(cfg.randomisation, fraction=1.0))
    assert all(s.randomise for s in sequence_specs(full, "train"))


def test_kitti_full_sweeps_keep_the_whole_moved_down_cloud() -> None:
    """randomisation.kitti_full_prob: a KITTI-AGV sequence kept as the full sweep has returns all round, the floor
    at the reference height, an empty ring round the sensor (the HDL-64 at 1.73 m first hits the floor ~3.7 m
    away) and every pedestrian labelled; at the default 0 every draw is what it was before the option."""
    full = _cfg(kitti_prob=1.0, kitti_full_prob=1.0)
    for seed in (0, 3):
        fr = _first(full, seed, randomise=True)
        s, d = fr.sample, fr.sample.meta["sensor"]
        assert d["kitti_geometry"] and d["kitti_view"] == "full" and d["height"] == 1.73
        az = np.degrees(np.arctan2(s.points[:, 1], s.points[:, 0]))
        assert len(np.unique(np.floor(az / 10) % 36)) == 36  # every 10-deg sector has returns
        floor = s.points[:, 2] < -full.lidar.height + 0.1
        assert floor.sum() > 1000 and np.hypot(s.points[floor, 0], s.points[floor, 1]).min() > 3.0
    cropped = _first(_cfg(kitti_prob=1.0), 0, randomise=True).sample
    assert cropped.meta["sensor"]["kitti_view"] == "fov"
    assert len(cropped.points) < len(_first(full, 0, randomise=True).sample.points)
    base = SimConfig()
    off = replace(base, randomisation=replace(base.randomisation, kitti_full_prob=0.0))
    for seed in range(50):
        a, b = draw_sensor(base, np.random.default_rng(seed)), draw_sensor(off, np.random.default_rng(seed))
        assert a.describe() == b.describe()
