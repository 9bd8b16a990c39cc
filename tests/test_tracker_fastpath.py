"""The tracker's fast paths give exactly the general paths' results.

* ``runtime.iou``'s few-pairs path (:func:`runtime.iou._few_pair_areas`, taken by ``pair_overlap`` below
  ``_CHAIN_FROM`` pairs) against the general one (:func:`runtime.iou._pair_areas`): bit for bit, on random pairs
  and on the degenerate ones (identical, edge- and corner-touching, quarter-turned, nested, axis-aligned boxes,
  corners within rounding of each other, non-finite input), for every kind and overlap mask;
* its sort-free hull-vertex rule against :func:`runtime.iou._hull_points`' angular-gap rule;
* the whole tracker with the few-pairs path switched off and on (every preset, dense crowds, and the edge cases:
  no tracks, no detections, one of each, identical and touching boxes): the same outputs, byte for byte;
* the single-sort greedy two-stage matcher and the conflict-free shortcut of ``match_within_gates`` against
  their definitions (greedy on each stage's sub-matrix; optimal assignment).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import runtime.iou as iou
from reference_ab3dmot import synthetic_crowd
from runtime.tracker import Tracker, TrackerParams, match_two_stage, match_within_gates, params_from_config, similarity

KINDS = iou.KINDS
GIOU_KINDS = ("giou_bev", "giou_3d")


def _boxes(rng: np.random.Generator, n: int, span: float) -> np.ndarray:
    """``n`` random boxes (x, y, z, l, w, h, yaw), centres within ``span`` m."""
    b = np.zeros((n, 7))
    b[:, :2] = rng.uniform(-span, span, (n, 2))
    b[:, 2] = rng.uniform(-1.0, 0.5, n)
    b[:, 3:6] = rng.uniform(0.2, 2.0, (n, 3))
    b[:, 6] = rng.uniform(-4.0, 4.0, n)
    return b


def _degenerate_pairs(rng: np.random.Generator, n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pairs that meet the clipping's and the hull's corner cases, ``n`` of each kind."""
    a = _boxes(rng, n, 2.0)
    out = {}
    out["identical"] = (a, a.copy())
    b = a.copy()
    b[:, 0] += a[:, 3] * np.cos(a[:, 6])  # sharing the edge at +l/2 (same yaw, shifted by l along the heading)
    b[:, 1] += a[:, 3] * np.sin(a[:, 6])
    out["edge_touching"] = (a, b)
    b = a.copy()
    b[:, 6] += np.pi / 2  # quarter-turned copy with l and w swapped: the same rectangle
    b[:, 3], b[:, 4] = a[:, 4], a[:, 3]
    out["quarter_turned"] = (a, b)
    b = a.copy()
    b[:, 3:6] *= 0.5  # nested: b inside a, same centre
    b[:, 6] += rng.uniform(-0.3, 0.3, n)
    out["nested"] = (a, b)
    g1, g2 = np.zeros((n, 7)), np.zeros((n, 7))  # axis-aligned unit squares on a 0.5 m grid: shared edges/corners
    g1[:, :2] = rng.integers(-2, 3, (n, 2)) * 0.5
    g2[:, :2] = g1[:, :2] + rng.integers(-2, 3, (n, 2)) * 0.5
    g1[:, 3:6] = g2[:, 3:6] = 0.5
    g2[:, 6] = rng.choice([0.0, np.pi / 2, np.pi, -np.pi / 2], n)
    out["grid"] = (g1, g2)
    b = a.copy()
    b[:, 6] += rng.choice([0.0, np.pi / 2, np.pi, -np.pi], n)
    b[:, :2] += rng.normal(0.0, 0.3, (n, 2))
    out["parallel"] = (a, b)
    b = a.copy()
    b[:, :2] += rng.normal(0.0, 1e-14, (n, 2))  # corners within _TOL of each other: the hull path falls back
    out["near_corners"] = (a, b)
    return out


