"""What ``python eval.py`` does: the exported pipeline over a split, frame by frame, then every metric.

1. **Sequences** (:func:`load_sequences`): ``eval.data_dir`` (a robot-format sequence folder or a folder of
   them) or the dataset's ``split`` (``kind: sim``: the simulator's split, generated when missing; ``kind:
   robot``: ``<dataset.root>/<split>``). A sequence that cannot be opened (e.g. a frame listed in the index
   whose point cloud is missing) is skipped with an error naming it, and counted.
2. **Pipeline** (:func:`run_sequences`): ``runtime.Pipeline`` built from the export's ``runtime.json`` and ONNX
   files (without ``yolo_person.onnx``: LiDAR-only) with the sequence's own rig, one ``step`` per LiDAR frame.
   Frames without camera images (the simulator renders them every k-th sweep; ``eval.camera_every``) are
   LiDAR-only input: the step runs with the camera branch off (no per-camera ``missing_image`` skip, no
   conversion latency), fused like the LiDAR-only pipeline when ``eval.camera_gap_lidar_only``; one log line per
   run counts them. A missing or malformed image or depth image on a camera frame is still a warned, counted
   pipeline skip. Per frame it keeps: the LiDAR detector's raw boxes (at ``eval.ap_score_floor``) and those past
   ``runtime.lidar_score_threshold``, the lifted RGB-D boxes, the fused boxes, the tracks (moved back to the
   LiDAR frame with the frame's pose), the per-camera 2D boxes, the latency of every module, and the ground
   truth (``ignore`` flags and non-pedestrian classes as ignore boxes). A frame that fails to load is skipped
   and counted (it then shows up as a gap in the metrics' frame bookkeeping).
3. **Metrics** (:func:`compute_metrics`) with the project's metric modules: :mod:`evaluation.prec_recall`
   (LiDAR on every frame; RGB-D and fused on the camera frames; tracked boxes), :mod:`evaluation.detection3d`
   (AP3D / APBEV of the LiDAR detector), :mod:`evaluation.coco_eval` (2D AP on the camera images),
   :mod:`evaluation.tracking_metrics` (CLEAR MOT, sAMOTA, HOTA), latency mean / std / p95 per module.
4. **Ablation** (``eval.ablation``, :mod:`evaluation.ablation`): fusion and tracking re-run on the cached
   detector outputs per row (no ONNX re-run).
5. ``metrics.json``, ``report.md`` (:mod:`evaluation.report`) and PNG figures (:mod:`evaluation.figures`) in
   ``eval.out_dir``; a short summary table is logged.

Keys of ``metrics.json`` (stable): ``meta``, ``input`` (sequences, frames, skips), ``detection`` (``lidar``,
``rgbd``, ``fused``, ``tracks``: :class:`evaluation.prec_recall.PrecisionRecallReport` dicts),
``ap_lidar`` (:func:`evaluation.detection3d.evaluate_detections` keys), ``coco_2d``, ``tracking``
(:class:`evaluation.tracking_metrics.TrackingReport` dict without the sweep), ``latency_ms``, ``ablation``.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from evaluation._frames import nan_to_none
from runtime.onnx_meta import KIND_TANET, KIND_YOLO, model_files, session_kwargs
from runtime.config import RuntimeConfigError, load_runtime_config
from evaluation.ablation import (AblationRow, CachedFrame, ReplayFrame, default_rows, lidar_only_fusion, replay,
                                 tracks_to_lidar)

__all__ = ["FrameResult", "SequenceResult", "EvalInputError", "load_sequences", "load_pipeline_parts",
           "ground_truth_3d",
           "run_sequences", "compute_metrics", "ablation_metrics", "preset_overrides", "run_eval", "THESIS", "MODULES"]

log = logging.getLogger(__name__)

POSITIVE = "Pedestrian"
#: Reference numbers of the thesis (LiDAR P/R at RoI +-10 m; latency on an RTX 2070 laptop, AC power).
THESIS: Dict[str, Any] = {
    "lidar_pr": {"iou0.50/roi10": {"precision": 0.7287, "recall": 0.6059},
                 "iou0.25/roi10": {"precision": 0.8846, "recall": 0.7355}},
    "latency_ms": {"det3d": 35.3, "det2d": 68.7, "conversion": 1.2, "fusion_tracking": 3.97},
    "latency_device": "RTX 2070 laptop GPU, AC power",
}
#: Latency rows of the report (the pipeline's modules plus fusion + tracking summed per step).
MODULES = ("det3d", "det2d", "conversion", "fusion", "tracking", "fusion_tracking", "total")


class EvalInputError(ValueError):
    """Nothing to evaluate (no sequence, no export); the message says what is missing."""


# ----------------------------------------------------------------------------------------------- records
@dataclass
class FrameResult:
    """Everything kept of one evaluated frame (boxes ``(N, 7)`` LiDAR frame; 2D boxes ``x1, y1, x2, y2`` px)."""

    index: int
    frame_id: str
    timestamp: float
    pose: np.ndarray
    camera_input: bool
    gt_boxes: np.ndarray
    gt_ignore: np.ndarray
    gt_ids: np.ndarray
    lidar_raw: Optional[Tuple[np.ndarray, np.ndarray]]
    lidar: Tuple[np.ndarray, np.ndarray]
    rgbd: Optional[Tuple[np.ndarray, np.ndarray]]
    fused: Tuple[np.ndarray, np.ndarray]
    tracks: Tuple[np.ndarray, np.ndarray, np.ndarray]
    det2d: Dict[int, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    gt2d: Dict[int, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    latency_ms: Dict[str, float] = field(default_factory=dict)
    #: ``(N, 5)`` world-frame ``id, x, y, vx, vy`` of the tracks (for the trajectory figure).
    tracks_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))

    def cached(self) -> CachedFrame:
        lb, ls = self.lidar_raw if self.lidar_raw is not None else (None, None)
        cb, cs = self.rgbd if self.rgbd is not None else (None, None)
        return CachedFrame(self.index, self.timestamp, self.pose, self.camera_input, lb, ls, cb, cs)


@dataclass
class SequenceResult:
    """One sequence's frames, the camera sizes (for COCO), whether it is labelled, and the pipeline's skips."""

    name: str
    frames: List[FrameResult]
    camera_sizes: List[Tuple[int, int]]
    camera_names: List[str]
    labelled: bool
    skips: Dict[str, int] = field(default_factory=dict)
    failed_frames: List[str] = field(default_factory=list)
    bev: Optional[Dict[str, Any]] = None  # the frame drawn by figures.bev_frame (points subsampled)


# --------------------------------------------------------------------------------------------- sequences
def _sequence_dirs(folder: Path) -> List[Path]:
    from datasets.robot_format import list_sequences

    if (folder / "meta.json").is_file():
        return [folder]
    if not folder.is_dir():
        raise EvalInputError(f"eval.data_dir={str(folder)!r}: no such folder")
    names = list_sequences(folder)
    if not names:
        raise EvalInputError(f"{folder}: no robot-format sequence (no sub-folder with a meta.json)")
    return [folder / n for n in names]


def load_sequences(conf: Any) -> Tuple[List[Any], List[Dict[str, str]]]:
    """Readers of the sequences to evaluate and the skipped ones (``{"sequence", "error"}``).

    Raises:
        EvalInputError: no sequence at all (the message names where it looked).
    """
    from datasets.robot_format import RobotFormatError, RobotSequence
    from configs.schema import DatasetKind

    ev, split = conf.eval, str(conf.split)
    if ev.data_dir:
        dirs = _sequence_dirs(Path(ev.data_dir))
    elif conf.dataset.kind == DatasetKind.sim:
        from datasets.sim.generate import sequence_specs, split_root, generate_split, is_split_complete

        sim = conf.dataset.simulator_config()
        if split not in sim.generation.splits:
            raise EvalInputError(f"split={split!r}: the simulator config has no such split "
                                 f"(configured: {sorted(sim.generation.splits)})")
        if not is_split_complete(sim, split):
            log.info("simulated split %s not generated yet: generating %s", split, split_root(sim, split))
            generate_split(sim, split)
        dirs = [split_root(sim, split) / s.name for s in sequence_specs(sim, split)]
    elif conf.dataset.kind == DatasetKind.robot:
        dirs = _sequence_dirs(Path(conf.dataset.root) / split)
    else:
        raise EvalInputError(f"dataset.kind={conf.dataset.kind}: eval.py evaluates sequences (kind sim or robot); "
                             "set eval.data_dir to a robot-format folder")
    if ev.sequences:
        wanted = set(ev.sequences)
        unknown = sorted(wanted - {d.name for d in dirs})
        if unknown:
            raise EvalInputError(f"eval.sequences: {unknown} not found (have {[d.name for d in dirs]})")
        dirs = [d for d in dirs if d.name in wanted]
    seqs, skipped = [], []
    for d in dirs:
        try:
            seqs.append(RobotSequence(d))
        except (RobotFormatError, OSError) as exc:
            log.error("sequence %s skipped: %s", d.name, exc)
            skipped.append({"sequence": d.name, "error": str(exc)})
    if not seqs:
        raise EvalInputError("no sequence to evaluate" + (f" ({len(skipped)} could not be read: "
                                                           f"{skipped[0]['error']})" if skipped else ""))
    return seqs, skipped


# ---------------------------------------------------------------------------------------------- pipeline
class _Recorder:
    """Wraps a detector callable and keeps its last input and output (the pipeline thresholds after it)."""

    def __init__(self, det: Any) -> None:
        self.det = det
        self.last: Optional[Tuple[Any, Any]] = None

    def __call__(self, x: Any) -> Any:
        out = self.det(x)
        self.last = (x, out)
        return out


def load_pipeline_parts(export_dir: str | Path, onnx_threads: int = 0, score_floor: float = -1.0,
                        variant: str = "") -> Tuple[Dict[str, Any], Any, Any]:
    """``(runtime.json dict, Detector3D or None, Detector2D or None)`` of an export.

    ``score_floor`` >= 0 lowers the detectors' own score thresholds to it (never raises them). ``variant``
    (``fp32`` / ``int8`` / ``fp16``) picks the model files of both detectors; empty: ``runtime.onnx.variant_*``.
    The returned config has ``runtime.pipeline.camera_mode`` set to ``sync``: evaluation runs every frame's
    cameras in its own step, whatever the robot uses.

    Raises:
        EvalInputError: no ``runtime.json`` or no model at all.
    """
    d = Path(export_dir)
    rt = d / "runtime.json"
    if not rt.is_file():
        raise EvalInputError(f"{rt}: missing (run export.py first, or set eval.export_dir)")
    try:
        cfg = dataclasses.asdict(load_runtime_config(rt))  # validated; keys an older export lacks get defaults
    except RuntimeConfigError as e:
        raise EvalInputError(str(e)) from None
    onnx = dict(cfg.get("onnx") or {})
    pipe = dict(cfg.get("pipeline") or {})
    if pipe.get("camera_mode", "sync") != "sync":
        log.info("%s: runtime.pipeline.camera_mode=%s: evaluated as sync", rt, pipe["camera_mode"])
        cfg["pipeline"] = {**pipe, "camera_mode": "sync"}
    files = model_files(d, onnx, variant)
    for kind, key in ((KIND_TANET, "variant_lidar"), (KIND_YOLO, "variant_camera")):
        v = variant or onnx.get(key, "fp32")
        if v != "fp32" and not files[kind].is_file():  # a variant asked for but not exported
            raise EvalInputError(f"{files[kind]}: missing (`export.py export.quantize={v}` writes it)")
    tanet_file, yolo_file = files[KIND_TANET], files[KIND_YOLO]
    det3d = det2d = None
    if tanet_file.is_file() and pipe.get("enable_lidar", True):
        from runtime.detector3d import Detector3D

        det3d = Detector3D.from_onnx(tanet_file, **session_kwargs(onnx, KIND_TANET, onnx_threads))
        if 0.0 <= score_floor < det3d.params.score_threshold:
            det3d.params = dataclasses.replace(det3d.params, score_threshold=float(score_floor))
    if yolo_file.is_file() and pipe.get("enable_camera", True):
        from runtime.detector2d import Detector2D

        det2d = Detector2D.from_onnx(yolo_file, **session_kwargs(onnx, KIND_YOLO, onnx_threads))
        if 0.0 <= score_floor < det2d.params.conf_threshold:
            det2d.params = dataclasses.replace(det2d.params, conf_threshold=float(score_floor))
    if det3d is None and det2d is None:
        raise EvalInputError(f"{d}: neither tanet_ped.onnx nor yolo_person.onnx (or both branches disabled in "
                             "runtime.json)")
    if det3d is None:
        log.warning("%s: no tanet_ped.onnx: camera-only evaluation", d)
    if det2d is None:
        log.warning("%s: no yolo_person.onnx: LiDAR-only evaluation (no RGB-D, fused = LiDAR, no 2D AP)", d)
    return cfg, det3d, det2d


def ground_truth_3d(sample: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(boxes, ignore, ids)``: non-pedestrian classes are ignore boxes; ids unique per frame (unknown -> negative)."""
    b = sample.boxes
    boxes = np.asarray(b.boxes, np.float64).reshape(-1, 7)
    ignore = np.asarray(b.ignore, bool) | (np.asarray(b.classes, dtype=object) != POSITIVE)
    ids = np.asarray(b.track_ids, np.int64).copy()
    bad = (ids < 0) | (np.unique(ids, return_counts=True)[1][np.unique(ids, return_inverse=True)[1]] > 1)
    ids[bad] = -1 - np.arange(int(bad.sum()))  # unknown / repeated ids: unique negatives (cannot be tracked)
    return boxes, ignore, ids


