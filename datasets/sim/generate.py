"""Generate the simulated dataset: named splits with disjoint scene seeds, cached on disk by config hash.

On disk (robot format, :mod:`datasets.robot_format`)::

    <data_root>/sim/<config_hash>/
      config.json                       the full SimConfig used
      <split>/
        <split>_<k>/                    one robot-format sequence (velodyne, label_3d, image_*, depth_*, ...)
          mocap.csv                     OptiTrack-style stream (docs/sim.md)
          mocap_calib.json              T_robot_from_lidar, helmet offset, body -> track id
          .complete                     written after the sequence's last file
        coco.json                       COCO detection labels of the split's camera images
        manifest.json                   sha256 of every data file and one overall hash (:func:`manifest_hash`)
        DONE                            written last: the split is complete and is reused as is

A split whose ``DONE`` exists is reused; otherwise its incomplete sequences (no ``.complete``) are regenerated
and the COCO file, the manifest and ``DONE`` written again. A changed configuration hashes differently (see
:func:`datasets.sim.config.config_hash`) and so generates into a new folder.

**Determinism**: every random stream of a sequence derives from its scene seed, ``generation.seed * 10^7 +
seed_base + index`` (:func:`sequence_specs`), never from a worker id or the order in which workers finish, and
the split-level files are assembled in sequence order; so the data files are byte-identical for any
``generation.workers`` (checked by ``tests/test_sim_manifest.py``). Only the markers ``.complete`` and ``DONE``
differ between runs (they hold wall / CPU timings), which is why the manifest leaves them out. A reused split
keeps its manifest; one generated before manifests existed gets it written when :func:`generate_split` reuses it
(e.g. ``python -m datasets.sim.generate``); readers (:func:`load_split`, :func:`manifest_hash` unless
``create=True``) never hash.

CLI::

    python -m datasets.sim.generate                    # all splits of the default config
    python -m datasets.sim.generate --splits val --workers 1
    python -m datasets.sim.generate --estimate         # time a few frames and predict the build time
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import multiprocessing as mp
import os
import queue as queue_mod
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from tqdm import tqdm

from datasets.robot_format import RobotSequence, RobotSequenceWriter
from datasets.sample import Sample

from .config import SimConfig, config_hash, config_to_dict
from .simulator import SequenceSimulator, SimFrame

__all__ = ["SequenceSpec", "sequence_specs", "dataset_root", "split_root", "is_split_complete", "generate_split",
           "generate", "iter_sequence", "iter_split", "iter_samples", "load_split", "load_frame", "coco_from_samples",
           "estimate_build_time", "file_hashes", "write_manifest", "read_manifest", "manifest_hash",
           "verify_manifest", "main"]

log = logging.getLogger(__name__)

DONE_MARKER = "DONE"
SEQ_MARKER = ".complete"
COCO_FILE = "coco.json"
MANIFEST_FILE = "manifest.json"
MANIFEST_VERSION = 1
#: Files of a split folder the manifest leaves out: the markers (they hold timings) and the manifest itself
#: (and its temporary files, ``manifest.json.<pid>.tmp``).
MANIFEST_EXCLUDE = (DONE_MARKER, SEQ_MARKER, MANIFEST_FILE)


@dataclass(frozen=True)
class SequenceSpec:
    """One sequence to simulate: ``name``, scene ``seed``, number of LiDAR frames, camera stride, and whether it
    is a hard negative (no people)."""

    split: str
    index: int
    name: str
    seed: int
    frames: int
    camera_stride: int
    hard_negative: bool = False
    randomise: bool = False
    kitti_geometry: bool = False


def _hard_negative_indices(n: int, ratio: float) -> set[int]:
    """``round(n * ratio)`` sequence indices spread evenly over ``0 .. n-1`` (deterministic)."""
    k = int(round(n * ratio))
    if k <= 0:
        return set()
    return {int(round(x)) for x in np.linspace(0, n - 1, k + 2)[1:-1]} if k < n else set(range(n))


def _randomised_indices(n: int, fraction: float) -> set[int]:
    """``round(n * fraction)`` indices spread evenly over ``0 .. n-1``, counted from the end (so that they are
    not the hard-negative indices of :func:`_hard_negative_indices` for the usual ratios)."""
    return {n - 1 - k for k in _hard_negative_indices(n, fraction)} if fraction < 1 else set(range(n))


def sequence_specs(cfg: SimConfig, split: str) -> list[SequenceSpec]:
    """The sequences of ``split``; scene seeds are ``generation.seed * 10^7 + seed_base + index``.

    ``round(sequences * crowd.hard_negative_ratio)`` of them, spread evenly, are hard negatives (no people); in a
    ``randomise`` split ``round(sequences * randomisation.fraction)`` of them are domain-randomised.
    """
    splits = cfg.generation.splits
    if split not in splits:
        raise KeyError(f"unknown split {split!r} (configured: {sorted(splits)})")
    sc = splits[split]
    base = int(cfg.generation.seed) * 10_000_000 + int(sc.seed_base)
    neg = _hard_negative_indices(sc.sequences, cfg.crowd.hard_negative_ratio)
    rand = _randomised_indices(sc.sequences, cfg.randomisation.fraction) if sc.randomise else set()
    return [SequenceSpec(split=split, index=k, name=f"{split}_{k:03d}", seed=base + k, frames=sc.frames,
                         camera_stride=sc.camera_stride, hard_negative=k in neg, randomise=k in rand,
                         kitti_geometry=sc.kitti_geometry)
            for k in range(sc.sequences)]


def check_disjoint_seeds(cfg: SimConfig) -> None:
    """Raise when two splits share a scene seed."""
    seen: dict[int, str] = {}
    for split in cfg.generation.splits:
        for spec in sequence_specs(cfg, split):
            if spec.seed in seen:
                raise ValueError(f"scene seed {spec.seed} is used by split {seen[spec.seed]!r} and {split!r}: "
                                 "give the splits non-overlapping seed_base ranges")
            seen[spec.seed] = split


def dataset_root(cfg: SimConfig) -> Path:
    """``<data_root>/sim/<config_hash>``."""
    return Path(cfg.generation.data_root) / "sim" / config_hash(cfg)


def split_root(cfg: SimConfig, split: str) -> Path:
    return dataset_root(cfg) / split


def is_split_complete(cfg: SimConfig, split: str) -> bool:
    return (split_root(cfg, split) / DONE_MARKER).is_file()


# ---------------------------------------------------------------------------------------- in memory ----


def iter_sequence(cfg: SimConfig, spec: SequenceSpec) -> Iterator[SimFrame]:
    """Simulate one sequence in memory (frames with ground truth); nothing is written."""
    sim = SequenceSimulator(cfg, seed=spec.seed, frames=spec.frames, camera_stride=spec.camera_stride, name=spec.name,
                            hard_negative=spec.hard_negative, randomise=spec.randomise,
                            kitti_geometry=spec.kitti_geometry)
    yield from sim


def iter_split(cfg: SimConfig, split: str) -> Iterator[SimFrame]:
    """Every frame of every sequence of ``split``, simulated in memory (no disk)."""
    for spec in sequence_specs(cfg, split):
        yield from iter_sequence(cfg, spec)


def iter_samples(cfg: SimConfig, split: str) -> Iterator[Sample]:
    """Like :func:`iter_split` but only the Samples (what a reader of the written split would give)."""
    for fr in iter_split(cfg, split):
        yield fr.sample


# ------------------------------------------------------------------------------------------- COCO ----


def coco_from_samples(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Assemble a COCO detection dict from per-image records ``{file_name, width, height, boxes: [...]}``.

    Each box record has ``bbox`` (x, y, w, h pixels), ``ignore``, ``track_id``, ``occlusion``, ``truncation``,
    ``class``. Ignore boxes become ``iscrowd = 1`` regions (pycocotools then neither rewards nor penalises
    detections on them).
    """
    images, anns = [], []
    for img_id, rec in enumerate(records, start=1):
        images.append({"id": img_id, "file_name": rec["file_name"], "width": rec["width"], "height": rec["height"],
                       "sequence": rec.get("sequence"), "frame_id": rec.get("frame_id"), "camera": rec.get("camera")})
        for b in rec["boxes"]:
            x, y, w, h = b["bbox"]
            anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": 1, "bbox": [x, y, w, h],
                         "area": float(w * h), "iscrowd": int(bool(b["ignore"])), "ignore": int(bool(b["ignore"])),
                         "track_id": int(b["track_id"]), "occlusion": float(b["occlusion"]),
                         "truncation": float(b["truncation"]), "class": b["class"]})
    return {"info": {"description": "Jackal sensor-rig simulator (datasets.sim)"},
            "images": images, "annotations": anns, "categories": [{"id": 1, "name": "person", "supercategory": "person"}]}