def _general(kind: str, a: np.ndarray, b: np.ndarray, overlap: np.ndarray | None) -> np.ndarray:
    """``pair_overlap`` through the general path only."""
    inter, hull = iou._pair_areas(a, b, overlap, kind.startswith("giou"))
    return iou._overlap_from_areas(kind, a, b, inter, hull)


def _masks(rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray | None]:
    P = len(a)
    return {"none": None, "random": rng.random(P) < 0.5, "no_pair": np.zeros(P, bool),
            "all_pairs": np.ones(P, bool), "not_separated": ~iou._bev_separated_pairs(a, b)}


def _assert_identical(got: np.ndarray, want: np.ndarray, what: str) -> None:
    np.testing.assert_array_equal(got, want, err_msg=what)
    assert np.array_equal(np.signbit(got), np.signbit(want)), what


@pytest.mark.parametrize("P", [1, 2, 3, 7, 40, iou._CHAIN_FROM - 1])
@pytest.mark.parametrize("span", [0.5, 2.0, 8.0])
def test_few_pairs_equal_the_general_path_on_random_pairs(P: int, span: float) -> None:
    rng = np.random.default_rng(1000 * P + int(10 * span))
    for rep in range(3):
        a, b = _boxes(rng, P, span), _boxes(rng, P, span)
        for kind in KINDS:
            for name, overlap in _masks(rng, a, b).items():
                assert iou._few_pair_areas(a, b, overlap, kind in GIOU_KINDS) is not None  # the fast path ran
                _assert_identical(iou.pair_overlap(kind, a, b, overlap), _general(kind, a, b, overlap),
                                  f"{kind} P={P} span={span} mask={name} rep={rep}")


@pytest.mark.parametrize("case", ["identical", "edge_touching", "quarter_turned", "nested", "grid", "parallel",
                                  "near_corners"])
def test_few_pairs_equal_the_general_path_on_degenerate_pairs(case: str) -> None:
    rng = np.random.default_rng(sum(map(ord, case)))
    a, b = _degenerate_pairs(rng, 60)[case]
    for P in (1, 5, 60):
        for kind in KINDS:
            for name, overlap in _masks(rng, a[:P], b[:P]).items():
                _assert_identical(iou.pair_overlap(kind, a[:P], b[:P], overlap), _general(kind, a[:P], b[:P], overlap),
                                  f"{case} {kind} P={P} mask={name}")
    if case != "near_corners":  # exact corner duplicates (identical, grid...) take the general hull path
        return
    assert iou._few_pair_areas(a, b, None, True) is None
    assert iou._few_pair_areas(a, b, None, False) is not None  # the clipping has no such case


def test_few_pairs_mixed_degenerate_and_random_in_one_call() -> None:
    rng = np.random.default_rng(5)
    parts = list(_degenerate_pairs(rng, 12).values())[:-1] + [(_boxes(rng, 30, 1.0), _boxes(rng, 30, 1.0))]
    a, b = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    order = rng.permutation(len(a))
    a, b = a[order], b[order]
    for kind in KINDS:
        for name, overlap in _masks(rng, a, b).items():
            _assert_identical(iou.pair_overlap(kind, a, b, overlap), _general(kind, a, b, overlap), f"{kind} {name}")


def test_non_finite_input_takes_the_general_path() -> None:
    rng = np.random.default_rng(6)
    a, b = _boxes(rng, 4, 1.0), _boxes(rng, 4, 1.0)
    b[1, 0], b[2, 6] = np.nan, np.inf
    assert iou._few_pair_areas(a, b, None, True) is None
    with np.errstate(all="ignore"):
        for kind in KINDS:
            np.testing.assert_array_equal(iou.pair_overlap(kind, a, b), _general(kind, a, b, None))