def _gt2d(cam: Any) -> Tuple[np.ndarray, np.ndarray]:
    b = cam.boxes2d
    boxes = np.asarray(b.boxes, np.float64).reshape(-1, 4)
    ign = np.asarray(b.ignore, bool) | (np.asarray(b.classes, dtype=object) != POSITIVE)
    return boxes[~ign], boxes[ign]


def _camera_frame(sample: Any, i: int, camera_every: int) -> bool:
    """Whether frame ``i`` is a camera frame: some camera has an image and a depth image (and ``i % k == 0``)."""
    if camera_every > 0 and i % camera_every:
        return False
    return any(c.image is not None and c.depth_mm is not None for c in sample.cameras)


def run_sequences(seqs: Sequence[Any], runtime_cfg: Mapping[str, Any], det3d: Any, det2d: Any, *,
                  max_frames: int = 0, camera_every: int = 0, camera_gap_lidar_only: bool = True,
                  bev_points: int = 20000) -> List[SequenceResult]:
    """Run the pipeline over every sequence and keep the per-frame results (see the module docstring)."""
    from runtime.pipeline import Frame, Pipeline

    rec3 = _Recorder(det3d) if det3d is not None else None
    rec2 = _Recorder(det2d) if det2d is not None else None
    out = []
    runtime_cfg = {**runtime_cfg, "pipeline": {**dict(runtime_cfg.get("pipeline") or {}),
                                               "camera_gap_lidar_only": bool(camera_gap_lidar_only)}}
    camera_branch = False
    for seq in seqs:
        pipe = Pipeline.from_config(runtime_cfg, seq.rig, rec3, rec2, enable_lidar=rec3 is not None,
                                    enable_camera=rec2 is not None)
        camera_branch = pipe.camera_on
        full_fusion = pipe.fusion
        gap_fusion = lidar_only_fusion(full_fusion) if camera_gap_lidar_only else full_fusion
        n = len(seq) if max_frames <= 0 else min(len(seq), max_frames)
        res = SequenceResult(seq.name, [], [(c.width, c.height) for c in seq.rig.cameras], seq.rig.names,
                             bool(seq.labelled))
        if not seq.labelled:
            log.warning("sequence %s has no labels (no label_3d/): its frames are run but not scored", seq.name)
        best_bev = -1
        t0 = time.perf_counter()
        with pipe:
            for i in range(n):
                try:
                    sample = seq[i]
                except Exception as exc:  # a corrupt frame file: skip the frame, keep the sequence
                    log.error("%s frame %d (%s) skipped: %s", seq.name, i, seq.frame_ids[i], exc)
                    res.failed_frames.append(seq.frame_ids[i])
                    continue
                cam = camera_branch and _camera_frame(sample, i, camera_every)
                frame = Frame.from_sample(sample)
                if not cam:
                    frame.images = frame.depths = None  # LiDAR-only input
                pipe.fusion = full_fusion if cam else gap_fusion
                if rec3 is not None:
                    rec3.last = None
                if rec2 is not None:
                    rec2.last = None
                # A frame without camera input is a planned gap, not bad input: it runs the LiDAR-only pipeline
                # (camera branch off for this step), so no camera is warned about or counted as skipped.
                pipe.camera_on = cam
                try:
                    tracks = pipe.step(frame)
                finally:
                    pipe.camera_on = camera_branch
                last = pipe.last
                if last is None:  # frame ignored (timestamp backwards): counted in pipe.skips
                    continue
                lidar_raw = None
                if rec3 is not None:
                    lidar_raw = (np.zeros((0, 7)), np.zeros(0))
                    if rec3.last is not None:
                        b, s = rec3.last[1]
                        lidar_raw = (np.asarray(b, np.float64).reshape(-1, 7), np.asarray(s, np.float64).reshape(-1))
                det2d_out: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}
                if rec2 is not None and rec2.last is not None and frame.images is not None:
                    imgs, outs = rec2.last
                    ids = {id(im): k for k, im in enumerate(frame.images) if im is not None}
                    for im, (b, s) in zip(imgs, outs):
                        if id(im) in ids:
                            det2d_out[ids[id(im)]] = (np.asarray(b, np.float64).reshape(-1, 4),
                                                      np.asarray(s, np.float64).reshape(-1))
                gb, gi, gid = ground_truth_3d(sample)
                gt2d = {k: _gt2d(c) for k, c in enumerate(sample.cameras) if cam and c.image is not None}
                conv = last.conversion
                lat = dict(last.latency_ms)
                if "fusion" in lat and "tracking" in lat:
                    lat["fusion_tracking"] = lat["fusion"] + lat["tracking"]
                fr = FrameResult(
                    index=i, frame_id=sample.frame_id, timestamp=float(sample.timestamp),
                    pose=np.asarray(sample.T_world_from_lidar, np.float64), camera_input=bool(cam),
                    gt_boxes=gb, gt_ignore=gi, gt_ids=gid, lidar_raw=lidar_raw,
                    lidar=(np.asarray(last.lidar_boxes, np.float64), np.asarray(last.lidar_scores, np.float64)),
                    rgbd=None if conv is None else (np.asarray(conv.boxes, np.float64),
                                                    np.asarray(conv.scores, np.float64)),
                    fused=(np.asarray(last.fusion.boxes, np.float64), np.asarray(last.fusion.scores, np.float64)),
                    tracks=tracks_to_lidar(tracks, sample.T_world_from_lidar), det2d=det2d_out, gt2d=gt2d,
                    latency_ms=lat,
                    tracks_world=np.column_stack([tracks["id"], tracks["box"][:, :2], tracks["velocity"][:, :2]])
                    if len(tracks) else np.zeros((0, 5)))
                res.frames.append(fr)
                n_gt = int((~gi).sum())
                if cam and n_gt > best_bev and not out:  # the BEV figure: first sequence, most people
                    best_bev = n_gt
                    pts = np.asarray(sample.points)[:, :3]
                    if len(pts) > bev_points:
                        pts = pts[np.random.default_rng(0).choice(len(pts), bev_points, replace=False)]
                    res.bev = {"points": pts, "frame": len(res.frames) - 1, "frame_id": sample.frame_id}
            res.skips = dict(pipe.skips)
        log.info("%s: %d frames in %.1f s (%d camera frames), skips %s", seq.name, len(res.frames),
                 time.perf_counter() - t0, sum(f.camera_input for f in res.frames), res.skips or "none")
        out.append(res)
    _log_lidar_only_frames(out, camera_branch, camera_every, camera_gap_lidar_only)
    return out


