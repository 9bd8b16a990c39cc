"""KITTI tracking benchmark mode: run :class:`runtime.tracker.Tracker` on detection files (or read tracking
results) and score pedestrians against ``label_02`` with :mod:`evaluation.tracking_metrics`.

Ground truth follows KITTI's devkit for the pedestrian class: ``Pedestrian`` rows are counted, except those
truncated (level > 0) or occluded beyond level 2, which become ignore boxes, as do ``Person_sitting`` rows;
``DontCare`` rows are 2D ignore regions. A predicted box whose image box is at most 25 px high is dropped when
unmatched (KITTI's minimum height). Predicted image boxes are the projections of the 3D boxes into image_2
(``P2``), clipped to 1242 x 375 px (KITTI's nominal image size; the calib files do not give it).

Inputs in ``--dets`` (one ``SSSS.txt`` per sequence), told apart by their field count:
AB3DMOT / PointRCNN detections (15 fields, ``frame, type, x1, y1, x2, y2, score, h, w, l, x, y, z, ry, alpha``,
:func:`datasets.kitti.read_detections`) are tracked here with each ``--configs`` preset; KITTI tracking results
(17 / 18 fields, ``frame id type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]``) are scored as given.

Ego-motion: the tracker works in the LiDAR frame of each sweep. Sequences with an ``oxts/`` folder would need
compensation, which this mode does not do (a warning says so); the dev data has no oxts.

CLI::

    python -m evaluation.kitti_tracking --kitti-root ../shared/data/kitti_tracking_dev \
        [--dets DIR] [--sequences 0001 0010 0015] [--configs ab3dmot thesis kitti_ped] [--out results.json]

``--configs`` names tracker presets of ``configs/runtime/tracker/``. For a sweep of the tracker's parameters use
``eval.py`` in KITTI tracking mode with Hydra's multirun (docs/tracker.md, "Tuning")::

    python eval.py -m eval.kitti_tracking_root=../shared/data/kitti_tracking_dev runtime/tracker=ab3dmot \
        runtime.tracker.lost_max_age_s=0,1,2
"""
from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import time
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from configs import CONFIG_DIR, tracker_preset
from datasets.kitti import KittiObject, KittiTrackingSequence, read_detections, read_tracking_labels
from evaluation._frames import nan_to_none
from evaluation.tracking_metrics import FrameTracks, TrackingReport, evaluate_tracking
from runtime.boxes import box_corners, boxes_from_kitti_camera
from runtime.calib import KittiCalib
from runtime.tracker import Tracker, params_from_config

__all__ = ["EVALS", "TRACKER_PRESETS", "ground_truth_frames", "project_boxes", "run_tracker",
           "read_tracking_results", "evaluate_kitti_tracking", "format_table", "main"]

log = logging.getLogger(__name__)

#: (name, similarity, threshold) of the reported evaluations.
EVALS: Tuple[Tuple[str, str, float], ...] = (("3d@0.25", "iou_3d", 0.25), ("3d@0.50", "iou_3d", 0.5),
                                              ("2d@0.50", "iou_2d", 0.5))
IMAGE_SIZE = (1242.0, 375.0)
MIN_HEIGHT_PX = 25.0  # KITTI's minimum box height (px)
MAX_TRUNCATION, MAX_OCCLUSION = 0, 2  # KITTI devkit: truncation level > 0 or occlusion > 2 is ignored


#: The tracker presets of ``configs/runtime/tracker/`` (``runtime/tracker=<name>``).
TRACKER_PRESETS = tuple(sorted(p.stem for p in (CONFIG_DIR / "runtime" / "tracker").glob("*.yaml")))


def _presets(names: Sequence[str] = TRACKER_PRESETS) -> Dict[str, Any]:
    """``{name: per-class TrackerParams}`` of the preset files, composed like ``runtime/tracker=<name>``."""
    return {name: params_from_config(tracker_preset(name)) for name in names}


