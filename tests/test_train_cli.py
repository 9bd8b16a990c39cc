"""``train.py`` end to end in subprocesses: a smoke run killed with ``kill -9`` and resumed, torchrun with two
CPU ranks (25-45 s on two busy cores, most of it spent importing torch in each process)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import List

import pytest
import torch

from training.checkpoint import load_checkpoint, parameters_hash
from training.toy_task import ToyTask
from configs.schema import ToyConfig

REPO = Path(__file__).resolve().parents[1]
TRAIN = str(REPO / "train.py")


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    env.pop("RANK", None)
    env.pop("WORLD_SIZE", None)
    return env


def _run(args: List[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    res = subprocess.run(args, cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         timeout=timeout)
    assert res.returncode == 0, res.stdout[-4000:]
    return res


def _run_dir(work: Path) -> Path:
    runs = [p for p in (work / "train" / "toy").iterdir() if p.is_dir()]
    assert len(runs) == 1, runs
    return runs[0]


def test_smoke_run_resumes_after_sigkill(tmp_path: Path) -> None:
    """``train.py detector=toy trainer=smoke`` (slowed down to 0.1 s a step), killed with SIGKILL after its
    first checkpoint, then the same command again: it resumes from that checkpoint and finishes."""
    work = tmp_path / "out"
    cmd = [sys.executable, TRAIN, "detector=toy", "trainer=smoke", "detector.step_delay=0.1", f"work_dir={work}"]
    with open(tmp_path / "first.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 90
            while not list(work.glob("train/toy/*/last.pt")):
                assert proc.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
                assert time.monotonic() < deadline, "no checkpoint within 90 s"
                time.sleep(0.02)
            proc.kill()  # SIGKILL at step 10..11 of 20: no cleanup of any kind
        finally:
            proc.wait(timeout=30)
    assert proc.returncode == -9
    run = _run_dir(work)
    assert run.name.startswith("smoke-")  # <trainer option>-<config hash>: stable, so the rerun finds it
    assert load_checkpoint(run / "last.pt")["step"] == 10  # what is on disk is a whole checkpoint

    res = _run(cmd, cwd=tmp_path)
    assert re.search(r"Resumed from \S+last\.pt at step 10/20", res.stdout), res.stdout[-3000:]
    last = load_checkpoint(run / "last.pt")
    assert last["step"] == 20 and last["scheduler"]["last_epoch"] == 20 and (run / "best.pt").exists()
    assert last["config"]["detector"]["name"] == "toy" and last["config"]["trainer"]["steps"] == 20
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert "final metrics" in res.stdout and "primary" in res.stdout
    assert not list(run.glob(".*.tmp.*"))


def test_torchrun_two_cpu_ranks_stay_in_sync(tmp_path: Path) -> None:
    work = tmp_path / "out"
    res = _run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", TRAIN,
                "detector=toy", "trainer=smoke", "trainer.device=cpu", f"work_dir={work}"], cwd=tmp_path, timeout=160)
    run = _run_dir(work)
    last = load_checkpoint(run / "last.pt")
    assert last["step"] == 20 and last["world_size"] == 2 and len(last["rng"]) == 2
    # every rank hashed its own parameters at each checkpoint; they must agree with each other and with the file
    model = ToyTask(ToyConfig()).build_model()
    model.load_state_dict(last["model"])
    assert last["replica_hashes"] == [parameters_hash(model)] * 2
    # the two ranks trained on different shards with different dropout masks, yet one set of weights
    assert not torch.equal(last["rng"][0]["torch"], last["rng"][1]["torch"])
    assert len(list((run / "tb").glob("events.out.tfevents.*"))) == 1  # rank 0 only
    assert "joined process group: rank 0/2" in res.stdout and "backend gloo" in res.stdout
    assert res.stdout.count("final metrics") == 1  # rank 1 logs warnings only


def test_cpu_processes_relaunches_train_py_under_torchrun(tmp_path: Path) -> None:
    """``trainer.cpu_processes=2`` on a plain ``python train.py``: it reruns itself as two gloo ranks, which
    train (they do not relaunch again), and the run is the same kind of two-rank run as with torchrun."""
    work = tmp_path / "out"
    res = _run([sys.executable, TRAIN, "detector=toy", "trainer=smoke", "trainer.device=cpu", "trainer.cpu_processes=2",
                f"work_dir={work}"], cwd=tmp_path, timeout=160)
    assert "trainer.cpu_processes=2:" in res.stdout and "torch.distributed.run --standalone --nproc_per_node=2" in res.stdout
    last = load_checkpoint(_run_dir(work) / "last.pt")
    assert last["step"] == 20 and last["world_size"] == 2 and len(set(last["replica_hashes"])) == 1
    assert res.stdout.count("trainer.cpu_processes=2:") == 1 and res.stdout.count("final metrics") == 1


def test_relaunch_command_only_when_asked_on_the_cpu_outside_torchrun() -> None:
    from training.launch import relaunch_command

    cmd = relaunch_command(2, "cpu", "train.py", ["detector=toy", "a.b=1"], environ={})
    assert cmd is not None and cmd[1:5] == ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    assert cmd[5] == str(Path("train.py").resolve()) and cmd[6:] == ["detector=toy", "a.b=1"]
    assert relaunch_command(1, "cpu", "train.py", [], environ={}) is None
    assert relaunch_command(2, "cpu", "train.py", [], environ={"WORLD_SIZE": "2"}) is None  # already a rank
    assert relaunch_command(2, "cuda", "train.py", [], environ={}) is None


@pytest.mark.parametrize("detector, extra", [
    ("tanet_ped", ["trainer.steps=4", "trainer.eval_every=4", "trainer.ckpt_every=2",
                   "detector.arch.num_filters=[16,32,64]", "detector.arch.layer_nums=[1,1,1]",
                   "detector.arch.pillar_channels=16", "detector.arch.ta_boost_channels=16",
                   "detector.arch.upsample_filters=16"]),
    ("yolo_person_tiny", ["trainer.steps=4", "trainer.eval_every=4", "trainer.ckpt_every=2"]),
])
def test_torchrun_real_detectors_two_cpu_ranks(tmp_path: Path, detector: str, extra: list) -> None:
    """The real tasks under DDP: data built on rank 0 first, validation on rank 0 only (no collective there),
    and both ranks end with identical weights."""
    work = tmp_path / "out"
    _run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", TRAIN,
          f"detector={detector}", "trainer=smoke", "trainer.device=cpu", f"work_dir={work}", *extra],
         cwd=tmp_path, timeout=400)
    runs = [p.parent for p in (work / "train" / detector).glob("*/last.pt")]
    assert len(runs) == 1
    last = load_checkpoint(runs[0] / "last.pt")
    assert last["step"] == 4 and last["world_size"] == 2
    assert len(set(last["replica_hashes"])) == 1