def _log_lidar_only_frames(results: Sequence[SequenceResult], camera_branch: bool, camera_every: int,
                           camera_gap_lidar_only: bool) -> int:
    """Log one line for the run: how many evaluated frames had no camera input (while the camera branch is on).

    Returns that number (0: nothing is logged)."""
    total = sum(len(r.frames) for r in results)
    n = sum(not f.camera_input for r in results for f in r.frames) if camera_branch else 0
    if n:
        why = "no camera images" + (f", or not a multiple of eval.camera_every={camera_every}" if camera_every > 0
                                    else "")
        rules = ("LiDAR-only fusion rules" if camera_gap_lidar_only
                 else "runtime lidar_range kept: eval.camera_gap_lidar_only=false")
        log.info("%d of %d frames had no camera input (%s): LiDAR-only input; fused = LiDAR there (%s)", n, total,
                 why, rules)
    return n


# ----------------------------------------------------------------------------------------------- metrics
def _merge_pr(per_seq: Sequence[Tuple[Dict[int, Any], Dict[int, Any]]], name: str,
              dense: bool = False) -> Optional[Dict[str, Any]]:
    """:func:`evaluation.prec_recall.evaluate_precision_recall` per sequence, counts summed over the sequences.

    ``dense``: renumber the frames ``0 .. n-1`` first (a subset such as the camera frames is no gap)."""
    from evaluation.prec_recall import evaluate_precision_recall

    total = None
    book: Counter = Counter()
    for k, (g, p) in enumerate(per_seq):
        if not g:
            continue
        if dense:
            ren = {f: i for i, f in enumerate(sorted(g))}
            g, p = {ren[f]: v for f, v in g.items()}, {ren.get(f, -1 - f): v for f, v in p.items()}
        rep = evaluate_precision_recall(g, p, name=f"{name} [{k}]")
        book.update(rep.alignment.to_dict())
        if total is None:
            total = rep
            continue
        for key, cell in rep.results.items():
            t = total.results[key]
            t.overall.add(**{f: getattr(cell.overall, f) for f in ("tp", "fp", "fn", "num_gt", "ignored")})
            for b, c in cell.by_range.items():
                t.by_range[b].add(**{f: getattr(c, f) for f in ("tp", "fp", "fn", "num_gt", "ignored")})
    if total is None:
        return None
    return {"results": {k: v.to_dict() for k, v in total.results.items()}, **dict(book)}