# ----------------------------------------------------------------------------------------- ground truth
def _camera_boxes(objs: Sequence[KittiObject], calib: KittiCalib) -> np.ndarray:
    if not objs:
        return np.zeros((0, 7))
    return boxes_from_kitti_camera(np.array([o.hwl for o in objs]), np.array([o.loc for o in objs]),
                                   np.array([o.rot_y for o in objs]), calib.T_lidar_from_rect)


def _gt_frame(objs: Sequence[KittiObject], calib: KittiCalib) -> FrameTracks:
    peds = [o for o in objs if o.type in ("Pedestrian", "Person_sitting") and o.has_valid_3d]
    ignore = [o.type == "Person_sitting" or o.truncated > MAX_TRUNCATION or o.occluded > MAX_OCCLUSION for o in peds]
    dontcare = np.array([o.bbox2d for o in objs if o.type == "DontCare"], dtype=np.float64).reshape(-1, 4)
    return FrameTracks.create(ids=[o.track_id for o in peds], boxes=_camera_boxes(peds, calib), ignore=ignore,
                              boxes2d=np.array([o.bbox2d for o in peds], dtype=np.float64).reshape(-1, 4),
                              dontcare=dontcare)


def ground_truth_frames(seq: KittiTrackingSequence) -> Dict[int, FrameTracks]:
    """``{frame: FrameTracks}`` of the pedestrian ground truth for every frame of ``seq`` (see the docstring)."""
    return {f: _gt_frame(seq.objects(f), seq.calib) for f in seq.frames}


# ------------------------------------------------------------------------------------------ predictions
def project_boxes(boxes: np.ndarray, calib: KittiCalib) -> np.ndarray:
    """3D boxes (LiDAR frame) -> image_2 boxes ``(N, 4)`` from their projected corners, clipped to the image;
    boxes with a corner behind the camera give ``(0, 0, 0, 0)``."""
    if len(boxes) == 0:
        return np.zeros((0, 4))
    corners = box_corners(boxes)
    uv, depth = calib.lidar_to_image(corners.reshape(-1, 3))
    uv, depth = uv.reshape(-1, 8, 2), depth.reshape(-1, 8)
    out = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, IMAGE_SIZE[0] - 1)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, IMAGE_SIZE[1] - 1)
    out[(depth <= 0.1).any(axis=1)] = 0.0
    return out


def _pred_frame(ids: np.ndarray, boxes: np.ndarray, scores: np.ndarray, calib: KittiCalib) -> FrameTracks:
    b2 = project_boxes(boxes, calib)
    return FrameTracks.create(ids=ids, boxes=boxes, scores=scores, boxes2d=b2,
                              ignore=(b2[:, 3] - b2[:, 1]) <= MIN_HEIGHT_PX)


def run_tracker(det_path: Path, calib: KittiCalib, params: Any, frames: Sequence[int]) -> Dict[int, FrameTracks]:
    """Track the pedestrian detections of one file over ``frames`` (10 Hz timestamps) -> ``{frame: tracks}``."""
    dets = read_detections(det_path, calib)
    if not dets:
        log.warning("%s: no detections: every frame is empty", det_path)
    extra = sorted(set(dets) - set(frames))
    if extra:
        log.warning("%s: %d frame(s) with detections outside the labelled frames are not tracked", det_path,
                    len(extra))
    tracker, out = Tracker(params), {}
    for f in frames:
        d = dets.get(f)
        keep = np.ones(0, bool) if d is None else np.asarray(d.classes == "Pedestrian", bool)
        boxes = np.zeros((0, 7)) if d is None else d.boxes3d.boxes[keep]
        scores = np.zeros(0) if d is None else d.scores[keep]
        trk = tracker.step(boxes, scores, f / 10.0)
        out[f] = _pred_frame(trk["id"], trk["box"], trk["confidence"], calib)
    return out


