"""DataLoader worker thread limits (training/workers.py): OpenCV's pool after the parent used it (a fork hazard)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# The parent uses OpenCV's thread pool, then trains the toy task with a worker whose samples run OpenCV and
# report its thread count: one, without any cv2.setNumThreads call in the worker (such a call in a forked worker
# of a parent whose pool ran hung for ever: the YOLO dataset's old per-sample limit did that).
_SCRIPT = textwrap.dedent("""
    import sys
    import cv2, numpy as np, torch
    from configs.schema import ToyConfig, TrainerConfig
    from training.toy_task import ToyTask
    from training.trainer import Trainer

    big = np.random.default_rng(0).integers(0, 255, (1500, 1500, 3), dtype=np.uint8)
    for _ in range(3):
        cv2.GaussianBlur(cv2.resize(big, (900, 900)), (11, 11), 3)  # the pool now runs
    assert cv2.getNumThreads() > 1, cv2.getNumThreads()
    parent_threads = cv2.getNumThreads()

    class CvSamples(torch.utils.data.Dataset):
        def __init__(self, base):
            self.base = base
        def __len__(self):
            return len(self.base)
        def __getitem__(self, i):
            cv2.resize(big, (700, 700))
            return {**self.base[i], "cv2_threads": torch.tensor(cv2.getNumThreads())}

    seen = []

    class CvToy(ToyTask):
        def train_dataset(self):
            return CvSamples(super().train_dataset())
        def loss(self, model, batch):
            seen.extend(batch.pop("cv2_threads").tolist())
            return super().loss(model, batch)

    cfg = TrainerConfig(steps=4, batch_size=4, eval_every=4, ckpt_every=4, log_every=2, num_workers=1,
                        device="cpu", tensorboard=False)
    Trainer(CvToy(ToyConfig(n_train=32)), cfg, sys.argv[1], seed=0).fit()
    assert seen and set(seen) == {1}, seen
    assert cv2.getNumThreads() == parent_threads  # the parent got its pool back
    print("ok", len(seen))
""")


def test_workers_start_with_one_opencv_thread_after_the_parent_used_the_pool(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env.pop("OMP_NUM_THREADS", None)
    res = subprocess.run([sys.executable, "-c", _SCRIPT, str(tmp_path / "run")], cwd=REPO, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=180)
    assert res.returncode == 0 and "ok 16" in res.stdout, res.stdout[-3000:]
