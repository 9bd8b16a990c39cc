"""The tracks of one class and their life cycle: predict, associate, update, birth, lost, death.

State and Kalman filter: :class:`runtime.kalman.BatchedKalman` (one row per track); association:
:mod:`runtime.tracker.association`. A track is *active* until it misses ``n_term`` consecutive steps; then it is
deleted, or, with ``lost_max_age_s > 0``, *lost*: it keeps predicting, is not reported, and can be recovered by a
detection near its prediction (a BEV centre-distance gate growing with the time lost) before any birth, keeping
its id, until ``lost_max_age_s`` seconds after its last match.
"""
from __future__ import annotations

import numpy as np

from ..kalman import BatchedKalman, KalmanNoise, wrap_angle
from .association import mahalanobis, match, match_two_stage, match_within_gates, similarity
from .params import TrackerParams

__all__ = ["ClassTracks"]

# Measurement (x, y, z, yaw, l, w, h) from a box (x, y, z, l, w, h, yaw), and the 2D measurement (x, y, yaw, l, w).
_MEAS_3D = np.array([0, 1, 2, 6, 3, 4, 5])
_MEAS_2D = np.array([0, 1, 6, 3, 4])
# Box (x, y, z, l, w, h, yaw) from the 3D state (x, y, z, yaw, l, w, h, ...).
_BOX_FROM_3D = np.array([0, 1, 2, 4, 5, 6, 3])
_EMPTY_PAIRS = np.zeros((0, 2), dtype=np.int64)
_TIME_TOL = 1e-6  # s: timestamps k * dt apart round at ~1e-15 s; the time rule must not fire on rounding
_SLACK = 1.0 + 1e-9  # squared-distance pre-checks: never reject what sqrt(d2) <= gate would accept