def read_tracking_results(path: Path, calib: KittiCalib) -> Dict[int, FrameTracks]:
    """A KITTI tracking result file -> ``{frame: pedestrian tracks}`` (score 1 when the column is absent)."""
    out = {}
    for f, objs in read_tracking_labels(path).items():
        peds = [o for o in objs if o.type == "Pedestrian"]
        out[f] = _pred_frame(np.array([o.track_id for o in peds], np.int64), _camera_boxes(peds, calib),
                             np.array([o.score for o in peds]), calib)
    return out


def _is_detection_file(path: Path) -> bool:
    for line in path.read_text().splitlines():
        if line.strip():
            return len(re.split(r"\s*,\s*|\s+", line.strip())) == 15
    return True  # an empty file: no detections


# ------------------------------------------------------------------------------------------------ driver
def _predictions(root: Path, dets: Path, seq: KittiTrackingSequence, params: Any) -> Dict[int, FrameTracks]:
    path = dets / f"{seq.seq}.txt"
    if not path.is_file():
        log.warning("%s: missing: sequence %s scored with no predictions", path, seq.seq)
        return {}
    if params is None:
        return read_tracking_results(path, seq.calib)
    return run_tracker(path, seq.calib, params, seq.frames)


def evaluate_kitti_tracking(root: str | Path, dets: str | Path, sequences: Sequence[str],
                            configs: Sequence[str] | Mapping[str, Any] = TRACKER_PRESETS) -> Dict[str, Any]:
    """Track (or read) and score every sequence -> ``{"<config>": {"<eval>": TrackingReport.to_dict()}}`` plus
    ``"meta"``; ``<eval>`` is a :data:`EVALS` name (``3d@0.25``, ``3d@0.50``, ``2d@0.50``).

    ``configs``: preset names (:data:`TRACKER_PRESETS`) or ``{name: TrackerParams or per-class params}``."""
    settings = dict(configs) if isinstance(configs, Mapping) else _presets(list(configs))
    root, dets = Path(root), Path(dets)
    if (root / "oxts").is_dir():
        log.warning("%s/oxts exists but this mode does not compensate ego-motion: tracking in the sensor frame", root)
    else:
        log.info("no oxts in %s: tracking without ego-motion compensation", root)
    seqs = [KittiTrackingSequence(root, s) for s in sequences]
    files = [dets / f"{s.seq}.txt" for s in seqs]
    as_detections = all(_is_detection_file(p) for p in files if p.is_file())
    names = list(settings) if as_detections else ["results"]
    gt = {s.seq: ground_truth_frames(s) for s in seqs}
    out: Dict[str, Any] = {"meta": {"kitti_root": str(root), "dets": str(dets), "sequences": [s.seq for s in seqs],
                                    "input": "detections" if as_detections else "tracking_results",
                                    "ego_motion_compensation": False}}
    for name in names:
        t0 = time.perf_counter()
        pred = {s.seq: _predictions(root, dets, s, settings[name] if as_detections else None) for s in seqs}
        out[name] = {}
        for key, sim, thr in EVALS:
            rep: TrackingReport = evaluate_tracking({k: (gt[k], pred[k]) for k in gt}, similarity=sim, threshold=thr)
            out[name][key] = rep.to_dict()
        log.info("%s: tracked and scored in %.1f s", name, time.perf_counter() - t0)
    return out


_COLUMNS = (("sAMOTA", lambda r: r["sAMOTA"]), ("AMOTA", lambda r: r["AMOTA"]), ("AMOTP", lambda r: r["AMOTP"]),
            ("MOTA", lambda r: r["best"]["mota"]), ("MOTP", lambda r: r["best"]["motp"]),
            ("IDS", lambda r: r["best"]["ids"]), ("FRAG", lambda r: r["best"]["frag"]),
            ("MT", lambda r: r["best"]["mt"]), ("ML", lambda r: r["best"]["ml"]),
            ("Prec", lambda r: r["best"]["precision"]), ("Rec", lambda r: r["best"]["recall"]),
            ("FP", lambda r: r["best"]["fp"]), ("FN", lambda r: r["best"]["fn"]), ("GT", lambda r: r["best"]["num_gt"]),
            ("MOTA@op", lambda r: r["operating_point"]["mota"]), ("HOTA", lambda r: r["hota_best"]["HOTA"]),
            ("FalseTr", lambda r: r["operating_point"]["false_trajectories"]))