def _labelled(results: Sequence[SequenceResult]) -> List[SequenceResult]:
    return [r for r in results if r.labelled and r.frames]


def _gt(fr: FrameResult) -> Dict[str, np.ndarray]:
    return {"boxes": fr.gt_boxes, "ignore": fr.gt_ignore}


def _det(boxes_scores: Tuple[np.ndarray, ...]) -> Dict[str, np.ndarray]:
    return {"boxes": boxes_scores[0], "scores": boxes_scores[-1]}


def detection_pr(results: Sequence[SequenceResult], get: Any, camera_frames: bool, name: str
                 ) -> Optional[Dict[str, Any]]:
    """P/R of the boxes ``get(frame)`` over the labelled sequences (camera frames only when asked)."""
    per_seq = []
    for r in _labelled(results):
        frames = [f for f in r.frames if f.camera_input or not camera_frames]
        per_seq.append(({f.index: _gt(f) for f in frames}, {f.index: _det(get(f)) for f in frames}))
    return _merge_pr(per_seq, name, dense=camera_frames)


def _tracking(seq_frames: Mapping[str, Tuple[Dict[int, Any], Dict[int, Any]]]) -> Optional[Dict[str, Any]]:
    from evaluation.tracking_metrics import FrameTracks, evaluate_tracking

    if not seq_frames:
        return None
    seqs = {}
    for name, (gt, pred) in seq_frames.items():
        seqs[name] = ({f: FrameTracks.create(ids=g["ids"], boxes=g["boxes"], ignore=g["ignore"]) for f, g in gt.items()},
                      {f: FrameTracks.create(ids=p[0], boxes=p[1], scores=p[2]) for f, p in pred.items()})
    rep = evaluate_tracking(seqs, similarity="iou_3d", threshold=0.25).to_dict()
    rep.pop("sweep", None)
    return rep


