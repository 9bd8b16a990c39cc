"""The generic trainer on the toy task: learning, atomic checkpoints, exact resume, best.pt, TensorBoard."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Dict, List, Optional

import pytest
import torch

import training.checkpoint as ckpt_mod
from configs.schema import ToyConfig, TrainerConfig
from training import registry
from training.checkpoint import atomic_save, config_hash, load_checkpoint
from training.toy_task import ToyTask
from training.trainer import Trainer, _EpochBatchSampler, run_folder
from training.distributed import DistInfo


def tcfg(**kw: Any) -> TrainerConfig:
    base = dict(steps=30, batch_size=8, lr=3e-3, eval_every=10, ckpt_every=10, log_every=5, num_workers=0,
                device="cpu", tensorboard=False)
    base.update(kw)
    return TrainerConfig(**base)


class CrashingToy(ToyTask):
    """The toy task, whose ``loss`` raises on its ``crash_at``-th call (a crash in the middle of a run)."""

    def __init__(self, cfg: ToyConfig, crash_at: Optional[int] = None) -> None:
        super().__init__(cfg)
        self.crash_at, self.calls = crash_at, 0

    def loss(self, model, batch):
        self.calls += 1
        if self.calls == self.crash_at:
            raise RuntimeError("simulated crash")
        return super().loss(model, batch)


class ScriptedToy(ToyTask):
    """The toy task with a scripted sequence of primary metrics."""

    def __init__(self, cfg: ToyConfig, primaries: List[float]) -> None:
        super().__init__(cfg)
        self.primaries = list(primaries)

    def evaluate(self, model, loader) -> Dict[str, float]:
        m = super().evaluate(model, loader)
        m["primary"] = self.primaries.pop(0)
        return m


def same_state(a: Any, b: Any) -> bool:
    """Deep equality of (nested) state dicts, tensors compared exactly."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a.cpu(), b.cpu())
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_state(x, y) for x, y in zip(a, b))
    return a == b


def test_loss_falls(tmp_path: Path) -> None:
    t = Trainer(ToyTask(ToyConfig()), tcfg(steps=300, batch_size=16, eval_every=300, ckpt_every=300, lr=1e-2),
                tmp_path, seed=0)
    metrics = t.fit()
    assert metrics["r2"] > 0.8 and metrics["mse"] < 0.15
    # an untrained model of the same seed is far worse
    fresh = Trainer(ToyTask(ToyConfig()), tcfg(), tmp_path / "fresh", seed=0)
    fresh.setup()
    try:
        fresh.model.eval()
        with torch.no_grad():
            untrained = ToyTask(ToyConfig()).evaluate(fresh.model, fresh.val_loader)
    finally:
        fresh.close()
    assert untrained["mse"] > 3 * metrics["mse"]


def test_checkpoint_contents(tmp_path: Path) -> None:
    Trainer(ToyTask(ToyConfig()), tcfg(steps=12, ckpt_every=5, eval_every=5), tmp_path, seed=3).fit()
    c = load_checkpoint(tmp_path / "last.pt")
    assert set(ckpt_mod.CHECKPOINT_KEYS) <= set(c)
    assert c["step"] == 12 and c["world_size"] == 1 and len(c["rng"]) == 1
    assert c["config"]["seed"] == 3 and c["config"]["trainer"]["steps"] == 12
    assert c["config_hash"] == config_hash(c["config"])
    assert set(c["rng"][0]) >= {"python", "numpy", "torch"}
    assert c["scheduler"]["last_epoch"] == 12 and c["optimizer"]["state"]
    assert json.loads((tmp_path / "metrics.json").read_text())["step"] == 12
    assert json.loads((tmp_path / "config.json").read_text())["trainer"]["ckpt_every"] == 5
    assert not list(tmp_path.glob(".*.tmp.*"))


def test_failed_checkpoint_write_leaves_the_previous_one_intact(tmp_path: Path, monkeypatch) -> None:
    Trainer(ToyTask(ToyConfig()), tcfg(steps=30), tmp_path, seed=0).fit()
    before = (tmp_path / "last.pt").read_bytes()

    def torn_save(obj: Any, f: Any) -> None:  # writes half a file, then the process "dies"
        f.write(b"\x80\x02garbage" * 1000)
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(ckpt_mod.torch, "save", torn_save)
    with pytest.raises(OSError, match="simulated"):
        atomic_save({"step": 99}, tmp_path / "last.pt")
    assert (tmp_path / "last.pt").read_bytes() == before
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 30
    assert not list(tmp_path.glob(".*.tmp.*"))