def _coco_records(sample: Sample, seq_name: str) -> list[dict[str, Any]]:
    recs = []
    for cam in sample.cameras:
        if cam.image is None:
            continue
        b = cam.boxes2d
        boxes = [{"bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)], "ignore": bool(b.ignore[k]),
                  "track_id": int(b.track_ids[k]), "occlusion": float(b.occlusion[k]),
                  "truncation": float(b.truncation[k]), "class": str(b.classes[k])}
                 for k, (x1, y1, x2, y2) in enumerate(b.boxes)]
        recs.append({"file_name": f"{seq_name}/image_{cam.name}/{sample.frame_id}.png", "width": cam.image.shape[1],
                     "height": cam.image.shape[0], "sequence": seq_name, "frame_id": sample.frame_id,
                     "camera": cam.name, "boxes": boxes})
    return recs


# --------------------------------------------------------------------------------------- manifest ----


def _sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _excluded(name: str) -> bool:
    return name in MANIFEST_EXCLUDE or (name.startswith(MANIFEST_FILE + ".") and name.endswith(".tmp"))


def file_hashes(folder: str | Path) -> dict[str, str]:
    """``relative posix path -> sha256 hex`` of every file under ``folder`` (sorted by path), without the
    markers and the manifest (:data:`MANIFEST_EXCLUDE`)."""
    folder = Path(folder)
    files = (p for p in folder.rglob("*") if p.is_file() and not _excluded(p.name))
    return {rel: _sha256_file(folder / rel) for rel in sorted(p.relative_to(folder).as_posix() for p in files)}