def tracking_metrics(results: Sequence[SequenceResult],
                     tracks: Optional[Mapping[str, Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray]]]] = None
                     ) -> Optional[Dict[str, Any]]:
    """CLEAR MOT / sAMOTA / HOTA (3D IoU 0.25) of the pipeline's tracks (or of ``tracks[seq]`` per frame)."""
    seq_frames = {}
    for r in _labelled(results):
        tr = [f.tracks for f in r.frames] if tracks is None else tracks[r.name]
        seq_frames[r.name] = ({f.index: {"ids": f.gt_ids, "boxes": f.gt_boxes, "ignore": f.gt_ignore}
                               for f in r.frames}, {f.index: t for f, t in zip(r.frames, tr)})
    return _tracking(seq_frames)


def coco_2d(results: Sequence[SequenceResult]) -> Optional[Dict[str, Any]]:
    """COCO AP of the per-camera 2D detections on the camera frames (``None`` when there is none)."""
    from evaluation.coco_eval import coco_ground_truth, detections_to_results, evaluate_coco

    images, boxes, ignore, ids, dets = [], [], [], [], []
    for r in _labelled(results):
        for f in r.frames:
            for k, (pos, ign) in f.gt2d.items():
                if k not in f.det2d:
                    continue  # the camera was skipped by the pipeline (no depth, bad image): not scored
                img_id = len(images) + 1
                w, h = r.camera_sizes[k]
                images.append({"id": img_id, "width": w, "height": h,
                               "file_name": f"{r.name}/{r.camera_names[k]}/{f.frame_id}"})
                boxes.append(pos)
                ignore.append(ign)
                b, s = f.det2d[k]
                ids.append(img_id)
                dets.append(np.column_stack([b[:, :2], b[:, 2:] - b[:, :2], s]) if len(b) else np.zeros((0, 5)))
    if not images:
        return None
    gt = coco_ground_truth(images, boxes, ignore)
    out = evaluate_coco(gt, detections_to_results(ids, dets))
    out["images"] = len(images)
    out["gt_boxes"] = int(sum(len(b) for b in boxes))
    out["detections"] = int(sum(len(d) for d in dets))
    return out


