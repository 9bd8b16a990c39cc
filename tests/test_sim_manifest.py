"""Deterministic simulator data, its manifest (datasets/sim/generate.py) and the run folder's record of it.

The same tiny split (two sequences x 3 frames, cameras on frames 0 and 2: point clouds, 3D / 2D labels, colour
and depth PNGs, mocap, COCO) is generated twice into two folders: in this process (numpy's default BLAS thread
count) and by two spawned workers (one BLAS thread each). The test hashes both trees itself (every file but the
timing markers) and checks they are byte-identical, and that each manifest lists exactly those hashes, so a
nondeterministic generator (worker-dependent seeds, completion order, thread-dependent arithmetic) fails here.
Then: manifest reuse / change detection, ``<run folder>/data_manifest.json`` written by the trainer, and the
detector tasks' data folders.
"""
from __future__ import annotations

import dataclasses

import hashlib
import json
import logging
from pathlib import Path
from typing import Dict, Optional, Tuple

import pytest

from datasets.sim.config import SimConfig, SplitConfig, small_test_config
from datasets.sim.generate import (MANIFEST_FILE, generate_split, manifest_hash, read_manifest, verify_manifest,
                                   write_manifest)

MARKERS = {"DONE", ".complete"}


def _config(root: Path, workers: int) -> SimConfig:
    cfg = small_test_config(frames=3, width=96, height=72, people=(3.0, 5.0))
    cfg.generation.data_root = str(root)
    cfg.generation.workers = workers
    cfg.generation.splits = {"val": SplitConfig(sequences=2, frames=3, camera_stride=2, seed_base=1_000_000)}
    return cfg