def _digest(files: dict[str, str]) -> str:
    """The overall hash: sha256 of the canonical JSON of the ``path -> sha256`` map (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(files, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_manifest(folder: str | Path) -> dict[str, Any]:
    """Hash every data file of ``folder`` (a split folder) and write ``folder/manifest.json`` atomically.

    The manifest holds ``files`` (relative path -> sha256, sorted) and ``hash``, the sha256 of the canonical JSON
    of ``files`` (:func:`manifest_hash`); returns it.
    """
    folder = Path(folder)
    files = file_hashes(folder)
    manifest = {"version": MANIFEST_VERSION, "algorithm": "sha256", "excluded": sorted(MANIFEST_EXCLUDE),
                "hash": _digest(files), "files": files}
    tmp = folder / f"{MANIFEST_FILE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, folder / MANIFEST_FILE)
    return manifest


def read_manifest(folder: str | Path) -> dict[str, Any] | None:
    """``folder/manifest.json`` as a dict, or None when there is none.

    Raises:
        ValueError: the manifest is not valid JSON or its ``hash`` does not match its ``files`` (edited by hand).
    """
    path = Path(folder) / MANIFEST_FILE
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
        files, recorded = manifest["files"], manifest["hash"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a data manifest ({exc})") from None
    if _digest(files) != recorded:
        raise ValueError(f"{path}: its hash {recorded} does not match its file list (edited by hand?)")
    return manifest


def manifest_hash(folder: str | Path, create: bool = False) -> str | None:
    """The overall data hash of ``folder`` (a simulator split folder): the ``hash`` of its ``manifest.json``.

    None when the folder has no manifest (not simulator data, e.g. KITTI or robot recordings; or a split written
    before manifests existed). ``create``: write the missing manifest first when ``folder`` is a complete split
    (its ``DONE`` marker exists). Raises ValueError for a manifest that does not match its own file list.
    """
    folder = Path(folder)
    if create and not (folder / MANIFEST_FILE).is_file() and (folder / DONE_MARKER).is_file():
        _ensure_manifest(folder)
    manifest = read_manifest(folder)
    return None if manifest is None else str(manifest["hash"])


def verify_manifest(folder: str | Path) -> list[str]:
    """Re-hash the files of ``folder`` against its manifest: the relative paths that changed, appeared or
    disappeared (sorted; empty: the data is what the manifest describes).

    Raises:
        FileNotFoundError: ``folder`` has no manifest.
    """
    manifest = read_manifest(folder)
    if manifest is None:
        raise FileNotFoundError(f"{Path(folder) / MANIFEST_FILE}: no manifest")
    now, then = file_hashes(folder), manifest["files"]
    return sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))


def _ensure_manifest(root: Path) -> None:
    """Write the manifest of a complete split generated before manifests existed (a read-only folder is left
    as it is, with a warning)."""
    if (root / MANIFEST_FILE).is_file():
        return
    log.info("%s has no %s (generated before manifests existed): hashing its files", root, MANIFEST_FILE)
    try:
        write_manifest(root)
    except OSError as exc:
        log.warning("%s: cannot write %s (%s): its data hash is unknown", root, MANIFEST_FILE, exc)


# ------------------------------------------------------------------------------------------- disk ----


def _write_sequence(args: tuple[SimConfig, SequenceSpec, str, Any]) -> dict[str, Any]:
    """Worker: simulate and write one sequence; returns its COCO records and stats.

    ``args[3]`` is an optional queue that receives the number of frames written (progress), or None.
    """
    cfg, spec, root, progress = args
    t0 = time.perf_counter()
    c0 = time.process_time()
    out = Path(root) / spec.name
    sim = SequenceSimulator(cfg, seed=spec.seed, frames=spec.frames, camera_stride=spec.camera_stride, name=spec.name,
                            hard_negative=spec.hard_negative, randomise=spec.randomise,
                            kitti_geometry=spec.kitti_geometry)
    meta = {"simulator": "datasets.sim", "config_hash": config_hash(cfg), "split": spec.split, "seed": spec.seed,
            "scene": sim.static.kind, "scene_size_m": [sim.static.length, sim.static.width, sim.static.ceiling],
            "people": len(sim.people), "hard_negative": sim.hard_negative, "camera_stride": spec.camera_stride}
    records: list[dict[str, Any]] = []
    labels = 0
    with RobotSequenceWriter(Path(root), spec.name, sim.rig, meta=meta, overwrite=True) as w:
        pending = 0
        for fr in sim:
            w.write(fr.sample)
            labels += len(fr.sample.boxes)
            records.extend(_coco_records(fr.sample, spec.name))
            pending += 1
            if progress is not None and pending >= 10:
                progress.put(pending)
                pending = 0
        if progress is not None and pending:
            progress.put(pending)
    if cfg.mocap.enabled:
        n_rows = sim.write_mocap_csv(out / "mocap.csv")
        mc = cfg.mocap
        calib = {"robot_body": mc.robot_body, "helmet_prefix": mc.helmet_prefix,
                 "T_robot_from_lidar": [[1, 0, 0, -mc.robot_body_offset[0]], [0, 1, 0, -mc.robot_body_offset[1]],
                                        [0, 0, 1, -mc.robot_body_offset[2]], [0, 0, 0, 1]],
                 "helmet_offset": mc.helmet_offset, "lidar_height": cfg.lidar.height, "rate_hz": mc.rate_hz,
                 "helmets": {f"{mc.helmet_prefix}_{p.track_id:03d}": p.track_id for p in sim.people},
                 "rows": n_rows}
        (out / "mocap_calib.json").write_text(json.dumps(calib, indent=2))
    stats = {"frames": spec.frames, "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
    (out / SEQ_MARKER).write_text(json.dumps(stats))
    return {"name": spec.name, "frames": spec.frames, "records": records, "labels": labels,
            "camera_frames": sum(1 for f in range(spec.frames) if spec.camera_stride and f % spec.camera_stride == 0),
            "seconds": stats["seconds"], "cpu_seconds": stats["cpu_seconds"]}


def _records_from_disk(seq_dir: Path) -> list[dict[str, Any]]:
    seq = RobotSequence(seq_dir, load_images=False, load_depth=False)
    recs = []
    for i, fid in enumerate(seq.frame_ids):
        for cam in seq.rig.cameras:
            if (seq_dir / f"image_{cam.name}" / f"{fid}.png").is_file():
                s = seq[i]
                break
        else:
            continue
        for cf in s.cameras:
            if not (seq_dir / f"image_{cf.name}" / f"{fid}.png").is_file():
                continue
            calib = seq.rig.camera(cf.name)
            b = cf.boxes2d
            recs.append({"file_name": f"{seq_dir.name}/image_{cf.name}/{fid}.png", "width": calib.width,
                         "height": calib.height, "sequence": seq_dir.name, "frame_id": fid, "camera": cf.name,
                         "boxes": [{"bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)],
                                    "ignore": bool(b.ignore[k]), "track_id": int(b.track_ids[k]),
                                    "occlusion": float(b.occlusion[k]), "truncation": float(b.truncation[k]),
                                    "class": str(b.classes[k])} for k, (x1, y1, x2, y2) in enumerate(b.boxes)]})
    return recs


def _drain(queue: Any, bar: tqdm, timeout: float) -> None:
    """Move progress counts from the workers' queue to the bar (waits up to ``timeout`` s for the first)."""
    try:
        bar.update(queue.get(timeout=timeout) if timeout > 0 else queue.get_nowait())
        while True:
            bar.update(queue.get_nowait())
    except queue_mod.Empty:
        return