def test_failure_inside_a_run_keeps_last_checkpoint_and_resumes(tmp_path: Path, monkeypatch) -> None:
    real_save = torch.save
    calls = {"n": 0}

    def flaky_save(obj: Any, f: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 2:  # the second checkpoint (step 20) dies half-written
            f.write(b"partial")
            raise OSError("killed while writing (simulated)")
        real_save(obj, f)

    monkeypatch.setattr(ckpt_mod.torch, "save", flaky_save)
    with pytest.raises(OSError, match="simulated"):
        Trainer(ToyTask(ToyConfig()), tcfg(steps=30, eval_every=100), tmp_path, seed=0).fit()
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 10
    (tmp_path / ".last.pt.tmp.12345").write_bytes(b"left by a kill -9")  # what SIGKILL would leave
    monkeypatch.setattr(ckpt_mod.torch, "save", real_save)
    t = Trainer(ToyTask(ToyConfig()), tcfg(steps=30, eval_every=100), tmp_path, seed=0)
    t.fit()
    assert t.resumed_from == 10 and load_checkpoint(tmp_path / "last.pt")["step"] == 30
    assert not list(tmp_path.glob(".*.tmp.*"))


@pytest.mark.parametrize("num_workers", [0, 2])
def test_resume_is_exact(tmp_path: Path, num_workers: int) -> None:
    toy = ToyConfig(n_train=100)  # 12 batches of 8 per pass: the crash lands inside a pass
    cfg = tcfg(steps=40, num_workers=num_workers)
    a = Trainer(ToyTask(toy), cfg, tmp_path / "a", seed=1)
    metrics_a = a.fit()
    final_a = load_checkpoint(tmp_path / "a" / "last.pt")

    crashed = Trainer(CrashingToy(toy, crash_at=21), cfg, tmp_path / "b", seed=1)  # dies right after step 20
    with pytest.raises(RuntimeError, match="simulated crash"):
        crashed.fit()
    saved = load_checkpoint(tmp_path / "b" / "last.pt")
    assert saved["step"] == 20

    resumed = Trainer(ToyTask(toy), cfg, tmp_path / "b", seed=1)
    resumed.setup()
    try:
        assert resumed.step == 20 and resumed.resumed_from == 20
        assert same_state(resumed.optimizer.state_dict(), crashed.optimizer.state_dict())
        assert same_state(resumed.optimizer.state_dict(), saved["optimizer"])
        assert resumed.scheduler.state_dict() == crashed.scheduler.state_dict()
        assert same_state(resumed.model.state_dict(), crashed.model.state_dict())
        assert resumed.best_metric == crashed.best_metric and resumed.best_step == 20
    finally:
        resumed.close()
    metrics_b = Trainer(ToyTask(toy), cfg, tmp_path / "b", seed=1).fit()
    final_b = load_checkpoint(tmp_path / "b" / "last.pt")
    assert final_b["step"] == 40
    assert same_state(final_a["model"], final_b["model"])          # bit for bit
    assert same_state(final_a["optimizer"], final_b["optimizer"])
    assert metrics_a == metrics_b and final_a["replica_hashes"] == final_b["replica_hashes"]


def test_a_finished_run_is_not_trained_again(tmp_path: Path) -> None:
    m = Trainer(ToyTask(ToyConfig()), tcfg(steps=10), tmp_path, seed=0).fit()
    task = CrashingToy(ToyConfig(), crash_at=1)  # would raise if a step ran
    assert Trainer(task, tcfg(steps=10), tmp_path, seed=0).fit() == m and task.calls == 0


def test_other_config_is_not_resumed_and_resume_false_starts_over(tmp_path: Path) -> None:
    Trainer(ToyTask(ToyConfig()), tcfg(steps=10), tmp_path, seed=0).fit()
    with pytest.raises(RuntimeError, match="another configuration"):
        Trainer(ToyTask(ToyConfig()), tcfg(steps=10, lr=1e-4), tmp_path, seed=0).fit()
    # changing only how the run is watched keeps the run (log_every, tensorboard are not in the hash)
    assert config_hash({"trainer": dataclasses.asdict(tcfg(log_every=1, tensorboard=True))}) == \
        config_hash({"trainer": dataclasses.asdict(tcfg())})
    t = Trainer(ToyTask(ToyConfig()), tcfg(steps=10, resume=False), tmp_path, seed=0)
    t.fit()
    assert t.resumed_from is None and load_checkpoint(tmp_path / "last.pt")["step"] == 10


def test_best_checkpoint_tracks_the_primary_metric(tmp_path: Path) -> None:
    task = ScriptedToy(ToyConfig(), [0.1, 0.5, 0.3, float("nan"), 0.4])
    t = Trainer(task, tcfg(steps=50, eval_every=10, ckpt_every=25), tmp_path, seed=0)
    t.fit()
    best, last = load_checkpoint(tmp_path / "best.pt"), load_checkpoint(tmp_path / "last.pt")
    assert (best["step"], best["best_metric"], best["metrics"]["primary"]) == (20, 0.5, 0.5)
    assert (last["step"], last["best_metric"], last["best_step"]) == (50, 0.5, 20)
    assert t.metrics["primary"] == 0.4


def test_lower_is_better_primary(tmp_path: Path) -> None:
    task = ScriptedToy(ToyConfig(), [3.0, 1.0, 2.0])
    task.primary_higher_is_better = False
    Trainer(task, tcfg(steps=30), tmp_path, seed=0).fit()
    assert load_checkpoint(tmp_path / "best.pt")["step"] == 20


def test_tensorboard_event_file(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    Trainer(ToyTask(ToyConfig()), tcfg(steps=20, tensorboard=True), tmp_path, seed=0).fit()
    files = list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert len(files) == 1
    acc = EventAccumulator(str(tmp_path / "tb"), size_guidance={"images": 0, "scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    for tag in ("train/loss", "train/lr", "train/beta1", "train/grad_norm", "train/mse", "val/primary", "val/r2"):
        assert tag in tags["scalars"], (tag, tags["scalars"])
    assert [e.step for e in acc.Scalars("train/loss")] == [5, 10, 15, 20]
    assert [e.step for e in acc.Scalars("val/primary")] == [10, 20]
    assert "val/pred_vs_target" in tags["images"]


def test_non_finite_loss_stops_the_run(tmp_path: Path) -> None:
    class NanToy(ToyTask):
        def loss(self, model, batch):
            loss, logs = super().loss(model, batch)
            return loss * float("nan"), logs

    with pytest.raises(FloatingPointError, match="step 1"):
        Trainer(NanToy(ToyConfig()), tcfg(steps=5), tmp_path, seed=0).fit()


def test_batch_sampler_resumes_mid_pass() -> None:
    ds = list(range(37))
    full = _EpochBatchSampler(ds, 4, DistInfo(), seed=5)
    stream = []
    for epoch in range(3):
        full.set_epoch(epoch)
        stream += list(full)
    assert full.batches_per_epoch == 9 and all(len(b) == 4 for b in stream)
    part = _EpochBatchSampler(ds, 4, DistInfo(), seed=5)
    part.set_epoch(1, 4)  # global step 13 = pass 1, batch 4
    assert list(part) == stream[13:18]
    # two ranks: disjoint shards of each pass
    r0, r1 = (_EpochBatchSampler(ds, 4, DistInfo(rank=r, world_size=2), seed=5) for r in (0, 1))
    i0 = [i for b in r0 for _, i in b]
    i1 = [i for b in r1 for _, i in b]
    assert len(i0) == len(i1) == 16  # 19 per rank (37 padded to 38), 4 full batches each
    assert not set(i0) & set(i1) or len(set(i0) & set(i1)) == 1  # disjoint but for the padding repeat


def test_registry() -> None:
    assert {"tanet_ped", "yolo_person", "yolo_person_tiny", "toy"} <= set(registry.available())

    @dataclasses.dataclass
    class Conf:
        detector: Any

    assert isinstance(registry.build_task(Conf(ToyConfig())), ToyTask)
    with pytest.raises(KeyError, match="no training task"):
        registry.build_task(Conf(ToyConfig(name="nope")))
    with pytest.raises(ValueError, match="already registered"):
        registry.register("toy")(lambda cfg: None)


def test_run_folder_is_stable() -> None:
    cfg = {"seed": 0, "work_dir": "a", "trainer": {"steps": 5, "log_every": 1}}
    h = config_hash(cfg)
    assert h == config_hash({**cfg, "work_dir": "b", "trainer": {"steps": 5, "log_every": 9}})
    assert h != config_hash({**cfg, "seed": 1})
    # deploy-time sections are not what is trained: changing them keeps the run folder (and resume)
    assert h == config_hash({**cfg, "runtime": {"lidar_score_threshold": 0.3}, "export": {"opset": 18},
                             "eval": {"max_frames": 5}})
    assert run_folder("out", "toy", "", "smoke", h) == Path("out/train/toy") / f"smoke-{h}"
    assert run_folder("out", "toy", "mine", "smoke", h) == Path("out/train/toy/mine")


def test_a_run_folder_is_used_by_one_process_at_a_time(tmp_path: Path) -> None:
    import subprocess
    import sys

    holder = subprocess.Popen(  # another process holding the run folder's lock, like a second train.py
        [sys.executable, "-c", "import fcntl, sys; f = open(sys.argv[1], 'a+'); "
         "fcntl.lockf(f.fileno(), fcntl.LOCK_EX); print('locked', flush=True); sys.stdin.read()",
         str(tmp_path / ".lock")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RuntimeError, match="in use by another training process"):
            Trainer(ToyTask(ToyConfig()), tcfg(steps=10), tmp_path, seed=0).fit()
    finally:
        holder.communicate("", timeout=30)
    Trainer(ToyTask(ToyConfig()), tcfg(steps=10), tmp_path, seed=0).fit()  # free once that process is gone


@pytest.mark.parametrize("num_threads", [0, 1])
def test_num_threads_sets_torch_intra_op_threads(tmp_path: Path, num_threads: int) -> None:
    """``trainer.num_threads`` > 0 sets torch's intra-op threads when the run is set up; 0 leaves them alone."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        t = Trainer(ToyTask(ToyConfig()), tcfg(num_threads=num_threads), tmp_path, seed=0)
        t.setup()
        t.close()
        assert torch.get_num_threads() == (num_threads or 2)
    finally:
        torch.set_num_threads(before)


def test_num_threads_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="trainer.num_threads"):
        tcfg(num_threads=-1)


def test_worker_init_limits_blas_threads() -> None:
    """The DataLoader workers' init function leaves numpy's BLAS pool one thread (its threads busy-wait)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from training.workers import limit_worker_threads

    with threadpool_limits(limits=None):  # restores the original limits on exit
        limit_worker_threads(0)
        blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
        assert blas, "numpy links a BLAS library that threadpoolctl should see"
        assert all(p["num_threads"] == 1 for p in blas)


def test_checkpoint_write_error_keeps_the_old_file(tmp_path, monkeypatch) -> None:
    """An OSError during the write propagates as such; the old checkpoint stays, no temporary is left."""
    import builtins
    import errno

    import torch

    from training import checkpoint

    path = tmp_path / "last.pt"
    checkpoint.atomic_save({"step": 1, "model": {"w": torch.zeros(3)}}, path)
    real_open = builtins.open

    class FullDisk:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            self.f.write(bytes(data)[:100])
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def fake_open(file, mode="r", *a, **k):
        f = real_open(file, mode, *a, **k)
        return FullDisk(f) if "w" in mode and ".tmp." in str(file) else f

    monkeypatch.setattr(builtins, "open", fake_open)
    with pytest.raises(OSError) as e:
        checkpoint.atomic_save({"step": 2, "model": {"w": torch.ones(1000)}}, path)
    assert e.value.errno == errno.ENOSPC
    monkeypatch.setattr(builtins, "open", real_open)
    assert checkpoint.load_checkpoint(path)["step"] == 1  # the previous checkpoint is intact
    assert not list(tmp_path.glob(".*.tmp.*"))  # no temporary left behind


@pytest.fixture
def full_disk(tmp_path):
    """A 200 KiB tmpfs (needs root and mount permission: skipped otherwise), unmounted afterwards."""
    import shutil
    import subprocess

    mnt = tmp_path / "small"
    mnt.mkdir()
    if shutil.which("mount") is None or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                                                       capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_checkpoint_on_a_really_full_disk_raises_enospc(full_disk) -> None:
    """A 400 KB checkpoint on a 200 KiB file system: the original OSError (ENOSPC). Before the in-memory
    serialisation, torch's zip writer failed with "enforce fail at inline_container.cc ... unexpected pos"."""
    import errno

    from training import checkpoint

    with pytest.raises(OSError) as e:
        checkpoint.atomic_save({"step": 2, "model": {"w": torch.ones(100000)}}, full_disk / "last.pt")
    assert e.value.errno == errno.ENOSPC
    assert not list(full_disk.iterdir())  # neither a partial checkpoint nor a temporary