def _cell(v: Any) -> str:
    if v is None:
        return "nan"
    return f"{v:d}" if isinstance(v, int) else f"{100 * v:.2f}"


def format_table(results: Mapping[str, Any]) -> str:
    """A text table: one row per config and evaluation; ratios in percent (MOTA etc. at the best-MOTA threshold,
    ``HOTA`` too; ``MOTA@op`` and ``FalseTr`` with every track)."""
    width = max([10] + [len(n) + 2 for n in results if n != "meta"])
    head = f"{'config':<{width}}{'eval':<9}" + "".join(f"{c:>9}" for c, _ in _COLUMNS)
    lines = [head, "-" * len(head)]
    for name, evals in results.items():
        if name == "meta":
            continue
        for key, rep in evals.items():
            lines.append(f"{name:<{width}}{key:<9}" + "".join(f"{_cell(fn(rep)):>9}" for _, fn in _COLUMNS))
    return "\n".join(lines)


def _check_inputs(ap: argparse.ArgumentParser, root: Path, dets: Path, seqs: Sequence[str]) -> None:
    """Exit with one line (status 2) for a missing folder, sequence or calib file."""
    if not root.is_dir():
        ap.error(f"--kitti-root {root}: no such folder")
    if not (root / "label_02").is_dir():
        ap.error(f"--kitti-root {root}: no label_02/ folder (expected KITTI tracking's training layout)")
    if not dets.is_dir():
        ap.error(f"--dets {dets}: no such folder")
    if not seqs:
        ap.error(f"{root / 'label_02'}: no SSSS.txt label files")
    for s in seqs:
        for sub in ("label_02", "calib"):
            if not (root / sub / f"{s}.txt").is_file():
                ap.error(f"sequence {s}: {root / sub / f'{s}.txt'} is missing")


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--kitti-root", required=True, type=Path, help="folder with label_02/, calib/ [, oxts/]")
    ap.add_argument("--dets", type=Path, default=None,
                    help="folder of SSSS.txt detection or tracking-result files (default: <root>/detections/"
                         "pointrcnn_Pedestrian)")
    ap.add_argument("--sequences", nargs="+", default=None, help="default: every label_02 file")
    ap.add_argument("--configs", nargs="+", default=None, choices=TRACKER_PRESETS,
                    help="tracker presets (configs/runtime/tracker/) run on detection files; default: all of them. "
                         "Refused for tracking-result files, which are scored as given")
    ap.add_argument("--out", type=Path, default=Path("outputs/eval/kitti_tracking/results.json"),
                    help="JSON results (default under the default work_dir, outputs/)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    dets = args.dets or args.kitti_root / "detections" / "pointrcnn_Pedestrian"
    seqs = args.sequences or sorted(p.stem for p in (args.kitti_root / "label_02").glob("*.txt"))
    _check_inputs(ap, args.kitti_root, dets, seqs)
    files = [dets / f"{s}.txt" for s in seqs]
    if args.configs and not all(_is_detection_file(p) for p in files if p.is_file()):
        ap.error(f"--configs: {dets} holds tracking results (17/18 fields), which are scored as given; "
                 "drop --configs, or point --dets at detection files")
    results = evaluate_kitti_tracking(args.kitti_root, dets, seqs, args.configs or TRACKER_PRESETS)
    sys.stdout.write(format_table(results) + "\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(nan_to_none(results), indent=1))
    log.info("wrote %s", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