def _tree_hashes(root: Path) -> Dict[str, str]:
    """sha256 of every file under ``root`` except the markers and the manifest (computed here, independently)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in MARKERS | {MANIFEST_FILE}}


@pytest.fixture(scope="module")
def two_builds(tmp_path_factory: pytest.TempPathFactory) -> Tuple[Path, Path]:
    """The split generated with 1 and with 2 worker processes."""
    one = generate_split(_config(tmp_path_factory.mktemp("w1"), workers=1), "val")
    two = generate_split(_config(tmp_path_factory.mktemp("w2"), workers=2), "val")
    return one, two


def test_data_and_manifest_identical_for_one_and_two_workers(two_builds: Tuple[Path, Path]) -> None:
    one, two = two_builds
    assert one.parent.name == two.parent.name  # same config hash (workers is not part of it)
    h1, h2 = _tree_hashes(one), _tree_hashes(two)
    assert h1 == h2, sorted(k for k in set(h1) | set(h2) if h1.get(k) != h2.get(k))
    kinds = {k.split("/")[1] if "/" in k else k for k in h1}
    assert {"velodyne", "label_3d", "image_cam0", "depth_cam0", "label_2d_cam0", "mocap.csv", "coco.json"} <= kinds, kinds
    m1, m2 = read_manifest(one), read_manifest(two)
    assert m1 is not None and m2 is not None
    assert m1["files"] == h1 and len(m1["files"]) > 20  # the manifest hashes every data file, nothing else
    assert list(m1["files"]) == sorted(m1["files"])
    assert (one / MANIFEST_FILE).read_bytes() == (two / MANIFEST_FILE).read_bytes()
    assert manifest_hash(one) == manifest_hash(two) == m1["hash"]
    assert len(m1["hash"]) == 64
    done = json.loads((one / "DONE").read_text())
    assert done["manifest_hash"] == m1["hash"] and done["manifest_files"] == len(h1)
    assert verify_manifest(one) == [] and verify_manifest(two) == []


def test_manifest_detects_changes_and_survives_reuse(two_builds: Tuple[Path, Path], tmp_path: Path) -> None:
    one, _ = two_builds
    cfg = _config(Path(one).parents[2], workers=1)
    original = manifest_hash(one)
    stamp = (one / MANIFEST_FILE).stat().st_mtime_ns
    assert generate_split(cfg, "val") == one  # reused: the manifest is kept, not rewritten
    assert (one / MANIFEST_FILE).stat().st_mtime_ns == stamp
    (one / MANIFEST_FILE).unlink()  # a split generated before manifests existed gets one on reuse
    assert manifest_hash(one) is None
    generate_split(cfg, "val")
    assert manifest_hash(one) == original
    (one / MANIFEST_FILE).unlink()
    assert manifest_hash(one, create=True) == original

    # a changed data file is named by verify_manifest and changes the hash
    victim = one / "val_001" / "velodyne" / "000002.bin"
    data = victim.read_bytes()
    victim.write_bytes(bytes([data[0] ^ 1]) + data[1:])
    try:
        assert verify_manifest(one) == ["val_001/velodyne/000002.bin"]
        assert write_manifest(one)["hash"] != original
    finally:
        victim.write_bytes(data)
        write_manifest(one)
    assert manifest_hash(one) == original

    # not simulator data: no manifest, hash None; a hand-edited manifest is refused
    (tmp_path / "kitti").mkdir()
    assert manifest_hash(tmp_path / "kitti") is None and manifest_hash(tmp_path / "kitti", create=True) is None
    edited = tmp_path / "edited"
    edited.mkdir()
    m = read_manifest(one)
    assert m is not None
    m["files"]["coco.json"] = "0" * 64
    (edited / MANIFEST_FILE).write_text(json.dumps(m))
    with pytest.raises(ValueError, match="does not match"):
        manifest_hash(edited)


def test_run_folder_records_the_data_manifest_hash(two_builds: Tuple[Path, Path], tmp_path: Path,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    from configs.schema import ToyConfig, TrainerConfig
    from training.toy_task import ToyTask
    from training.trainer import Trainer

    one, _ = two_builds

    class SimToy(ToyTask):
        def data_folders(self) -> Dict[str, Optional[Path]]:
            return {"train": one, "val": None}  # val: data without a manifest (e.g. KITTI) -> null

    cfg = TrainerConfig(steps=2, batch_size=4, eval_every=2, ckpt_every=2, log_every=1, num_workers=0, device="cpu",
                        tensorboard=False)
    trainer = Trainer(SimToy(ToyConfig()), cfg, tmp_path / "run", seed=0)
    trainer.setup()
    trainer.close()
    record = json.loads((tmp_path / "run" / "data_manifest.json").read_text())
    assert record == {"train": {"folder": str(one), "manifest_hash": manifest_hash(one)},
                      "val": {"folder": None, "manifest_hash": None}}
    assert record["train"]["manifest_hash"] is not None
    # the run starts again on other data: recorded, with a warning
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.bin").write_bytes(b"other data")
    write_manifest(other)

    class OtherToy(ToyTask):
        def data_folders(self) -> Dict[str, Optional[Path]]:
            return {"train": other, "val": None}

    trainer = Trainer(OtherToy(ToyConfig()), cfg, tmp_path / "run", seed=0)
    with caplog.at_level(logging.WARNING, logger="training.trainer"):
        trainer.setup()
    trainer.close()
    assert any("changed since this run last started" in r.getMessage() for r in caplog.records)
    record = json.loads((tmp_path / "run" / "data_manifest.json").read_text())
    assert record["train"]["manifest_hash"] == manifest_hash(other) != manifest_hash(one)
    # a run folder holding a checkpoint is not resumed (nor reported complete) on other data
    Trainer(OtherToy(ToyConfig()), cfg, tmp_path / "done", seed=0).fit()
    with pytest.raises(RuntimeError, match="trained on other data.*trainer.run_name"):
        Trainer(SimToy(ToyConfig()), cfg, tmp_path / "done", seed=0).setup()
    fresh = Trainer(SimToy(ToyConfig()), dataclasses.replace(cfg, resume=False), tmp_path / "done", seed=0)
    fresh.fit()  # trainer.resume=false: retrained from step 0 on the new data
    record = json.loads((tmp_path / "done" / "data_manifest.json").read_text())
    assert record["train"]["manifest_hash"] == manifest_hash(one)
    # the plain toy task names no data folder: nothing is written
    Trainer(ToyTask(ToyConfig()), cfg, tmp_path / "toy", seed=0).fit()
    assert not (tmp_path / "toy" / "data_manifest.json").exists()


@pytest.mark.parametrize("detector", ["tanet_ped", "yolo_person_tiny"])
def test_tasks_name_their_data_folders(detector: str, tmp_path: Path) -> None:
    import configs
    from datasets.sim.generate import split_root
    from training.registry import build_task

    conf = configs.to_dataclass(configs.compose_config([f"detector={detector}", "dataset=sim_smoke",
                                                        f"data_root={tmp_path}"]))
    sim = conf.dataset.simulator_config()
    assert build_task(conf).data_folders() == {"train": split_root(sim, "train"), "val": split_root(sim, "val")}