class ClassTracks:
    """The tracks of one class: a :class:`BatchedKalman` and per-track arrays aligned with its rows.

    ``meta (T, 5)`` int64 columns id, hits, age, time_since_update (steps), confirmed-by-score flag;
    ``extra (T, 4)`` float columns score of the last matched detection, running means of the matched detections'
    z and h (m, used in 2D mode), time of the last match (s).
    """

    ID, HITS, AGE, TSU, CONF = range(5)
    SCORE, ZMEAN, HMEAN, T_UPDATE = range(4)

    def __init__(self, params: TrackerParams, noise: KalmanNoise | None) -> None:
        self.p = params
        self.kf = BatchedKalman(params.mode, noise if noise is not None else params.noise(), params.dt_nominal)
        self.is_2d = params.mode == "2d"
        self.meas_idx = _MEAS_2D if self.is_2d else _MEAS_3D
        self.yaw = self.kf.yaw_index
        self.gate = params.iou_threshold if params.matcher == "greedy" and params.metric.startswith("giou") else None
        distance = params.metric.startswith(("dist", "mahalanobis"))
        self.thr = -params.iou_threshold if distance else params.iou_threshold
        self.meta = np.zeros((0, 5), np.int64)
        self.extra = np.zeros((0, 4))
        self.max_age = params.max_age + _TIME_TOL
        self.t = -np.inf  # time of the current step (s)
        self._lost = np.zeros(0, bool)  # lost_mask() of the state as the last step left it (see step())
        self._s_inv: np.ndarray | None = None  # S^-1 of every track, when this step's association computed it

    def __len__(self) -> int:
        return len(self.meta)

    def boxes(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Current boxes ``(T, 7)`` of the tracks (project convention); ``rows``: only those (a mask or indices)."""
        x = self.kf.x if rows is None else self.kf.x[rows]
        if not self.is_2d:
            return x[:, _BOX_FROM_3D]
        e = self.extra if rows is None else self.extra[rows]
        return np.column_stack([x[:, 0], x[:, 1], e[:, 1], x[:, 3], x[:, 4], e[:, 2], x[:, 2]])

    def velocities(self, rows: np.ndarray | None = None) -> np.ndarray:
        """``(T, 3)`` m/s; ``rows``: only those (a mask or indices)."""
        x = self.kf.x if rows is None else self.kf.x[rows]
        if not self.is_2d:
            return x[:, 7:10]
        return np.column_stack([x[:, 5], x[:, 6], np.zeros(len(x))])

    def lost_mask(self) -> np.ndarray:
        """Tracks in the lost pool (``n_term`` or more consecutive misses, or unmatched for longer than
        ``max_age``; not yet deleted)."""
        return (self.meta[:, self.TSU] >= self.p.n_term) | (self.t - self.extra[:, self.T_UPDATE] > self.max_age)

    # ------------------------------------------------------------------------------------------ the step
    def step(self, dets: np.ndarray, scores: np.ndarray, dt: float, t: float, next_id: int) -> int:
        """Predict, associate, recover lost tracks, update, birth (death and reporting are done by the caller,
        :meth:`report_mask` and :meth:`remove_dead`); ``t`` is the step's time (s). Returns the next free id.

        The lost mask is computed once, when the step is done, and serves the reporting, the removal and the next
        step (its active tracks are those not lost before this step's miss count): nothing changes the tracks in
        between."""
        lost = self._lost
        self.t = t
        self._s_inv = None
        T = len(self.meta)
        if T:
            self.kf.predict(dt)
            self.meta[:, self.AGE:self.TSU + 1] += 1
        if len(dets):
            any_lost = T > 0 and np.count_nonzero(lost) > 0
            next_id = self._match_and_update(dets, scores, t, next_id, lost if any_lost else None)
        self._lost = self.lost_mask()
        return next_id

    def _match_and_update(self, dets: np.ndarray, scores: np.ndarray, t: float, next_id: int,
                          lost: np.ndarray | None) -> int:
        """Associate the detections ``dets (N >= 1, 7)`` with the active tracks (``lost``: the lost pool's mask
        before this step, None when it is empty), recover lost tracks, update, birth; returns the next free id."""
        active = None if lost is None else (~lost).nonzero()[0]  # None: every track
        if len(self.meta) and (active is None or len(active)):
            matches = self._associate(dets, scores, active)
        else:
            matches = _EMPTY_PAIRS
        unmatched = np.ones(len(dets), bool)
        unmatched[matches[:, 0]] = False
        n_active = len(self.meta) if active is None else len(active)
        if self.p.fallback_dist_m > 0 and len(matches) < n_active and np.count_nonzero(unmatched) > 0:
            extra = self._fallback(dets, unmatched.nonzero()[0], active, matches[:, 1])
            if len(extra):
                matches = np.concatenate([matches, extra])
                unmatched[extra[:, 0]] = False
        if lost is not None and self.p.lost_max_age_s > 0 and np.count_nonzero(unmatched) > 0:
            rec = self._recover(dets, unmatched.nonzero()[0], active, lost.nonzero()[0], t)
            if len(rec):
                matches = np.concatenate([matches, rec])
                unmatched[rec[:, 0]] = False
        if len(matches):
            self._update(matches[:, 1], dets[matches[:, 0]], scores[matches[:, 0]], t)
        if self.p.birth_score is not None:
            unmatched &= scores >= self.p.birth_score
        if self.p.birth_min_dist_m > 0 and np.count_nonzero(unmatched) > 0:
            unmatched[unmatched] = ~self._near_active(dets[unmatched], active, self.p.birth_min_dist_m)
        if np.count_nonzero(unmatched) > 0:
            next_id = self._birth(dets[unmatched], scores[unmatched], t, next_id)
        return next_id

    def _associate(self, dets: np.ndarray, scores: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """Match detections with the tracks ``rows`` (None: all) -> ``(K, 2)`` [detection, track row] pairs."""
        p = self.p
        if p.metric.startswith("mahalanobis"):
            m, kf = self.kf.meas_dim, self.kf
            self._s_inv = kf.innovation_inv()  # every track's: P is unchanged until the update, which reuses them
            s_inv, z_pred = (self._s_inv, kf.x[:, :m]) if rows is None else (self._s_inv[rows], kf.x[rows, :m])
            sim = -mahalanobis(dets[:, self.meas_idx], z_pred, None, self.yaw, s_inv)
        else:
            trks = self.boxes()
            sim = similarity(p.metric, dets, trks if rows is None else trks[rows], self.gate)
        if p.two_stage_score is None:
            pairs = match(sim, self.thr, p.matcher)
        else:
            pairs = match_two_stage(sim, self.thr, p.matcher, scores >= p.two_stage_score)
        if rows is not None:
            pairs[:, 1] = rows[pairs[:, 1]]
        return pairs

    def _fallback(self, dets: np.ndarray, free: np.ndarray, active: np.ndarray | None,
                  taken: np.ndarray) -> np.ndarray:
        """Second chance for the detections ``free`` that the main association left: optimal assignment by BEV
        centre distance to the active tracks it left unmatched (``taken``: the matched rows), within
        ``fallback_dist_m`` -> ``(K, 2)`` [detection, track row] pairs. A pedestrian's box changes shape and
        heading from sweep to sweep (gait, yaw noise) so that its IoU with the prediction can fail the gate while
        its centre is where the track expects it."""
        free_rows = np.ones(len(self.meta), bool) if active is None else np.zeros(len(self.meta), bool)
        if active is not None:
            free_rows[active] = True
        free_rows[taken] = False
        rows = free_rows.nonzero()[0]
        d2 = self._bev_d2(dets[free], rows)
        gate = self.p.fallback_dist_m
        if np.count_nonzero(d2 <= gate * gate * _SLACK) == 0:
            return _EMPTY_PAIRS
        pairs = match_within_gates(np.sqrt(d2), np.full(len(rows), gate))
        if len(pairs) == 0:
            return _EMPTY_PAIRS
        pairs[:, 0] = free[pairs[:, 0]]
        pairs[:, 1] = rows[pairs[:, 1]]
        return pairs

    def _bev_d2(self, dets: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """``(n, R)`` squared BEV centre distances (m^2) of detections ``dets (n, 7)`` from the tracks ``rows``
        (None: all) as the filter has them now."""
        d = dets[:, None, :2] - (self.kf.x[None, :, :2] if rows is None else self.kf.x[None, rows, :2])
        return (d * d).sum(axis=2)

    def _near_active(self, dets: np.ndarray, active: np.ndarray | None, radius: float) -> np.ndarray:
        """``(n,)`` True where a detection's BEV centre is within ``radius`` (m) of an active track's (``active``:
        their rows, None: every track): that track's person, seen again or boxed twice."""
        if len(self.meta) == 0 or (active is not None and len(active) == 0):
            return np.zeros(len(dets), bool)
        return (self._bev_d2(dets, active) < radius * radius).any(axis=1)

    def _recover(self, dets: np.ndarray, free: np.ndarray, active: np.ndarray, lost: np.ndarray,
                 t: float) -> np.ndarray:
        """Match the unmatched detections ``free`` with the lost tracks ``lost`` by BEV centre distance, gate
        ``lost_gate_m + lost_gate_speed * time lost`` -> ``(K, 2)`` [detection, track row] pairs.

        A detection within ``lost_gate_m`` of an ``active`` track's prediction is not offered: it is that track's
        person seen badly (or a duplicate), and giving it to a lost track would make two tracks of one person."""
        p = self.p
        gates = p.lost_gate_m + p.lost_gate_speed * np.maximum(t - self.extra[lost, self.T_UPDATE], 0.0)
        d2 = self._bev_d2(dets[free], lost)
        if np.count_nonzero(d2 <= gates * gates * _SLACK) == 0:  # the usual case: no lost track within its gate
            return _EMPTY_PAIRS
        if len(active):
            offered = ~self._near_active(dets[free], active, p.lost_gate_m)
            free, d2 = free[offered], d2[offered]
            if len(free) == 0:
                return _EMPTY_PAIRS
        pairs = match_within_gates(np.sqrt(d2), gates)
        if len(pairs) == 0:
            return _EMPTY_PAIRS
        pairs[:, 0] = free[pairs[:, 0]]
        pairs[:, 1] = lost[pairs[:, 1]]
        return pairs

    def _update(self, ti: np.ndarray, md: np.ndarray, ms: np.ndarray, t: float) -> None:
        """Correct tracks ``ti`` with their matched detections ``md (K, 7)`` of scores ``ms (K,)`` at time ``t``."""
        p = self.p
        z = md[:, self.meas_idx]
        yaw_k = self.yaw
        pred = self.kf.x[ti, yaw_k]
        obs = wrap_angle(z[:, yaw_k])
        turn = wrap_angle(obs - pred)
        flip = np.abs(turn) > np.pi / 2
        if np.count_nonzero(flip) > 0:
            if p.orientation_flip == "detection":
                obs = np.where(flip, obs + np.pi, obs)
            else:  # AB3DMOT: the track's predicted yaw turns by pi
                pred = np.where(flip, wrap_angle(pred + np.pi), pred)
                self.kf.x[ti, yaw_k] = pred
            turn = wrap_angle(obs - pred)
        z[:, yaw_k] = pred + turn  # innovation within [-pi/2, pi/2]
        self.kf.update(ti, z, None if self._s_inv is None else self._s_inv[ti])
        meta = self.meta[ti]  # one gather and one scatter instead of one of each per column
        meta[:, self.HITS] += 1
        meta[:, self.TSU] = 0
        if p.confirm_score is not None:
            meta[:, self.CONF] |= ms >= p.confirm_score
        self.meta[ti] = meta
        self.extra[ti, self.SCORE] = ms
        self.extra[ti, self.T_UPDATE] = t
        if self.is_2d:
            self.extra[ti, 1:3] += (md[:, [2, 5]] - self.extra[ti, 1:3]) / meta[:, 1:2]

    def _birth(self, nd: np.ndarray, ns: np.ndarray, t: float, next_id: int) -> int:
        """Start one tentative track per detection ``nd (n, 7)``; returns the next free id."""
        n_new = len(nd)
        self.kf.initiate(nd[:, self.meas_idx])
        meta = np.zeros((n_new, 5), np.int64)
        meta[:, self.ID] = np.arange(next_id, next_id + n_new)
        meta[:, self.HITS] = 1
        if self.p.confirm_score is not None:
            meta[:, self.CONF] = ns >= self.p.confirm_score
        extra = np.empty((n_new, 4))
        extra[:, self.SCORE] = ns
        extra[:, self.ZMEAN:self.HMEAN + 1] = nd[:, 2:6:3]  # z, h
        extra[:, self.T_UPDATE] = t
        T = len(self.meta)
        self.meta = np.concatenate([self.meta, meta]) if T else meta
        self.extra = np.concatenate([self.extra, extra]) if T else extra
        return next_id + n_new

    # ------------------------------------------------------------------------------- reporting and death
    def report_mask(self, frame_count: int, elapsed: float) -> np.ndarray:
        """Tracks to report: active (not lost), and confirmed (``n_init`` hits or a score >= ``confirm_score``)
        unless the tracker is in its warm-up: its first ``n_init`` sweeps (AB3DMOT's rule), in time the first
        ``(n_init - 1) * dt_nominal`` seconds (``elapsed`` since the start or the last gap reset) -- the same
        sweeps at the nominal rate, and no longer when sweeps are dropped. Call after :meth:`step`."""
        p = self.p
        ok = ~self._lost
        warm = frame_count <= p.n_init and elapsed <= (p.n_init - 1) * p.dt_nominal + _TIME_TOL
        if not warm and p.n_init > 1:  # every track has a hit (its birth)
            ok &= (self.meta[:, self.HITS] >= p.n_init) | (self.meta[:, self.CONF] > 0)
        return ok

    def remove_dead(self, t: float) -> None:
        """Delete the tracks that missed ``n_term`` consecutive steps and, with a lost pool, whose last match is
        more than ``lost_max_age_s`` seconds before ``t`` (the step's time). Call after :meth:`step`."""
        dead = self._lost
        if np.count_nonzero(dead) == 0:
            return
        if self.p.lost_max_age_s > 0:
            dead = dead & (t - self.extra[:, self.T_UPDATE] > self.p.lost_max_age_s)
            if np.count_nonzero(dead) == 0:
                return
        alive = ~dead
        self.kf.keep(alive)
        self.meta, self.extra, self._lost = self.meta[alive], self.extra[alive], self._lost[alive]