def _pool(workers: int) -> Any:
    # Spawned workers inherit this environment: one BLAS thread each (Open3D already uses every core and
    # oversubscribed OpenBLAS threads slow small matrix products down by an order of magnitude).
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return mp.get_context("spawn").Pool(workers)


def generate_split(cfg: SimConfig, split: str, force: bool = False) -> Path:
    """Generate ``split`` (or reuse it when complete); returns the split folder."""
    check_disjoint_seeds(cfg)
    root = split_root(cfg, split)
    if is_split_complete(cfg, split) and not force:
        log.info("reusing %s", root)
        _ensure_manifest(root)  # an existing manifest is kept as is
        return root
    root.mkdir(parents=True, exist_ok=True)
    (root / DONE_MARKER).unlink(missing_ok=True)
    (root / MANIFEST_FILE).unlink(missing_ok=True)  # rewritten from the files once the split is complete
    cfg_file = dataset_root(cfg) / "config.json"
    if not cfg_file.is_file():
        cfg_file.write_text(json.dumps(config_to_dict(cfg), indent=2))
    specs = sequence_specs(cfg, split)
    todo = [s for s in specs if force or not (root / s.name / SEQ_MARKER).is_file()]
    done_records = {s.name: _records_from_disk(root / s.name) for s in specs if s not in todo}
    total = sum(s.frames for s in todo)
    t0 = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    # Longest (camera-heaviest) sequences first for load balance.
    todo.sort(key=lambda s: -(s.frames * (1 + (10 / s.camera_stride if s.camera_stride else 0))))
    bar = tqdm(total=total, desc=f"sim {split}", unit="frame", disable=not cfg.generation.progress)
    workers = max(1, min(int(cfg.generation.workers), len(todo)))
    if workers > 1:
        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager, _pool(workers) as pool:
            queue = manager.Queue()
            pending = pool.map_async(_write_sequence, [(cfg, s, str(root), queue) for s in todo], chunksize=1)
            while not pending.ready():
                _drain(queue, bar, timeout=0.5)
            _drain(queue, bar, timeout=0.0)
            for res in pending.get():
                results[res["name"]] = res
    else:
        for s in todo:
            res = _write_sequence((cfg, s, str(root), None))
            results[res["name"]] = res
            bar.update(res["frames"])
    bar.close()
    if cfg.generation.coco_export:
        records: list[dict[str, Any]] = []
        for s in specs:
            records.extend(results[s.name]["records"] if s.name in results else done_records[s.name])
        (root / COCO_FILE).write_text(json.dumps(coco_from_samples(records)))
    manifest = write_manifest(root)
    stats = {"split": split, "sequences": len(specs), "frames": sum(s.frames for s in specs),
             "generated_sequences": len(todo), "seconds": time.perf_counter() - t0,
             "camera_frames": sum(r["camera_frames"] for r in results.values()),
             "cpu_seconds": sum(r["cpu_seconds"] for r in results.values()),
             "labels_3d": sum(r["labels"] for r in results.values()), "config_hash": config_hash(cfg),
             "manifest_hash": manifest["hash"], "manifest_files": len(manifest["files"])}
    (root / DONE_MARKER).write_text(json.dumps(stats, indent=2))
    log.info("split %s done in %.1f s: %s", split, stats["seconds"], stats)
    return root


