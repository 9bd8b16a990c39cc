"""The tracker's options beyond AB3DMOT: lost-track recovery, two-stage association, score-aware confirmation and
birth, Mahalanobis association, Kalman noise from config, and the noise fit (evaluation.fit_tracker_noise)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from configs.schema import TrackerConfig
from evaluation.fit_tracker_noise import NoiseSamples, fit_noise, match_detections, track_states
from runtime.kalman import NOISE_PRESETS, wrap_angle
from runtime.tracker import Tracker, TrackerParams, mahalanobis, match, match_two_stage, match_within_gates

PED = (0.8, 0.6, 1.7)


def ped_box(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, -0.8, PED[0], PED[1], PED[2], yaw])


def walk(tracker: Tracker, xs: list, scores: list | None = None, dt: float = 0.1) -> list[np.ndarray]:
    """One person on the line y = 0 at ``xs[k]`` (None: not detected) -> the outputs per step."""
    outs = []
    for k, x in enumerate(xs):
        boxes = np.zeros((0, 7)) if x is None else ped_box(x, 0.0)[None]
        s = np.zeros(0) if x is None else np.array([0.9 if scores is None else scores[k]])
        outs.append(tracker.step(boxes, s, k * dt))
    return outs


# ------------------------------------------------------------------------------------------ presets, config
def test_presets_have_every_option_off_and_equal_the_schema_defaults() -> None:
    thesis = TrackerParams.thesis()
    assert thesis.to_dict() == {k: v for k, v in dataclasses.asdict(TrackerConfig()).items() if k != "per_class"}
    for p in (thesis, TrackerParams.ab3dmot_pedestrian()):
        assert (p.confirm_score, p.two_stage_score, p.birth_score, p.lost_max_age_s) == (None, None, None, 0.0)
        assert (p.fallback_dist_m, p.birth_min_dist_m) == (0.0, 0.0)
        assert p.noise() is NOISE_PRESETS[p.kalman]


def test_noise_from_config_diagonal_or_full() -> None:
    q = np.arange(1, 11, dtype=float)
    p = TrackerParams.thesis(noise_q=list(q))
    np.testing.assert_array_equal(p.noise().q, np.diag(q))
    np.testing.assert_array_equal(p.noise().r, NOISE_PRESETS["ab3dmot"].r)  # not given: the preset's
    full = np.diag(q) + 0.1
    p2 = TrackerParams.from_dict(TrackerParams.thesis(noise_q=full.reshape(-1).tolist()).to_dict())
    np.testing.assert_array_equal(p2.noise().q, full)
    with pytest.raises(ValueError, match="noise_r"):
        TrackerParams.thesis(noise_r=[1.0] * 6)
    with pytest.raises(ValueError, match="symmetric"):
        TrackerParams.thesis(noise_r=np.arange(49.0).tolist())


def test_schema_rejects_bad_option_values() -> None:
    with pytest.raises(ValueError, match="runtime.tracker.lost_max_age_s"):
        TrackerConfig(lost_max_age_s=-1.0)
    with pytest.raises(ValueError, match="runtime.tracker.noise_p0"):
        TrackerConfig(noise_p0=[1.0, 2.0])
    with pytest.raises(ValueError, match="lost_gate_m"):
        TrackerParams.thesis(lost_gate_m=float("nan"))


# -------------------------------------------------------------------------------------------- lost pool
@pytest.mark.parametrize("gap_s", [1.0, 2.0])
def test_recovery_keeps_the_id_across_an_occlusion(gap_s: float) -> None:
    """A person walking at 1 m/s is hidden for ``gap_s`` seconds: with a lost pool of 2.5 s the track comes back
    with its id; without one, with a new id."""
    n_gap = int(round(gap_s / 0.1))
    xs = [2.0 + 0.1 * k for k in range(60)]
    xs = xs[:20] + [None] * n_gap + xs[20 + n_gap:]
    for lost_s, same in ((2.5, True), (0.0, False)):
        p = TrackerParams.thesis(n_init=1, lost_max_age_s=lost_s, lost_gate_m=0.5, lost_gate_speed=0.5)
        outs = walk(Tracker(p), xs)
        before, after = outs[19], outs[-1]
        assert len(before) == 1 and len(after) == 1
        assert (before["id"][0] == after["id"][0]) == same
        hidden = outs[20 + p.n_term:20 + n_gap]  # lost tracks are not reported
        assert all(len(o) == 0 for o in hidden)


def test_lost_tracks_are_listed_and_expire_after_lost_max_age() -> None:
    p = TrackerParams.thesis(n_init=1, n_term=2, lost_max_age_s=1.0)
    tr = Tracker(p)
    walk(tr, [2.0, 2.1, 2.2])  # last match at t = 0.2 s
    for k in range(3, 15):  # t = 0.3 .. 1.4 s without detections
        t = 0.1 * k
        out = tr.step(np.zeros((0, 7)), np.zeros(0), t, include_lost=True)
        reported = out[out["time_since_update"] < p.n_term]
        lost = tr.lost_tracks()
        if k == 3:  # one miss (fewer than n_term): still reported
            assert len(reported) == 1 and len(lost) == 0
        elif t - 0.2 < 0.95:  # lost: not reported, kept in the pool, returned with include_lost
            assert len(reported) == 0 and len(lost) == 1 and len(out) == 1
            assert lost["time_since_update"][0] == k - 2
        elif t - 0.2 > 1.05:  # more than lost_max_age_s after the last match: deleted
            assert len(out) == 0 and len(lost) == 0 and tr.num_tracks == 0


def test_recovery_gate_grows_with_time_lost() -> None:
    dist = np.array([[0.8, 0.8]])
    np.testing.assert_array_equal(match_within_gates(dist, np.array([0.5, 1.0])), [[0, 1]])
    assert len(match_within_gates(dist, np.array([0.5, 0.7]))) == 0
    # the optimal assignment inside the gates, not the greedy one
    d = np.array([[0.1, 0.2], [0.15, 5.0]])
    np.testing.assert_array_equal(match_within_gates(d, np.array([1.0, 1.0])), [[0, 1], [1, 0]])


# ------------------------------------------------------------------------------------- two-stage matching
def test_two_stage_gives_a_track_to_the_high_score_detection() -> None:
    sim = np.array([[0.9],   # low-score detection, the closer one
                    [0.5]])  # high-score detection
    one = match(sim, 0.25, "hungarian")
    np.testing.assert_array_equal(one, [[0, 0]])
    two = match_two_stage(sim, 0.25, "hungarian", np.array([False, True]))
    np.testing.assert_array_equal(two, [[1, 0]])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2 ** 31 - 1), st.sampled_from(["hungarian", "greedy"]))
def test_two_stage_never_gives_a_low_score_detection_a_track_a_high_one_took(n: int, t: int, seed: int,
                                                                             matcher: str) -> None:
    rng = np.random.default_rng(seed)
    sim = rng.uniform(-0.2, 1.0, (n, t))
    high = rng.uniform(size=n) < 0.5
    pairs = match_two_stage(sim, 0.25, matcher, high)
    hi = np.flatnonzero(high)
    first = match(sim[hi], 0.25, matcher)
    taken = {(int(hi[d]), int(k)) for d, k in first}
    got_high = {(int(d), int(k)) for d, k in pairs if high[d]}
    assert got_high == taken  # the high-score stage is not changed by the low-score detections
    tracks_high = {k for _, k in taken}
    assert all(k not in tracks_high for d, k in pairs if not high[d])
    assert len({int(k) for _, k in pairs}) == len(pairs) and len({int(d) for d, _ in pairs}) == len(pairs)
    assert all(sim[d, k] >= 0.25 for d, k in pairs)


def test_two_stage_tracker_keeps_the_track_on_the_high_score_detection() -> None:
    p = TrackerParams.thesis(n_init=1, two_stage_score=0.5, metric="dist_3d", iou_threshold=1.0)
    tr = Tracker(p)
    tr.step(ped_box(2.0, 0.0)[None], [0.9], 0.0)
    out = tr.step(np.stack([ped_box(2.05, 0.0), ped_box(2.3, 0.0)]), [0.2, 0.9], 0.1)
    first = out[out["id"] == 0][0]
    assert first["confidence"] == 0.9 and abs(first["box"][0] - 2.3) < 0.3


# ------------------------------------------------------------------------------ confirmation and birth
def test_score_aware_confirmation() -> None:
    p = TrackerParams.thesis(n_init=3, confirm_score=0.8)
    for score, first_reported in ((0.9, 3), (0.5, 5)):
        # steps 0..2 are the tracker's warm-up (every track reported); a person appearing at step 3 is reported at
        # once with a high score, after n_init hits otherwise
        xs = [None, None, None] + [2.0 + 0.1 * k for k in range(5)]
        outs = walk(Tracker(p), xs, scores=[score] * len(xs))
        reported = [k for k, o in enumerate(outs) if len(o)]
        assert reported[0] == first_reported


def test_birth_score_keeps_low_score_detections_from_starting_tracks() -> None:
    tr = Tracker(TrackerParams.thesis(n_init=1, birth_score=0.5))
    tr.step(np.stack([ped_box(2, 0), ped_box(5, 0)]), [0.9, 0.3], 0.0)
    assert tr.num_tracks == 1
    out = tr.step(np.stack([ped_box(2.1, 0)]), [0.3], 0.1)  # a low-score detection still updates a track
    assert len(out) == 1 and out["hits"][0] == 2


def test_birth_suppression_keeps_a_second_box_of_a_tracked_person_from_starting_a_track() -> None:
    """A second box 0.1 m from a tracked person (another yaw: the IoU gate fails) starts no track with
    ``birth_min_dist_m`` 0.3; a person 1 m away still does; without the option the second box is a new track."""
    def run(radius: float) -> Tracker:
        tr = Tracker(TrackerParams.thesis(n_init=1, birth_min_dist_m=radius))
        tr.step(ped_box(2.0, 0.0)[None], [0.9], 0.0)
        dets = np.stack([ped_box(2.0, 0.0), ped_box(2.1, 0.0, yaw=np.pi / 2), ped_box(3.0, 0.0)])
        tr.step(dets, [0.9, 0.8, 0.9], 0.1)
        return tr
    assert run(0.3).num_tracks == 2
    assert run(0.0).num_tracks == 3


def test_centre_fallback_keeps_the_id_when_the_box_turns() -> None:
    """A thin box that turns by 90 deg fails the IoU gate at the same centre: the centre-distance fallback
    matches it to the track (same id); without it a new track is started."""
    thin = np.array([2.0, 0.0, -0.8, 1.0, 0.2, 1.7, 0.0])
    turned = thin.copy()
    turned[6] = np.pi / 2
    for gate, same in ((0.5, True), (0.0, False)):
        tr = Tracker(TrackerParams.thesis(n_init=1, fallback_dist_m=gate))
        a = tr.step(thin[None], [0.9], 0.0)
        b = tr.step(turned[None], [0.9], 0.1)
        assert (b["id"][-1] == a["id"][0]) == same
        assert tr.num_tracks == (1 if same else 2)


# ------------------------------------------------------------------------------------------- Mahalanobis
def test_mahalanobis_matches_the_definition_and_ignores_heading_flips() -> None:
    rng = np.random.default_rng(0)
    z = rng.normal(size=(3, 7))
    zp = rng.normal(size=(2, 7))
    a = rng.normal(size=(2, 7, 7))
    S = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(7)
    d = mahalanobis(z, zp, S, yaw_index=3)
    for i in range(3):
        for j in range(2):
            y = z[i] - zp[j]
            y[3] = wrap_angle(2 * y[3]) / 2
            assert d[i, j] == pytest.approx(np.sqrt(y @ np.linalg.solve(S[j], y)), rel=1e-9)
    z_flip = z.copy()
    z_flip[:, 3] += np.pi
    np.testing.assert_allclose(mahalanobis(z_flip, zp, S, 3), d, rtol=1e-9)


def test_mahalanobis_tracker_follows_a_walker() -> None:
    p = TrackerParams.thesis(n_init=1, metric="mahalanobis_3d", iou_threshold=11.0)
    outs = walk(Tracker(p), [2.0 + 0.12 * k for k in range(30)])
    assert all(len(o) == 1 and o["id"][0] == 0 for o in outs)
    assert outs[-1]["velocity"][0][0] == pytest.approx(1.2, abs=0.1)


# ------------------------------------------------------------------------------------------- noise fit
def _simulate(rng: np.random.Generator, q_std: np.ndarray, r_std: np.ndarray, v_std: np.ndarray, n_tracks: int,
              n_frames: int) -> tuple[list, np.ndarray]:
    """Tracks of the constant-velocity model with per-frame process noise ``q_std`` on (yaw, l, w, h, vx, vy, vz)
    (positions follow the velocities exactly), initial velocities of std ``v_std``, and detections with
    measurement noise ``r_std`` -> (state runs, detection errors)."""
    runs, errors = [], []
    for _ in range(n_tracks):
        s = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), -0.8, 0.0, 0.8, 0.6, 1.7, 0, 0, 0], float)
        s[7:] = rng.normal(0, v_std)
        boxes = []
        for _f in range(n_frames):
            boxes.append(s[[0, 1, 2, 4, 5, 6, 3]].copy())
            s[:3] += s[7:]
            s[3:7] += rng.normal(0, q_std[:4])
            s[7:] += rng.normal(0, q_std[4:])
        boxes = np.array(boxes)
        runs.extend(track_states(np.arange(n_frames), boxes))
        det = boxes.copy()
        noise = rng.normal(0, r_std, (n_frames, 7))  # measurement order x, y, z, yaw, l, w, h
        det[:, [0, 1, 2, 6, 3, 4, 5]] += noise
        errors.extend(match_detections(det[f:f + 1], boxes[f:f + 1], max_dist=10.0) for f in range(n_frames))
    return runs, np.concatenate(errors)


def test_noise_fit_recovers_known_matrices() -> None:
    rng = np.random.default_rng(1)
    q_std = np.array([0.05, 0.02, 0.02, 0.03, 0.04, 0.03, 0.01])  # yaw, l, w, h, vx, vy, vz per frame
    r_std = np.array([0.08, 0.07, 0.05, 0.15, 0.1, 0.08, 0.09])
    v_std = np.array([0.12, 0.10, 0.02])
    runs, errors = _simulate(rng, q_std, r_std, v_std, n_tracks=400, n_frames=12)
    noise = fit_noise(NoiseSamples.build(runs, errors))
    q_true = np.zeros(10)
    q_true[3:7], q_true[7:] = q_std[:4] ** 2, q_std[4:] ** 2
    np.testing.assert_allclose(np.diag(noise.r), r_std ** 2, rtol=0.1)
    np.testing.assert_allclose(np.diag(noise.q)[3:], q_true[3:], rtol=0.1)
    assert np.all(np.diag(noise.q)[:3] < 1e-5)  # positions follow the velocities
    np.testing.assert_allclose(np.diag(noise.p0)[:7], r_std ** 2, rtol=0.1)
    # P0's velocity block is the velocities' second moment over all states (initial spread + random walk)
    v = np.concatenate([r[:, 7:] for r in runs])
    np.testing.assert_allclose(np.diag(noise.p0)[7:], (v ** 2).mean(axis=0), rtol=1e-9)
    np.testing.assert_allclose(np.diag(noise.p0)[7:], v_std ** 2 + q_std[4:] ** 2 * 5, rtol=0.15)
    off = noise.q - np.diag(np.diag(noise.q))
    assert np.abs(off).max() < 0.1 * np.diag(noise.q).max()  # independent components: no correlation fitted


def test_fitted_noise_config_loads_into_the_tracker(tmp_path) -> None:
    import yaml

    from evaluation.fit_tracker_noise import noise_config_yaml

    rng = np.random.default_rng(2)
    runs, errors = _simulate(rng, np.full(7, 0.02), np.full(7, 0.05), np.full(3, 0.1), 50, 10)
    noise = fit_noise(NoiseSamples.build(runs, errors))
    for diagonal in (True, False):
        text = noise_config_yaml(noise, diagonal, "a test")
        assert text.startswith("# @package runtime.tracker")
        cfg = yaml.safe_load(text)
        p = TrackerParams.thesis(**cfg)
        np.testing.assert_allclose(p.noise().q, np.diag(np.diag(noise.q)) if diagonal else noise.q, rtol=1e-5)
        TrackerConfig(**cfg)  # the schema accepts it too
