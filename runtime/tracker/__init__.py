"""AB3DMOT 3D multi-object tracker (Weng et al., IROS 2020), vectorised, numpy/scipy only.

One :meth:`Tracker.step` per sweep, as in AB3DMOT: **predict** every track with the constant-velocity Kalman
filter (:mod:`runtime.kalman`) over the real time since the previous step, **associate** detections with the
predicted boxes (3D/BEV IoU, 3D/BEV GIoU or negative centre distance as similarity; Hungarian or greedy
matching; matches below the threshold rejected), **update** the matched tracks (after the orientation
correction), give **birth** to a tentative track for every unmatched detection, report the confirmed tracks and
let the tracks that missed ``n_term`` consecutive steps **die**.

Frames and units: boxes are ``(x, y, z, l, w, h, yaw)`` in the frame the detections come in (LiDAR frame of
:mod:`runtime.boxes`, or a world frame when the caller compensates ego-motion), metres and radians; timestamps
in seconds; velocities in m/s in the same frame.

Reporting follows AB3DMOT's ``min_hits`` / ``max_age`` logic: a track is reported while
``time_since_update < n_term`` and ``hits >= n_init`` (``hits`` counts matched steps, the birth detection
included), or at any hit count during the first ``n_init`` steps of the tracker. A reported track that was not
matched in this step carries its predicted box (AB3DMOT does the same). The reported ``confidence`` is the score
of the last detection matched to the track (AB3DMOT carries the detection's info the same way).

Options beyond AB3DMOT (each off in the ``thesis`` and ``ab3dmot`` presets, see docs/tracker.md): Mahalanobis
association (``metric: mahalanobis_3d``), two-stage association of high- and low-score detections
(``two_stage_score``), score-aware confirmation (``confirm_score``) and birth (``birth_score``), a lost-track pool
with recovery (``lost_max_age_s``), and Kalman noise from config (``noise_p0 / noise_q / noise_r``, e.g. fitted by
``python -m evaluation.fit_tracker_noise``).

Modules: :mod:`.params` (parameters and presets), :mod:`.association` (similarities, matchers; the overlaps are
:func:`runtime.iou.pair_overlap`'s, the project's one rotated-overlap implementation), :mod:`.tracks` (one class's tracks and their life cycle), this one (the
multi-class :class:`Tracker`).

Per-class tracking: ``Tracker`` takes one :class:`TrackerParams` for every class or a mapping
``class -> TrackerParams`` (key :data:`ANY_CLASS` for classes not listed); each class is tracked on its own, ids
are unique over all classes.
"""
from __future__ import annotations

import logging
import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..boxes import as_boxes
from ..kalman import KalmanNoise
from ..ratelimit import RateLimitedLog
from .association import mahalanobis, match, match_two_stage, match_within_gates, similarity
from .params import ANY_CLASS, MATCHERS, METRICS, MODES, ORIENTATION_FLIPS, TrackerParams, params_from_config
from .tracks import ClassTracks

__all__ = [
    "ANY_CLASS",
    "METRICS",
    "MATCHERS",
    "MODES",
    "ORIENTATION_FLIPS",
    "TRACK_DTYPE",
    "TrackerParams",
    "params_from_config",
    "similarity",
    "mahalanobis",
    "match",
    "match_two_stage",
    "match_within_gates",
    "Tracker",
]

log = logging.getLogger(__name__)

#: One reported track. ``box`` (x, y, z, l, w, h, yaw) in m / rad, ``velocity`` (vx, vy, vz) in m/s (vz = 0 in
#: 2D mode), ``confidence`` the score of the last matched detection, ``hits`` matched steps (birth included),
#: ``age`` steps since birth (0 in the birth step), ``time_since_update`` steps since the last match (0: matched
#: in this step).
TRACK_DTYPE = np.dtype([
    ("id", np.int64),
    ("class_name", "U32"),
    ("box", np.float64, (7,)),
    ("velocity", np.float64, (3,)),
    ("confidence", np.float64),
    ("hits", np.int64),
    ("age", np.int64),
    ("time_since_update", np.int64),
])

_NO_DETECTIONS = np.zeros(0, dtype=np.int64)