def ap_lidar(results: Sequence[SequenceResult], score_threshold: float) -> Optional[Dict[str, float]]:
    from evaluation.detection3d import evaluate_detections

    frames = [f for r in _labelled(results) for f in r.frames if f.lidar_raw is not None]
    if not frames:
        return None
    return evaluate_detections([_det(f.lidar_raw) for f in frames], [_gt(f) for f in frames],
                               score_threshold=score_threshold)


def latency(results: Sequence[SequenceResult]) -> Dict[str, Dict[str, float]]:
    """Per module ``mean``, ``std``, ``p50``, ``p95`` (ms) and ``n`` over every step that ran it."""
    vals: Dict[str, List[float]] = {}
    for r in results:
        for f in r.frames:
            for m, v in f.latency_ms.items():
                vals.setdefault(m, []).append(v)
    out = {}
    for m in MODULES:
        if vals.get(m):
            a = np.asarray(vals[m], np.float64)
            out[m] = {"mean": float(a.mean()), "std": float(a.std()), "p50": float(np.median(a)),
                      "p95": float(np.percentile(a, 95)), "n": int(a.size)}
    return out


def _row_summary(det: Optional[Dict[str, Any]], key: str) -> Dict[str, Any]:
    if det is None or key not in det["results"]:
        return {"precision": None, "recall": None}
    c = det["results"][key]
    return {"precision": c["precision"], "recall": c["recall"], "tp": c["tp"], "fp": c["fp"], "fn": c["fn"]}


