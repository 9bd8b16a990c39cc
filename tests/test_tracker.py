"""AB3DMOT tracker (runtime.tracker, runtime.kalman): equality with an independent reference implementation on
real KITTI sequences, unit behaviour (birth, death, dt, orientation, timestamps, classes), the pair geometry
against runtime.iou, the matchers and the configuration plumbing."""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from configs.schema import TRACKER_KALMAN_PRESETS, TrackerConfig
from reference_ab3dmot import RefAB3DMOT, synthetic_crowd
from runtime.iou import giou_3d, iou_3d, iou_bev
from runtime.kalman import NOISE_PRESETS, STATE_2D, STATE_3D, BatchedKalman, KalmanNoise, noise_matrices, wrap_angle
from runtime.tracker import (
    ANY_CLASS,
    TRACK_DTYPE,
    Tracker,
    TrackerParams,
    match,
    params_from_config,
    similarity,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TRACKING = DATA / "kitti_tracking_dev"
SEQUENCES = ("0001", "0010", "0015")
PED = (0.8, 0.6, 1.7)  # l, w, h of a pedestrian box (m)

PRESETS = {
    "thesis": TrackerParams.thesis(),
    "ab3dmot": TrackerParams.ab3dmot_pedestrian(),
    "thesis_2d": TrackerParams.thesis(mode="2d", metric="iou_2d"),
    "ab3dmot_2d": TrackerParams.ab3dmot_pedestrian(mode="2d", metric="giou_2d"),
}


def ped_box(x: float, y: float, yaw: float = 0.0, z: float = -0.8, size: tuple = PED) -> np.ndarray:
    return np.array([x, y, z, size[0], size[1], size[2], yaw])


def run(tracker: Tracker, frames: list[list[np.ndarray]], dt: float = 0.1, t0: float = 0.0) -> list[np.ndarray]:
    """Step through ``frames`` (lists of boxes, score 0.9 each) at ``dt``; returns the outputs."""
    outs = []
    for k, boxes in enumerate(frames):
        b = np.array(boxes, dtype=np.float64).reshape(-1, 7)
        outs.append(tracker.step(b, np.full(len(b), 0.9), t0 + k * dt))
    return outs


# -------------------------------------------------------------------------------------- KITTI vs reference
def _kitti_frames(seq: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame ``(boxes (N, 7) LiDAR frame, scores (N,))`` of the PointRCNN pedestrian detections."""
    if not TRACKING.exists():
        pytest.skip(f"shared data not available: {TRACKING}")
    from datasets.kitti import KittiTrackingSequence, read_detections

    sequence = KittiTrackingSequence(TRACKING, seq)
    dets = read_detections(TRACKING / "detections" / "pointrcnn_Pedestrian" / f"{seq}.txt", sequence.calib)
    n = max(len(sequence.frames), max(dets) + 1)
    empty = (np.zeros((0, 7)), np.zeros(0))
    return [(dets[f].boxes3d.boxes, dets[f].scores) if f in dets else empty for f in range(n)]


_FRAMES: dict[str, list] = {}


def kitti_frames(seq: str) -> list[tuple[np.ndarray, np.ndarray]]:
    if seq not in _FRAMES:
        _FRAMES[seq] = _kitti_frames(seq)
    return _FRAMES[seq]


def compare_with_reference(params: TrackerParams, frames: list, times: list[float]) -> dict[str, float]:
    """Run both trackers; assert identical ids / counters per frame and equal boxes, velocities, scores."""
    ours, ref = Tracker(params), RefAB3DMOT(params.to_dict())
    n_out, ids, max_box, max_vel = 0, set(), 0.0, 0.0
    for k, ((boxes, scores), t) in enumerate(zip(frames, times)):
        out = ours.step(boxes, scores, t)
        exp = ref.update(boxes, scores, t)
        assert out["id"].tolist() == [r["id"] for r in exp], f"frame {k}: ids differ"
        if not exp:
            continue
        for key in ("hits", "age", "time_since_update"):
            assert out[key].tolist() == [r[key] for r in exp], f"frame {k}: {key} differs"
        np.testing.assert_allclose(out["confidence"], [r["confidence"] for r in exp], rtol=0, atol=0)
        d = out["box"] - np.array([r["box"] for r in exp])
        d[:, 6] = wrap_angle(d[:, 6])
        dv = out["velocity"] - np.array([r["velocity"] for r in exp])
        max_box, max_vel = max(max_box, float(np.abs(d).max())), max(max_vel, float(np.abs(dv).max()))
        assert max_box < 1e-6 and max_vel < 1e-6, f"frame {k}: box {max_box:.2e} velocity {max_vel:.2e}"
        n_out += len(exp)
        ids.update(out["id"].tolist())
    return {"outputs": n_out, "ids": len(ids), "max_box": max_box, "max_vel": max_vel}


@pytest.mark.shared_data
@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("seq", SEQUENCES)
def test_kitti_same_tracks_as_reference(seq: str, preset: str) -> None:
    frames = kitti_frames(seq)
    stats = compare_with_reference(PRESETS[preset], frames, [0.1 * k for k in range(len(frames))])
    # Not vacuous: every sequence has tracked pedestrians, and several identities.
    assert stats["outputs"] >= 7 and stats["ids"] >= 4, stats


@pytest.mark.shared_data
@pytest.mark.parametrize("preset", ["thesis", "ab3dmot_2d"])
def test_kitti_same_tracks_as_reference_with_dropped_sweeps(preset: str) -> None:
    """Every 5th sweep of 0015 lost (the tracker sees dt = 0.2 s there) and a duplicated timestamp. The reference
    ages tracks by sweeps only; with irregular sweeps the tracker's time rule (``max_age_s``) deletes a track
    earlier than that (tests/test_tracker_options.py), so it is set out of reach here."""
    frames = kitti_frames("0015")
    keep = [k for k in range(len(frames)) if k % 5 != 3]
    times = [0.1 * k for k in keep]
    times[10] = times[9]  # two sweeps with the same stamp: dt = 0
    stats = compare_with_reference(PRESETS[preset].replace(max_age_s=1e9), [frames[k] for k in keep], times)
    assert stats["outputs"] > 100, stats


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_crowd_same_tracks_as_reference(preset: str) -> None:
    """A dense synthetic crowd (25 people in 10 m x 10 m, noise, misses, clutter, heading flips): many competing
    pairs, so the matchers' tie and conflict handling and the pair pruning are exercised at scale."""
    frames = synthetic_crowd(25, 40, seed=7, extent=5.0)
    stats = compare_with_reference(PRESETS[preset], frames, [0.1 * k for k in range(len(frames))])
    assert stats["ids"] >= 25 and stats["outputs"] > 500, stats


# ------------------------------------------------------------------------------------------------ behaviour
def test_constant_velocity_one_id_and_velocity_converges() -> None:
    v = np.array([1.2, -0.5])  # m/s
    frames = [[ped_box(5 + v[0] * 0.1 * k, 2 + v[1] * 0.1 * k, yaw=np.arctan2(v[1], v[0]))] for k in range(40)]
    outs = run(Tracker(TrackerParams.thesis()), frames)
    assert {int(i) for o in outs for i in o["id"]} == {0}
    assert all(len(o) == 1 for o in outs)
    final = outs[-1][0]
    np.testing.assert_allclose(final["velocity"], [v[0], v[1], 0.0], atol=1e-3)
    np.testing.assert_allclose(final["box"], frames[-1][0], atol=1e-3)
    # The estimate converges: the velocity error shrinks over time.
    err = [np.linalg.norm(o[0]["velocity"][:2] - v) for o in outs[1:]]
    assert err[-1] < err[5] < err[1]


@pytest.mark.parametrize("mode", ["3d", "2d"])
def test_dropped_sweep_keeps_the_id(mode: str) -> None:
    """2 m/s, 0.6 m boxes. One lost sweep (dt = 0.2 s): same id, and the prediction lands on the detection (the
    velocity estimate does not move). Two lost sweeps (dt = 0.3 s): same id, while a predictor that ignored the
    gap would be 0.4 m off (IoU 0.2 < 0.25) and lose the track."""
    params = TrackerParams.thesis(mode=mode, metric=f"iou_{mode}")
    size, v = (0.6, 0.6, 1.7), 2.0

    def ids_and_velocity(times: list[float], stamps: list[float]) -> tuple[set, list[float]]:
        tracker, ids, vel = Tracker(params), set(), []
        for t, stamp in zip(times, stamps):
            out = tracker.step(ped_box(v * t, 0.0, size=size)[None], np.array([0.8]), stamp)
            ids.update(out["id"].tolist())
            vel.append(float(out[0]["velocity"][0]) if len(out) == 1 else np.nan)
        return ids, vel

    times = [0.1 * k for k in range(30) if k != 15]
    ids, vel = ids_and_velocity(times, times)
    assert ids == {0}
    assert abs(vel[15] - vel[14]) < 1e-3 and vel[-1] == pytest.approx(v, abs=1e-3)
    times = [0.1 * k for k in range(30) if k not in (15, 16)]
    assert ids_and_velocity(times, times)[0] == {0}
    assert len(ids_and_velocity(times, [0.1 * k for k in range(len(times))])[0]) > 1


def test_birth_needs_n_init_hits_after_the_warm_up() -> None:
    params = TrackerParams.thesis()  # n_init 3
    frames = [[] for _ in range(5)] + [[ped_box(5 + 0.05 * k, 0)] for k in range(5)]
    outs = run(Tracker(params), frames)
    assert [len(o) for o in outs] == [0, 0, 0, 0, 0, 0, 0, 1, 1, 1]
    assert outs[7][0]["hits"] == 3 and outs[7][0]["age"] == 2 and outs[7][0]["id"] == 0
    # AB3DMOT's warm-up: during the first n_init steps every track is reported, tentative or not.
    outs = run(Tracker(params), [[ped_box(5 + 0.05 * k, 0)] for k in range(4)])
    assert [len(o) for o in outs] == [1, 1, 1, 1] and [int(o[0]["hits"]) for o in outs] == [1, 2, 3, 4]
    # A tentative track after the warm-up is not reported; one hit with min_hits 1 is.
    outs = run(Tracker(TrackerParams.ab3dmot_pedestrian()), frames)
    assert [len(o) for o in outs] == [0] * 5 + [1] * 5


def test_death_after_n_term_misses_and_coasting_output() -> None:
    params = TrackerParams.thesis(n_term=3)
    seen = [[ped_box(5 + 0.1 * k, 0)] for k in range(6)]
    tracker = Tracker(params)
    run(tracker, seen)
    outs = [tracker.step(np.zeros((0, 7)), np.zeros(0), 0.1 * (6 + k)) for k in range(4)]
    # Misses 1 and 2: still reported, with the predicted box; miss 3: deleted.
    assert [len(o) for o in outs] == [1, 1, 0, 0]
    assert [int(o[0]["time_since_update"]) for o in outs[:2]] == [1, 2]
    assert outs[1][0]["box"][0] == pytest.approx(5 + 0.1 * 7, abs=0.02)  # coasting at ~1 m/s
    assert tracker.num_tracks == 0
    # Re-detected after n_term - 1 misses: same id; after n_term misses: a new one.
    for gap, same in ((2, True), (3, False)):
        tracker = Tracker(params)
        frames = seen + [[]] * gap + [[ped_box(5 + 0.1 * (6 + gap), 0)]] * 4
        ids = {int(i) for o in run(tracker, frames) for i in o["id"]}
        assert (ids == {0}) is same, (gap, ids)


@pytest.mark.parametrize("flip", ["detection", "track"])
def test_orientation_flip(flip: str) -> None:
    params = TrackerParams.thesis(orientation_flip=flip)
    heading = 0.3
    frames = []
    for k in range(20):
        yaw = heading + (np.pi if k in (8, 9, 14) else 0.0)  # the detector turns the box around
        frames.append([ped_box(5 + 0.1 * k, 0.03 * k, yaw=wrap_angle(yaw))])
    outs = run(Tracker(params), frames)
    assert {int(i) for o in outs for i in o["id"]} == {0}
    yaws = np.array([o[0]["box"][6] for o in outs])
    # The yaw is never averaged between the two headings: it stays on the heading axis.
    axis_err = np.abs(wrap_angle(2 * (yaws - heading))) / 2
    assert axis_err.max() < 1e-9
    if flip == "detection":
        np.testing.assert_allclose(wrap_angle(yaws - heading), 0.0, atol=1e-9)  # the track keeps its heading
    else:  # AB3DMOT turns the track to the detection's heading
        np.testing.assert_allclose(wrap_angle(yaws - [f[0][6] for f in frames]), 0.0, atol=1e-9)
    # Positions and velocities do not depend on the choice.
    other = run(Tracker(params.replace(orientation_flip="track" if flip == "detection" else "detection")), frames)
    for a, b in zip(outs, other):
        np.testing.assert_allclose(a["box"][:, :6], b["box"][:, :6], atol=1e-12)
        np.testing.assert_allclose(a["velocity"], b["velocity"], atol=1e-12)


def test_yaw_wraps_across_pi() -> None:
    frames = [[ped_box(5 + 0.1 * k, 0, yaw=np.pi - 0.01 if k % 2 else -np.pi + 0.01)] for k in range(10)]
    out = run(Tracker(TrackerParams.thesis()), frames)[-1]
    assert len(out) == 1 and abs(wrap_angle(out[0]["box"][6] - np.pi)) < 0.011


def test_timestamp_backwards_is_ignored_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    tracker = Tracker(TrackerParams.thesis())
    before = run(tracker, [[ped_box(5 + 0.1 * k, 0)] for k in range(5)])[-1]
    state = (tracker.num_tracks, tracker.frame_count, tracker.last_timestamp)
    with caplog.at_level(logging.WARNING, logger="runtime.tracker"):
        again = tracker.step(ped_box(9, 9)[None], np.array([0.9]), 0.25)
    assert "before the previous one" in caplog.text
    assert (tracker.num_tracks, tracker.frame_count, tracker.last_timestamp) == state
    assert again.dtype == before.dtype and again.tobytes() == before.tobytes()  # the previous output again
    after = tracker.step(ped_box(5.5, 0)[None], np.array([0.9]), 0.5)
    assert after["id"].tolist() == [0] and after[0]["hits"] == 6


def test_equal_timestamps_predict_nothing() -> None:
    tracker = Tracker(TrackerParams.thesis())
    run(tracker, [[ped_box(5 + 0.1 * k, 0)] for k in range(5)])
    x_before = tracker._classes[ANY_CLASS].kf.x.copy()
    out = tracker.step(np.zeros((0, 7)), np.zeros(0), 0.4)  # same stamp as the last sweep, no detection
    np.testing.assert_array_equal(tracker._classes[ANY_CLASS].kf.x, x_before)
    assert out[0]["time_since_update"] == 1
    out = tracker.step(ped_box(5.4, 0)[None], np.array([0.9]), 0.4)
    assert out["id"].tolist() == [0] and out[0]["time_since_update"] == 0


def test_empty_detections_and_inputs() -> None:
    tracker = Tracker(TrackerParams.thesis())
    out = tracker.step(np.zeros((0, 7)), np.zeros(0), 0.0)
    assert out.dtype == TRACK_DTYPE and len(out) == 0
    out = tracker.step([], [], 0.1)
    assert len(out) == 0 and tracker.num_tracks == 0
    tracker.step(ped_box(1, 1)[None], [0.5], 0.2)
    assert tracker.num_tracks == 1
    with pytest.raises(ValueError, match="scores"):
        tracker.step(ped_box(1, 1)[None], [0.5, 0.6], 0.3)
    with pytest.raises(ValueError, match="timestamp"):
        tracker.step(ped_box(1, 1)[None], [0.5], float("nan"))


def test_non_finite_detections_are_dropped(caplog: pytest.LogCaptureFixture) -> None:
    tracker = Tracker(TrackerParams.ab3dmot_pedestrian())
    boxes = np.stack([ped_box(1, 1), ped_box(np.nan, 1), ped_box(4, 1)])
    with caplog.at_level(logging.WARNING, logger="runtime.tracker"):
        out = tracker.step(boxes, [0.5, 0.5, np.inf], 0.0)
    assert "non-finite" in caplog.text and out["id"].tolist() == [0]


def test_output_fields_units_and_confidence() -> None:
    tracker = Tracker(TrackerParams.ab3dmot_pedestrian())
    for k, score in enumerate([0.3, 0.7, 0.5]):
        out = tracker.step(ped_box(2 + 0.2 * k, 1)[None], [score], 0.1 * k)
    rec = out[0]
    assert rec["confidence"] == 0.5  # the last matched detection's score
    assert (rec["hits"], rec["age"], rec["time_since_update"]) == (3, 2, 0)
    assert rec["velocity"][0] > 0.5  # m/s (0.2 m per 0.1 s)
    coasting = tracker.step(np.zeros((0, 7)), [], 0.3)[0]
    assert coasting["confidence"] == 0.5 and coasting["time_since_update"] == 1


def test_2d_mode_keeps_z_and_h_as_running_means() -> None:
    params = TrackerParams.thesis(mode="2d", metric="iou_2d")
    zs, hs = [-0.8, -0.7, -0.9, -0.8], [1.7, 1.8, 1.6, 1.75]
    frames = [[ped_box(5 + 0.1 * k, 0, z=z, size=(0.8, 0.6, h))] for k, (z, h) in enumerate(zip(zs, hs))]
    out = run(Tracker(params), frames)[-1][0]
    assert out["box"][2] == pytest.approx(np.mean(zs)) and out["box"][5] == pytest.approx(np.mean(hs))
    assert out["velocity"][2] == 0.0


def test_per_class_parameters_and_unique_ids(caplog: pytest.LogCaptureFixture) -> None:
    params = {"Pedestrian": TrackerParams.thesis(), "Cyclist": TrackerParams.ab3dmot_pedestrian()}
    tracker = Tracker(params)
    outs = []
    with caplog.at_level(logging.WARNING, logger="runtime.tracker"):
        for k in range(8):
            boxes = np.stack([ped_box(5 + 0.1 * k, 0), ped_box(5 + 0.1 * k, 0.0), ped_box(20, 5)])
            outs.append(tracker.step(boxes, [0.9, 0.8, 0.7], 0.1 * k + 10, classes=["Pedestrian", "Cyclist", "Car"]))
    assert "'Car'" in caplog.text and caplog.text.count("no parameters") == 1  # warned once
    last = outs[-1]
    assert sorted(last["class_name"].tolist()) == ["Cyclist", "Pedestrian"]
    assert len(set(last["id"].tolist())) == 2  # the two classes are tracked apart: overlapping boxes, two ids
    # After the warm-up, a new Cyclist is reported at once (min_hits 1), a new Pedestrian only after 3 hits (the
    # two old tracks coast on, reported).
    out = tracker.step(np.stack([ped_box(30, 0), ped_box(40, 0)]), [0.9, 0.9], 11.0, classes=["Pedestrian", "Cyclist"])
    assert sorted(out[np.isin(out["id"], last["id"])]["time_since_update"].tolist()) == [1, 1]
    assert out[~np.isin(out["id"], last["id"])]["class_name"].tolist() == ["Cyclist"]
    assert tracker.num_tracks == 4
    # ANY_CLASS covers classes not listed.
    tracker = Tracker({ANY_CLASS: TrackerParams.ab3dmot_pedestrian()})
    out = tracker.step(ped_box(1, 1)[None], [0.9], 0.0, classes=["Van"])
    assert out["class_name"].tolist() == ["Van"]


# -------------------------------------------------------------------------------------------- configuration
def test_presets_and_dict_round_trip() -> None:
    for p in (TrackerParams.thesis(), TrackerParams.ab3dmot_pedestrian(), TrackerParams.thesis(n_term=7)):
        assert TrackerParams.from_dict(p.to_dict()) == p
    ab = TrackerParams.ab3dmot_pedestrian()
    assert (ab.matcher, ab.metric, ab.iou_threshold, ab.n_init, ab.n_term, ab.kalman) == \
        ("greedy", "giou_3d", -0.4, 1, 4, "ab3dmot")
    with pytest.raises(ValueError, match="unknown key"):
        TrackerParams.from_dict({**ab.to_dict(), "n_initt": 3})
    with pytest.raises(ValueError, match="missing key"):
        TrackerParams.from_dict({k: v for k, v in ab.to_dict().items() if k != "mode"})
    with pytest.raises(ValueError, match="metric"):
        TrackerParams.thesis(mode="2d")  # iou_3d with a 2D mode
    with pytest.raises(ValueError, match="iou_threshold"):
        TrackerParams.thesis(metric="dist_3d", iou_threshold=-1.0)
    with pytest.raises(ValueError, match="kalman"):
        TrackerParams.thesis(kalman="nope")


def test_schema_defaults_are_the_thesis_preset() -> None:
    cfg = dataclasses.asdict(TrackerConfig())
    assert cfg.pop("per_class") == {}
    assert TrackerParams.from_dict(cfg) == TrackerParams.thesis()
    assert {f.name for f in dataclasses.fields(TrackerParams)} == set(cfg)
    assert set(TRACKER_KALMAN_PRESETS) == set(NOISE_PRESETS)


def test_params_from_config_with_per_class_overrides() -> None:
    cfg = TrackerConfig(per_class={"Pedestrian": {"n_term": 5}, "Cyclist": {"matcher": "greedy"}})
    per = params_from_config(dataclasses.asdict(cfg))
    assert per[ANY_CLASS] == TrackerParams.thesis()
    assert per["Pedestrian"] == TrackerParams.thesis(n_term=5)
    assert per["Cyclist"] == TrackerParams.thesis(matcher="greedy")
    tracker = Tracker.from_config(dataclasses.asdict(cfg))
    assert tracker.params["Pedestrian"].n_term == 5
    with pytest.raises(ValueError, match="per_class"):
        TrackerParams.from_dict(dataclasses.asdict(cfg))
    with pytest.raises(ValueError, match=r"runtime\.tracker\.per_class\.Pedestrian\.n_term"):
        TrackerConfig(per_class={"Pedestrian": {"n_term": 0}})


def test_composed_config_builds_the_tracker() -> None:
    configs = pytest.importorskip("configs")
    conf = configs.to_dataclass(configs.compose_config(["runtime/tracker=thesis",
                                                        "+runtime.tracker.per_class={Pedestrian:{n_term:5}}"]))
    tracker = Tracker.from_config(dataclasses.asdict(conf.runtime.tracker))
    assert tracker.params["Pedestrian"] == TrackerParams.thesis(n_term=5)


# ------------------------------------------------------------------------------------------- Kalman filter
def test_noise_presets_in_filter_units() -> None:
    p0, q, r = noise_matrices("ab3dmot", "3d", 0.1)
    np.testing.assert_allclose(np.diag(p0), [10.0] * 7 + [10000.0 / 0.01] * 3)  # (m/frame)^2 -> (m/s)^2
    np.testing.assert_allclose(np.diag(q), [1.0] * 7 + [1.0] * 3)
    np.testing.assert_allclose(r, np.eye(7))
    p0, q, r = noise_matrices("ab3dmot_r10", "2d", 0.1)
    assert p0.shape == (len(STATE_2D),) * 2 and r.shape == (5, 5) and r[0, 0] == 10.0
    assert len(STATE_3D) == 10
    with pytest.raises(ValueError, match="shape"):
        KalmanNoise(np.eye(3), np.eye(10), np.eye(7))
    with pytest.raises(ValueError, match="unknown"):
        noise_matrices("nope", "3d", 0.1)


def test_batched_kalman_matches_per_track_equations() -> None:
    """Random measurements and a non-diagonal custom noise: the batch equals one filter per track."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(10, 10))
    noise = KalmanNoise(np.eye(10) * 5 + 0.1 * (a + a.T) / 2, np.eye(10) * 0.5, np.eye(7) * 0.7)
    kf = BatchedKalman("3d", noise, 0.1)
    z0 = rng.normal(size=(4, 7))
    kf.initiate(z0)
    p0, q, r = noise_matrices(noise, "3d", 0.1)
    H = np.eye(7, 10)
    xs = [np.concatenate([z, np.zeros(3)]) for z in z0]
    xs = [np.where(np.arange(10) == 3, wrap_angle(x), x) for x in xs]
    Ps = [p0.copy() for _ in range(4)]
    for step in range(6):
        dt = [0.1, 0.2, 0.05, 0.1, 0.0, 0.1][step]
        kf.predict(dt)
        F = np.eye(10)
        F[[0, 1, 2], [7, 8, 9]] = dt
        xs = [F @ x for x in xs]
        Ps = [F @ P @ F.T + q * dt / 0.1 for P in Ps]
        idx = np.array([0, 2, 3]) if step % 2 else np.array([1, 2])
        z = np.array([xs[i][:7] for i in idx]) + 0.1 * rng.normal(size=(len(idx), 7))
        kf.update(idx, z)
        for k, i in enumerate(idx):
            S = H @ Ps[i] @ H.T + r
            K = Ps[i] @ H.T @ np.linalg.inv(S)
            xs[i] = xs[i] + K @ (z[k] - H @ xs[i])
            xs[i][3] = wrap_angle(xs[i][3])
            Ps[i] = (np.eye(10) - K @ H) @ Ps[i]
    np.testing.assert_allclose(kf.x, np.array(xs), atol=1e-9)
    np.testing.assert_allclose(kf.P, np.array(Ps), atol=1e-9)


# ----------------------------------------------------------------------------------- geometry and matching
_coord = st.floats(-3.0, 3.0, allow_nan=False)
_size = st.floats(0.05, 3.0, allow_nan=False)
_yaw = st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False)
_box = st.tuples(_coord, _coord, st.floats(-1.0, 1.0), _size, _size, _size, _yaw)
_boxes = st.lists(_box, min_size=1, max_size=5).map(lambda r: np.array(r, dtype=np.float64))


def _degenerate(a: np.ndarray, b: np.ndarray, kind: int) -> np.ndarray:
    """Turn ``b`` into a degenerate partner of ``a``: copies, axis-parallel yaws, l/w-swapped quarter turns,
    edge-sharing neighbours."""
    b = b.copy()
    k = min(len(a), len(b))
    if kind == 1:
        b[:k] = a[:k]
    elif kind == 2:
        b[:, 6] = a[0, 6] + np.pi / 2 * np.arange(len(b))
    elif kind == 3:
        b[:k] = a[:k]
        b[:k, 6] += np.pi / 2
        b[:k, [3, 4]] = b[:k, [4, 3]]
    elif kind == 4:
        b[0] = a[0]
        b[0, 0] += a[0, 3] * np.cos(a[0, 6])
        b[0, 1] += a[0, 3] * np.sin(a[0, 6])
    return b


@settings(max_examples=150, deadline=None)
@given(_boxes, _boxes, st.integers(0, 4))
def test_similarity_equals_runtime_iou(a: np.ndarray, b: np.ndarray, kind: int) -> None:
    b = _degenerate(a, b, kind)
    flat_a, flat_b = a.copy(), b.copy()
    flat_a[:, [2, 5]], flat_b[:, [2, 5]] = (0.0, 1.0), (0.0, 1.0)
    refs = {"iou_3d": iou_3d(a, b), "iou_2d": iou_bev(a, b), "giou_3d": giou_3d(a, b),
            "giou_2d": giou_3d(flat_a, flat_b)}
    for metric, ref in refs.items():
        np.testing.assert_allclose(similarity(metric, a, b), ref, atol=1e-9, err_msg=metric)
    for metric in ("giou_3d", "giou_2d"):
        for gate in (-0.9, -0.4, 0.0):
            s = similarity(metric, a, b, gate=gate)
            pruned = ~np.isfinite(s)
            assert np.all(refs[metric][pruned] < gate)  # only provably failing pairs are skipped
            np.testing.assert_allclose(s[~pruned], refs[metric][~pruned], atol=1e-9)
    d = a[:, None, :3] - b[None, :, :3]
    np.testing.assert_allclose(similarity("dist_3d", a, b), -np.linalg.norm(d, axis=2))
    np.testing.assert_allclose(similarity("dist_2d", a, b), -np.linalg.norm(d[..., :2], axis=2))


def _greedy_reference(sim: np.ndarray, thr: float) -> list[tuple[int, int]]:
    """AB3DMOT's greedy matching: all pairs in descending similarity, then reject below the threshold."""
    order = sorted(range(sim.size), key=lambda k: -sim.ravel()[k])
    used_r, used_c, out = set(), set(), []
    for k in order:
        r, c = divmod(k, sim.shape[1])
        if r not in used_r and c not in used_c:
            used_r.add(r)
            used_c.add(c)
            out.append((r, c))
    return sorted((r, c) for r, c in out if sim[r, c] >= thr)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 6), st.integers(0, 6), st.integers(0, 2**31 - 1), st.sampled_from([-0.4, 0.0, 0.25]))
def test_matchers(n: int, m: int, seed: int, thr: float) -> None:
    rng = np.random.default_rng(seed)
    sim = np.round(rng.uniform(-1, 1, (n, m)), 1)  # rounding makes ties
    got = sorted(map(tuple, match(sim, thr, "greedy").tolist()))
    assert got == _greedy_reference(sim, thr)
    got = sorted(map(tuple, match(sim, thr, "hungarian").tolist()))
    if n and m:
        r, c = linear_sum_assignment(-sim)
        assert got == sorted((i, j) for i, j in zip(r.tolist(), c.tolist()) if sim[i, j] >= thr)
    else:
        assert got == []