def test_boundary_between_the_paths() -> None:
    """At ``_CHAIN_FROM`` pairs the general path (monotone-chain hull) takes over; below, the few-pairs path."""
    rng = np.random.default_rng(7)
    a, b = _boxes(rng, iou._CHAIN_FROM, 3.0), _boxes(rng, iou._CHAIN_FROM, 3.0)
    for kind in KINDS:
        _assert_identical(iou.pair_overlap(kind, a, b), _general(kind, a, b, None), kind)
        _assert_identical(iou.pair_overlap(kind, a[:-1], b[:-1]), _general(kind, a[:-1], b[:-1], None), kind)
    assert len(iou.pair_overlap("giou_3d", a[:0], b[:0])) == 0


def test_sort_free_hull_vertices_equal_the_angular_gap_rule() -> None:
    rng = np.random.default_rng(8)
    cases = [(_boxes(rng, 200, s), _boxes(rng, 200, s)) for s in (0.3, 1.0, 5.0)]
    cases += [p for k, p in _degenerate_pairs(rng, 50).items() if k in ("edge_touching", "nested", "parallel")]
    for a, b in cases:
        P = len(a)
        r = iou._rect_params(np.concatenate([a, b]))
        r[P:, :2] -= r[:P, :2]
        r[:P, :2] = 0.0
        frames = r.T.reshape(6, 2, 1, P)
        xy, _ = iou._corners_edges_soa(np.repeat(frames, 4, axis=2).reshape(6, 8, P))
        got = iou._hull_vertices_soa(xy)
        if got is None:  # corners within _TOL: the general rule merges them
            continue
        np.testing.assert_array_equal(got, iou._hull_points(r[:P], r[P:])[2])


# ------------------------------------------------------------------------------------- the whole tracker
def _presets() -> dict[str, object]:
    import configs

    out: dict[str, object] = {
        "thesis": TrackerParams.thesis(),
        "ab3dmot": TrackerParams.ab3dmot_pedestrian(),
        "thesis_2d": TrackerParams.thesis(mode="2d", metric="iou_2d"),
        "ab3dmot_2d": TrackerParams.ab3dmot_pedestrian(mode="2d", metric="giou_2d"),
        "hungarian_giou": TrackerParams.ab3dmot_pedestrian(matcher="hungarian"),
    }
    for name in ("kitti_ped", "robot"):
        out[name] = params_from_config(configs.tracker_preset(name))
    kp = out["kitti_ped"]["*"]
    out["all_options"] = kp.replace(metric="mahalanobis_3d", iou_threshold=11.0, two_stage_score=2.0, n_init=3,
                                    confirm_score=2.0, birth_score=0.0)
    return out


def _edge_case_frames() -> list[tuple[np.ndarray, np.ndarray]]:
    """No detections before any track, one detection, one track coasting without detections, identical and
    edge-touching boxes, a frame with detections but every track lost."""
    ped = np.array([2.0, 1.0, -0.8, 0.8, 0.6, 1.7, 0.3])
    twin = ped.copy()
    touching = ped.copy()
    touching[0] += 0.8 * np.cos(0.3)
    touching[1] += 0.8 * np.sin(0.3)
    empty = (np.zeros((0, 7)), np.zeros(0))
    one = (ped[None], np.array([0.9]))
    frames = [empty, empty, one, one, empty, one]
    frames += [(np.stack([ped, twin]), np.array([0.9, 0.5])), (np.stack([ped, touching]), np.array([0.9, 0.8]))]
    frames += [(np.stack([ped, twin, touching]), np.array([0.9, 0.9, 3.0]))] * 2
    frames += [empty] * 6 + [one, (np.stack([touching, twin]), np.array([3.0, 0.1]))]
    return frames


def _run(params: object, frames: list[tuple[np.ndarray, np.ndarray]]) -> list[bytes]:
    tracker = Tracker(params)
    return [tracker.step(b, s, 0.1 * k, include_lost=k % 3 == 0).tobytes() for k, (b, s) in enumerate(frames)]