def ablation_metrics(results: Sequence[SequenceResult], runtime_cfg: Mapping[str, Any],
                     rows: Optional[Sequence[AblationRow]] = None, camera_gap_lidar_only: bool = True,
                     with_tracking: bool = True) -> List[Dict[str, Any]]:
    """Per row: detection P/R (IoU 0.25 / 0.50, RoI 10 m and 5 m) of the fused boxes on the camera frames (every
    frame when there is none, e.g. LiDAR-only) and tracking metrics on every frame, from the cached outputs."""
    rows = default_rows() if rows is None else rows
    lab = _labelled(results)
    any_cam = any(f.camera_input for r in lab for f in r.frames)
    out = []
    for row in rows:
        t0 = time.perf_counter()
        rep: Dict[str, List[ReplayFrame]] = {r.name: replay([f.cached() for f in r.frames], runtime_cfg, row,
                                                            camera_gap_lidar_only) for r in lab}
        per_seq, per_seq_tr = [], []
        for r in lab:
            pairs = [(f, p) for f, p in zip(r.frames, rep[r.name]) if f.camera_input or not any_cam]
            per_seq.append(({f.index: _gt(f) for f, _ in pairs},
                            {f.index: {"boxes": p.fused_boxes, "scores": p.fused_scores} for f, p in pairs}))
            per_seq_tr.append(({f.index: _gt(f) for f in r.frames},
                               {f.index: {"boxes": p.track_boxes, "scores": p.track_scores}
                                for f, p in zip(r.frames, rep[r.name])}))
        det = _merge_pr(per_seq, f"ablation {row.name}", dense=any_cam)
        trk_pr = _merge_pr(per_seq_tr, f"ablation {row.name} tracks")
        entry: Dict[str, Any] = {"row": row.name, "group": row.group, "lidar": row.lidar, "camera": row.camera,
                                 "fusion": dict(row.fusion), "tracker": dict(row.tracker),
                                 "frames": "camera" if any_cam else "all"}
        for key in ("iou0.25/roi10", "iou0.50/roi10", "iou0.25/roi5", "iou0.50/roi5"):
            entry[key] = _row_summary(det, key)
            entry[f"tracks/{key}"] = _row_summary(trk_pr, key)
        if with_tracking:
            trk = tracking_metrics(lab, {r.name: [(p.track_ids, p.track_boxes, p.track_scores) for p in rep[r.name]]
                                         for r in lab})
            entry["tracking"] = None if trk is None else {
                "sAMOTA": trk["sAMOTA"], "AMOTA": trk["AMOTA"], "MOTA": trk["operating_point"]["mota"],
                "MOTP": trk["operating_point"]["motp"], "IDS": trk["operating_point"]["ids"],
                "FRAG": trk["operating_point"]["frag"], "HOTA": trk["hota"]["HOTA"]}
        entry["seconds"] = time.perf_counter() - t0
        out.append(entry)
    return out


def compute_metrics(results: Sequence[SequenceResult], runtime_cfg: Mapping[str, Any]) -> Dict[str, Any]:
    """The ``detection``, ``ap_lidar``, ``coco_2d``, ``tracking`` and ``latency_ms`` sections."""
    lab = _labelled(results)
    if not lab:
        log.error("no labelled frame to score (no sequence has label_3d/, or no frame was read): only latency "
                  "and counts are reported")
    has_lidar = any(f.lidar_raw is not None for r in lab for f in r.frames)
    has_cam = any(f.camera_input for r in lab for f in r.frames)
    det = {
        "lidar": detection_pr(results, lambda f: f.lidar, False, "lidar") if has_lidar else None,
        # the same LiDAR boxes scored on the camera frames only: the baseline that fusion must beat there
        "lidar_camera_frames": (detection_pr(results, lambda f: f.lidar, True, "lidar (camera frames)")
                                if has_lidar and has_cam else None),
        "rgbd": detection_pr(results, lambda f: f.rgbd, True, "rgbd") if has_cam else None,
        "fused": detection_pr(results, lambda f: f.fused, has_cam, "fused"),
        "fused_all_frames": detection_pr(results, lambda f: f.fused, False, "fused (all frames)"),
        "tracks": detection_pr(results, lambda f: (f.tracks[1], f.tracks[2]), False, "tracks"),
    }
    for k, v in det.items():
        if v is not None and v["results"]["iou0.25/roi10"]["tp"] + v["results"]["iou0.25/roi10"]["fp"] == 0:
            log.warning("detection.%s: no box at all inside the RoI (precision undefined, recall 0)", k)
    return {"detection": det, "ap_lidar": ap_lidar(results, float(runtime_cfg["lidar_score_threshold"])),
            "coco_2d": coco_2d(results) if has_cam else None, "tracking": tracking_metrics(results),
            "latency_ms": latency(results)}