def generate(cfg: SimConfig | None = None, splits: list[str] | None = None, force: bool = False) -> dict[str, Path]:
    """Generate (or reuse) every split of ``cfg`` (default: all configured splits)."""
    cfg = cfg or SimConfig()
    return {s: generate_split(cfg, s, force=force) for s in (splits or list(cfg.generation.splits))}


def load_split(cfg: SimConfig, split: str, generate_missing: bool = True, **reader_kw: Any) -> list[RobotSequence]:
    """Readers for every sequence of ``split`` (generated first when missing and ``generate_missing``). A complete
    split is only read: one without a manifest gets it from :func:`generate_split` (the CLI), not here."""
    if not is_split_complete(cfg, split):
        if not generate_missing:
            raise FileNotFoundError(f"{split_root(cfg, split)}: split not generated (no {DONE_MARKER})")
        generate_split(cfg, split)
    root = split_root(cfg, split)
    return [RobotSequence(root / s.name, **reader_kw) for s in sequence_specs(cfg, split)]


def load_frame(cfg: SimConfig, split: str, seq: int, frame: int) -> Sample:
    """One frame of the generated split (generated first when missing)."""
    return load_split(cfg, split)[seq][frame]


def estimate_build_time(cfg: SimConfig, frames: int = 6) -> dict[str, float]:
    """Time a few LiDAR-only and full-rig frames (one process) and predict the build time of every split.

    The prediction assumes ``generation.workers`` processes scale linearly up to the number of cores.
    """
    spec_seed = 9_999_999
    lidar_sim = SequenceSimulator(cfg, seed=spec_seed, frames=frames, camera_stride=0, hard_negative=False)
    t0 = time.perf_counter()
    for _ in lidar_sim:
        pass
    t_lidar = (time.perf_counter() - t0) / frames
    rig_sim = SequenceSimulator(cfg, seed=spec_seed, frames=max(2, frames // 2), camera_stride=1, hard_negative=False)
    t0 = time.perf_counter()
    for _ in rig_sim:
        pass
    t_rig = (time.perf_counter() - t0) / max(2, frames // 2)
    total = 0.0
    for split in cfg.generation.splits:
        for s in sequence_specs(cfg, split):
            n_cam = len(range(0, s.frames, s.camera_stride)) if s.camera_stride else 0
            total += (s.frames - n_cam) * t_lidar + n_cam * t_rig
    par = max(1, min(int(cfg.generation.workers), os.cpu_count() or 1))
    return {"lidar_frame_s": t_lidar, "rig_frame_s": t_rig, "cpu_seconds": total, "predicted_wall_s": total / par}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Generate the simulated dataset (robot format + COCO + mocap).")
    ap.add_argument("--splits", nargs="*", default=None)
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="regenerate even when complete")
    ap.add_argument("--estimate", action="store_true", help="only time a few frames and predict the build time")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = SimConfig()
    if args.data_root:
        cfg.generation.data_root = args.data_root
    if args.workers:
        cfg.generation.workers = args.workers
    if args.no_progress:
        cfg.generation.progress = False
    if args.estimate:
        print(json.dumps(estimate_build_time(cfg)))
        return 0
    t0 = time.perf_counter()
    paths = generate(cfg, args.splits, force=args.force)
    log.info("dataset at %s (%.1f s)", dataset_root(cfg), time.perf_counter() - t0)
    for split, p in paths.items():
        log.info("  %s: %s (data manifest hash %s)", split, p, manifest_hash(p))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