class Tracker:
    """AB3DMOT multi-object tracker over timestamped sweeps (see the module docstring).

    Args:
        params: one :class:`TrackerParams` for every class, or ``{class: TrackerParams}`` (``ANY_CLASS`` for the
            classes not listed; without it, detections of unlisted classes are dropped with a warning).
        noise: optional custom Kalman noise per class key (same keys as ``params``), overriding the preset
            named by ``params.kalman``.
        first_id: the first track id handed out.
    """

    def __init__(self, params: TrackerParams | Mapping[str, TrackerParams],
                 noise: Mapping[str, KalmanNoise] | None = None, first_id: int = 0) -> None:
        self.params: dict[str, TrackerParams] = (
            {ANY_CLASS: params} if isinstance(params, TrackerParams) else {str(k): v for k, v in params.items()})
        for k, v in self.params.items():
            if not isinstance(v, TrackerParams):
                raise TypeError(f"params[{k!r}]: expected TrackerParams, got {type(v).__name__}")
        self.noise = dict(noise or {})
        self.first_id = int(first_id)
        self.reset()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], **kwargs: Any) -> "Tracker":
        """From ``runtime.tracker`` as a dict (``dataclasses.asdict(TrackerConfig)``), ``per_class`` included."""
        return cls(params_from_config(cfg), **kwargs)

    def reset(self) -> None:
        """Forget every track and the time; ids restart at ``first_id``."""
        self._classes: dict[str, ClassTracks] = {}
        self._reset_gap_s = min(p.reset_gap_s for p in self.params.values())  # s, the shortest of the classes
        self._next_id = self.first_id
        self.frame_count = 0
        self._t_start: float | None = None  # time of the first sweep since the start or the last gap reset
        self.last_timestamp: float | None = None
        self._last_output = np.zeros(0, TRACK_DTYPE)
        self._warned: set[str] = set()
        self._warn = RateLimitedLog(log)

    @property
    def num_tracks(self) -> int:
        """Live tracks (tentative and confirmed) over all classes."""
        return sum(len(c) for c in self._classes.values())

    def _params_for(self, name: str) -> TrackerParams | None:
        return self.params.get(name, self.params.get(ANY_CLASS))

    def step(self, boxes: np.ndarray, scores: np.ndarray, timestamp: float,
             classes: Sequence[str] | np.ndarray | None = None, include_lost: bool = False) -> np.ndarray:
        """Track one sweep.

        Args:
            boxes: ``(N, 7)`` detections ``(x, y, z, l, w, h, yaw)`` (m, rad) in the tracking frame.
            scores: ``(N,)`` detection confidences.
            timestamp: time of the sweep (s). Steps must come in time order: a timestamp before the previous one
                is ignored with a warning (tracks unchanged, the previous output is returned again); an equal one
                is a step with ``dt = 0`` (nothing predicted).
            classes: ``(N,)`` class names, or None (every detection is of class ``ANY_CLASS``).
            include_lost: also return the tracks of the lost pool (their ``time_since_update`` >= ``n_term``).
        Returns:
            The reported tracks, a structured array of :data:`TRACK_DTYPE` sorted by id.
        """
        t = float(timestamp)
        if not math.isfinite(t):
            raise ValueError(f"timestamp={timestamp!r}: must be finite (seconds)")
        b, s, cls_arr = self._inputs(boxes, scores, classes)
        if self.last_timestamp is not None and t < self.last_timestamp:
            self._warn.log("timestamp_backwards", "tracker: timestamp %.6f s is before the previous one (%.6f s): "
                           "sweep ignored, tracks kept", t, self.last_timestamp)
            return self._last_output.copy()
        dt = 0.0 if self.last_timestamp is None else t - self.last_timestamp
        gap = self._reset_gap_s
        if gap > 0 and dt > gap and self._classes:
            self._warn.log("gap_reset", "tracker: %.3g s since the previous sweep (more than reset_gap_s = %g s): "
                           "every track dropped, ids continue; as after a start, the next n_init sweeps report "
                           "every track", dt, gap)
            self._classes = {}
            self.frame_count = 0
            self._t_start = None
        self.last_timestamp = t
        self.frame_count += 1
        if self._t_start is None:
            self._t_start = t

        if len(b) and not math.isfinite(float(b.sum()) + float(s.sum())):  # one check for the usual all-finite case
            finite = np.isfinite(b).all(axis=1) & np.isfinite(s)
            if not finite.all():
                self._warn.log("nonfinite", "tracker: %d detection(s) with non-finite values dropped",
                               int((~finite).sum()))
                b, s = b[finite], s[finite]
                cls_arr = None if cls_arr is None else cls_arr[finite]

        # Group detections by class; every existing class group steps (predicts, ages) even without detections.
        groups: dict[str, np.ndarray | None] = {}  # class -> detection indices (None: all of them)
        if cls_arr is None:
            if len(b):
                groups[ANY_CLASS] = None
        elif len(b):
            names, inv = np.unique(cls_arr, return_inverse=True)
            for k, name in enumerate(names.tolist()):
                groups[name] = (inv == k).nonzero()[0]
        for name in list(groups):
            if name not in self._classes:
                params = self._params_for(name)
                if params is None:
                    if name not in self._warned:
                        log.warning("tracker: no parameters for class %r (and no %r entry): its detections are "
                                    "dropped", name, ANY_CLASS)
                        self._warned.add(name)
                    del groups[name]
                    continue
                self._classes[name] = ClassTracks(params, self.noise.get(name, self.noise.get(ANY_CLASS)))

        outputs = []
        names = self._classes if len(self._classes) == 1 else sorted(self._classes)
        for name in names:
            ct = self._classes[name]
            idx = groups.get(name, _NO_DETECTIONS)
            cb, cs = (b, s) if idx is None else (b[idx], s[idx])
            self._next_id = ct.step(cb, cs, dt, t, self._next_id)
            if len(ct):
                mask = ct.report_mask(self.frame_count, t - self._t_start)
                if include_lost:
                    mask |= ct.lost_mask()
                if np.count_nonzero(mask) > 0:
                    outputs.append(self._records(name, ct, mask))
                ct.remove_dead(t)
        if not outputs:
            out = np.zeros(0, TRACK_DTYPE)
        else:
            out = outputs[0] if len(outputs) == 1 else np.concatenate(outputs)
            if len(outputs) > 1:
                out = out[np.argsort(out["id"], kind="stable")]
        self._last_output = out
        return out.copy() if len(out) else out

    @staticmethod
    def _inputs(boxes: np.ndarray, scores: np.ndarray, classes: Sequence[str] | np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The step's inputs checked: boxes ``(N, 7)`` and scores ``(N,)`` as float64, classes ``(N,)`` str or
        None."""
        if isinstance(boxes, np.ndarray) and boxes.dtype == np.float64 and boxes.ndim == 2 and boxes.shape[1] == 7:
            b = boxes  # already the tracker's form (the usual case): as_boxes would return it unchanged
        else:
            b = as_boxes(boxes)
        if isinstance(scores, np.ndarray) and scores.dtype == np.float64 and scores.ndim == 1:
            s = scores
        else:
            s = np.asarray(scores, dtype=np.float64).reshape(-1)
        if len(s) != len(b):
            raise ValueError(f"scores: expected {len(b)} values, got {len(s)}")
        cls_arr = None if classes is None else np.asarray(classes, dtype=str).reshape(-1)
        if cls_arr is not None and len(cls_arr) != len(b):
            raise ValueError(f"classes: expected {len(b)} values, got {len(cls_arr)}")
        return b, s, cls_arr

    def lost_tracks(self) -> np.ndarray:
        """The tracks now in the lost pool (:data:`TRACK_DTYPE`, predicted boxes, sorted by id)."""
        recs = [self._records(n, ct, ct.lost_mask()) for n, ct in sorted(self._classes.items())]
        out = np.concatenate(recs) if recs else np.zeros(0, TRACK_DTYPE)
        return out[np.argsort(out["id"], kind="stable")]

    @staticmethod
    def _records(name: str, ct: ClassTracks, mask: np.ndarray) -> np.ndarray:
        meta = ct.meta[mask]
        rec = np.empty(len(meta), TRACK_DTYPE)
        rec["id"] = meta[:, 0]
        rec["class_name"] = name
        rec["box"] = ct.boxes(mask)
        rec["velocity"] = ct.velocities(mask)
        rec["confidence"] = ct.extra[mask, 0]
        rec["hits"] = meta[:, 1]
        rec["age"] = meta[:, 2]
        rec["time_since_update"] = meta[:, 3]
        return rec