# ----------------------------------------------------------------------------------------------- driver
def _input_summary(results: Sequence[SequenceResult], skipped: Sequence[Mapping[str, str]]) -> Dict[str, Any]:
    skips: Counter = Counter()
    for r in results:
        skips.update(r.skips)
    return {"sequences": [r.name for r in results], "skipped_sequences": list(skipped),
            "unlabelled_sequences": [r.name for r in results if not r.labelled],
            "frames": sum(len(r.frames) for r in results),
            "camera_frames": sum(f.camera_input for r in results for f in r.frames),
            "failed_frames": {r.name: r.failed_frames for r in results if r.failed_frames},
            "gt_boxes": int(sum((~f.gt_ignore).sum() for r in results for f in r.frames)),
            "gt_ignore_boxes": int(sum(f.gt_ignore.sum() for r in results for f in r.frames)),
            "pipeline_skips": dict(skips)}


def preset_overrides(name: str) -> Dict[str, Any]:
    """``runtime.tracker`` of a tracker preset file, as ablation overrides (every field but ``per_class``)."""
    import configs

    preset = configs.tracker_preset(name)
    preset.pop("per_class", None)
    return preset


def run_eval(conf: Any) -> Dict[str, Any]:
    """``eval.py``: load, run, score, ablate, write ``metrics.json`` / ``report.md`` / figures; returns the metrics."""
    from evaluation import figures, report

    ev = conf.eval
    out_dir = Path(ev.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runtime_cfg, det3d, det2d = load_pipeline_parts(ev.export_dir, ev.onnx_threads, ev.ap_score_floor, ev.variant)
    seqs, skipped = load_sequences(conf)
    log.info("evaluating %d sequence(s) %s with the export %s (LiDAR %s, camera %s)", len(seqs),
             [s.name for s in seqs], ev.export_dir, det3d is not None, det2d is not None)
    results = run_sequences(seqs, runtime_cfg, det3d, det2d, max_frames=ev.max_frames, camera_every=ev.camera_every,
                            camera_gap_lidar_only=ev.camera_gap_lidar_only)
    metrics: Dict[str, Any] = {
        "meta": {"split": str(conf.split), "export_dir": str(ev.export_dir), "data_dir": ev.data_dir,
                 "max_frames": ev.max_frames, "camera_every": ev.camera_every,
                 "variant": ev.variant or "runtime.json",
                 "camera_gap_lidar_only": ev.camera_gap_lidar_only, "ap_score_floor": ev.ap_score_floor,
                 "lidar_score_threshold": runtime_cfg["lidar_score_threshold"],
                 "camera_score_threshold": runtime_cfg["camera_score_threshold"],
                 "branches": {"lidar": det3d is not None, "camera": det2d is not None},
                 "created": time.strftime("%Y-%m-%d %H:%M:%S")},
        "input": _input_summary(results, skipped),
    }
    metrics.update(compute_metrics(results, runtime_cfg))
    rows = default_rows() + [AblationRow(f"tracker preset {n}", tracker=preset_overrides(n), group="tracker preset")
                             for n in ev.tracker_presets]
    metrics["ablation"] = (ablation_metrics(results, runtime_cfg, rows, camera_gap_lidar_only=ev.camera_gap_lidar_only)
                           if ev.ablation and _labelled(results) else None)
    metrics["thesis"] = THESIS
    metrics = nan_to_none(_jsonable(metrics))
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
    figs = figures.write_figures(results, metrics, out_dir) if ev.figures else {}
    (out_dir / "report.md").write_text(report.render(metrics, figs))
    log.info("summary (%s):\n%s", out_dir, report.summary_table(metrics))
    return metrics


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return float("nan")
    return obj