@pytest.mark.parametrize("scene", ["edge_cases", "crowd", "sparse_crowd"])
def test_tracker_outputs_identical_with_and_without_the_few_pairs_path(scene: str,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    frames = {"edge_cases": _edge_case_frames,
              "crowd": lambda: synthetic_crowd(25, 25, seed=3, extent=5.0),
              "sparse_crowd": lambda: synthetic_crowd(6, 40, seed=4, extent=8.0)}[scene]()
    presets = _presets()
    fast = {name: _run(p, frames) for name, p in presets.items()}
    monkeypatch.setattr(iou, "_few_pair_areas", lambda *args: None)  # every call through the general path
    for name, p in presets.items():
        assert _run(p, frames) == fast[name], f"{scene}: {name}"


@pytest.mark.parametrize("metric", ["iou_3d", "iou_2d", "giou_3d", "giou_2d"])
def test_similarity_edge_cases_identical_with_and_without_the_few_pairs_path(
        metric: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(9)
    ped = np.array([[1.0, 2.0, -0.8, 0.8, 0.6, 1.7, 0.5]])
    touching = ped.copy()
    touching[0, 0] += 0.8 * np.cos(0.5)
    touching[0, 1] += 0.8 * np.sin(0.5)
    cases = [(np.zeros((0, 7)), ped), (ped, np.zeros((0, 7))), (ped, ped.copy()), (ped, touching),
             (np.concatenate([ped, touching]), np.concatenate([touching, ped, ped])),
             (_boxes(rng, 6, 2.0), _boxes(rng, 9, 2.0))]
    gates = [None, -0.4] if metric.startswith("giou") else [None]
    fast = [similarity(metric, d, t, g) for d, t in cases for g in gates]
    monkeypatch.setattr(iou, "_few_pair_areas", lambda *args: None)
    slow = [similarity(metric, d, t, g) for d, t in cases for g in gates]
    for k, (x, y) in enumerate(zip(fast, slow)):
        _assert_identical(x, y, f"{metric} case {k}")


# ------------------------------------------------------------------------------------------------ matchers
def _greedy_reference(sim: np.ndarray, thr: float) -> list[tuple[int, int]]:
    """AB3DMOT's greedy: pairs in descending similarity (ties by row-major index), each row and column once."""
    n, t = sim.shape
    order = sorted(((-sim[r, c], r * t + c) for r in range(n) for c in range(t) if sim[r, c] >= thr))
    used_r, used_c, out = set(), set(), []
    for _, f in order:
        r, c = divmod(f, t)
        if r not in used_r and c not in used_c:
            used_r.add(r)
            used_c.add(c)
            out.append((r, c))
    return out


def test_two_stage_greedy_equals_greedy_on_each_stage() -> None:
    rng = np.random.default_rng(10)
    for _ in range(300):
        n, t = rng.integers(0, 7, 2)
        sim = rng.integers(-3, 4, (n, t)).astype(float) / 2  # many ties
        sim[rng.random((n, t)) < 0.2] = -np.inf
        high = rng.random(n) < 0.5
        hi, lo = np.flatnonzero(high), np.flatnonzero(~high)
        want = [(hi[r], c) for r, c in _greedy_reference(sim[hi], 0.0)]
        taken = {c for _, c in want}
        free = np.array([c for c in range(t) if c not in taken], dtype=int)
        want += [(lo[r], free[c]) for r, c in _greedy_reference(sim[np.ix_(lo, free)], 0.0)]
        got = match_two_stage(sim, 0.0, "greedy", high)
        assert [tuple(p) for p in got.tolist()] == [(int(r), int(c)) for r, c in want]


def test_match_within_gates_shortcut_equals_the_optimal_assignment() -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        n, t = rng.integers(1, 6, 2)
        dist = rng.uniform(0.0, 3.0, (n, t))
        gates = rng.uniform(0.2, 1.5, t)
        ok = dist <= gates[None, :]
        got = match_within_gates(dist, gates)
        if not ok.any():
            assert got.shape == (0, 2)
            continue
        big = 1.0 + 2.0 * float(dist[ok].max()) * max(n, t)
        r, c = linear_sum_assignment(np.where(ok, dist, big))
        keep = ok[r, c]
        want = np.stack([r[keep], c[keep]], axis=1)
        assert got.dtype == np.int64 and got.tolist() == want.tolist()
