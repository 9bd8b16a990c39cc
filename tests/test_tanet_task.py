"""TANet-ped training task (training/tanet_task.py) and its data (datasets/lidar_dataset.py).

The data is a tiny simulated split generated once per module into a temporary ``data_root`` (a few seconds).
Runs on one CPU thread (shared machine). The ``train.py`` subprocess is marked slow (tens of seconds with the
paper's widths on two busy cores); :func:`test_trainer_in_process_writes_checkpoint_and_events` is its fast
in-process counterpart.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from typing import Iterator, List

import numpy as np
import pytest
import torch

import configs
from configs.schema import Config, DatasetConfig, TANetPedConfig, TrainerConfig
from datasets.lidar_dataset import (LidarFrameDataset, build_lidar_frames, expand_index, gt_database_key,
                                    load_or_build_gt_database, positives_in_range)
from datasets.sample import Boxes3D
from models.tanet import TANetArch
from training.checkpoint import load_checkpoint
from training.tanet_task import TANetPedTask, bev_image, build_arch, build_loss
from training.trainer import Trainer

REPO = Path(__file__).resolve().parents[1]
#: Very narrow network and short pillars for speed (the loss-halving test uses the trainer=tanet_cpu widths, the
#: slow subprocess test the paper's).
SMALL_ARCH = ["detector.arch.ta_boost_channels=8", "detector.arch.pillar_channels=8",
              "detector.arch.layer_nums=[1,2,2]", "detector.arch.num_filters=[8,16,32]",
              "detector.arch.upsample_filters=16", "detector.arch.psa_reduce_channels=4",
              "detector.max_points_per_pillar=32"]
#: The smoke dataset with sitting people (ignore boxes) and one people-free sequence (hard negatives).
#: (sequence seed 2 is people-free with this ratio; seeds 0 and 1 seat people on chairs: indoor scenes only, the
#: randomised train split's outdoor mix has no chairs).
SIM = ["++dataset.sim.pedestrians.sitting_prob=0.3", "++dataset.sim.crowd.hard_negative_ratio=0.5",
       "++dataset.sim.randomisation.outdoor_prob=0.0",
       "++dataset.sim.crowd.count=[8.0,12.0]",
       "++dataset.sim.furniture.tables_per_100m2=[3.0,5.0]", "++dataset.sim.furniture.chairs_per_table=[2.0,3.0]",
       "++dataset.sim.generation.splits.train={sequences: 3, frames: 4, camera_stride: 0, seed_base: 0}"]


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _conf(data_root: Path, *extra: str, arch: List[str] = SMALL_ARCH) -> Config:
    return configs.to_dataclass(configs.compose_config(["trainer=smoke", f"data_root={data_root}", *SIM,
                                                        *arch, *extra]))


@pytest.fixture(scope="module")
def data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("data")


@pytest.fixture(scope="module")
def task(data_root: Path) -> TANetPedTask:
    return TANetPedTask(_conf(data_root))


@pytest.fixture(scope="module")
def train_set(task: TANetPedTask):
    return task.train_dataset()


@pytest.fixture(scope="module")
def val_set(task: TANetPedTask):
    return task.val_dataset()


# ------------------------------------------------------------------------------------------------ config


def test_arch_loss_and_augment_overrides_reach_the_objects(tmp_path: Path) -> None:
    det = _conf(tmp_path, "detector.loss.box_weight=1.5", "detector.augment.gt_sample_num=3",
                "detector.num_dir_bins=3").detector
    arch = build_arch(det)
    assert arch.num_filters == (8, 16, 32) and arch.layer_nums == (1, 2, 2) and arch.num_dir_bins == 3
    assert arch.ta_reduction == TANetArch().ta_reduction  # not set: the paper's value
    assert build_arch(TANetPedConfig()) == TANetArch()
    loss = build_loss(det)
    assert loss.box_weight == 1.5 and loss.cls_weight == 1.0  # cls_weight: TANetLoss's default
    assert det.augment.build().gt_sample_num == 3 and det.augment.build().flip_prob == 0.5
    with pytest.raises(ValueError, match="detector.augment.flip_prob"):
        configs.compose_config(["detector.augment.flip_prob=1.5"])
    with pytest.raises(ValueError, match=r"dataset\.sim\.crowd\.cuont"):
        configs.compose_config(["+dataset.sim.crowd.cuont=[1,2]"])
    with pytest.raises(ValueError, match=r"dataset\.sim\.lidar\.beams"):
        configs.compose_config(["+dataset.sim.lidar.beams=1.5"])


def test_override_classes_mirror_their_targets() -> None:
    """detector.arch / .augment list exactly the fields of TANetArch (but num_dir_bins and iou_branch, set from
    detector.num_dir_bins and detector.iou_score_alpha, and decorated_channels) and AugmentConfig: no parameter
    without a home, none with two."""
    from configs.schema import TANetArchConfig, TANetAugmentConfig, TANetLossConfig
    from datasets.augment import AugmentConfig
    import inspect
    from models.tanet import TANetLoss

    names = lambda c: {f.name for f in dataclasses.fields(c)}  # noqa: E731
    assert names(TANetArchConfig) == names(TANetArch) - {"num_dir_bins", "iou_branch", "decorated_channels"}
    assert names(TANetAugmentConfig) == names(AugmentConfig)
    assert names(TANetLossConfig) == set(inspect.signature(TANetLoss.__init__).parameters) - {"self"}


def test_sim_config_mapping_and_root() -> None:
    d = DatasetConfig(name="sim", kind="sim", root="/data/sim",
                      sim={"crowd": {"count": [2, 3]}, "generation": {"splits": {"val": {"frames": 7}}}})
    s = d.simulator_config()
    assert s.crowd.count == (2.0, 3.0) and s.generation.splits["val"].frames == 7
    assert s.generation.splits["val"].sequences == 4  # untouched fields keep the simulator's defaults
    assert s.generation.data_root == "/data"
    with pytest.raises(ValueError, match="dataset.root"):
        DatasetConfig(name="sim", kind="sim", root="/data/elsewhere")
    with pytest.raises(ValueError, match="dataset.sim.generation.data_root"):
        DatasetConfig(name="sim", kind="sim", root="/data/sim", sim={"generation": {"data_root": "/x"}})


# -------------------------------------------------------------------------------------------------- data


class _FakeSource:
    """Frames in memory: frame i has ``people[i]`` pedestrians at x = 1, 2, ... m (plus one far outside the
    range) and an ignore box."""

    def __init__(self, people: List[int]) -> None:
        self.people, self.key, self.cache_dir = people, f"fake:{people}", Path("/nonexistent")

    def __len__(self) -> int:
        return len(self.people)

    def frame_id(self, i: int) -> str:
        return f"fake/{i:06d}"

    def labels(self, i: int) -> Boxes3D:
        n = self.people[i]
        boxes = [[1.0 + k, 0.0, 0.35, 0.5, 0.5, 1.7, 0.0] for k in range(n)] + [[30.0, 0.0, 0.35, 0.5, 0.5, 1.7, 0.0],
                                                                                [-2.0, 3.0, 0.35, 0.5, 0.5, 1.7, 0.0]]
        return Boxes3D.create(boxes=np.array(boxes), ignore=[False] * (n + 1) + [True])

    def load(self, i: int):
        return np.zeros((10, 4), np.float32), self.labels(i)


PCR = TANetPedConfig().point_cloud_range


@pytest.mark.parametrize("weight, expected", [(1.0, [0, 1, 2, 3, 4, 5]), (2.0, [0, 1, 1, 2, 3, 3, 4, 5, 5]),
                                               (0.0, [0, 2, 4]), (0.5, [0, 2, 3, 4]), (1.5, [0, 1, 2, 3, 3, 4, 5])])
def test_hard_negative_weight_expands_the_index_deterministically(weight: float, expected: List[int]) -> None:
    ds = LidarFrameDataset([_FakeSource([2, 0, 1, 0, 3, 0])], PCR, hard_negative_weight=weight)
    assert ds.hard_negative.tolist() == [False, True, False, True, False, True]
    assert ds.index.tolist() == expected
    assert [ds[i].frame_id for i in range(len(ds))] == [f"fake/{f:06d}" for f in expected]
    assert all(ds[i].hard_negative == (expected[i] % 2 == 1) for i in range(len(ds)))
    assert ds.num_positives == 6  # the far box (x = 30 m) and the ignore boxes do not count


def test_expand_index_counts_and_rejects_bad_weights() -> None:
    neg = np.arange(1000) % 3 == 0
    for w in (0.0, 0.3, 1.0, 2.7):
        idx = expand_index(neg, w)
        assert int(neg[idx].sum()) == int(np.floor(neg.sum() * w + 1e-9)) and int((~neg[idx]).sum()) == (~neg).sum()
        assert np.all(np.diff(idx) >= 0)
    with pytest.raises(ValueError):
        expand_index(neg, -1.0)
    assert positives_in_range(_FakeSource([0]).labels(0), PCR) == 0
    assert positives_in_range(_FakeSource([3]).labels(0), PCR) == 3


def test_train_items_are_consistent(task: TANetPedTask, train_set) -> None:
    frames = train_set.frames
    assert frames.hard_negative.any() and (~frames.hard_negative).any()  # the sim's people-free sequence
    pcr = np.asarray(task.det.point_cloud_range)
    grid = task.grid
    saw_ignore = saw_pasted = False
    np.random.seed(0)
    for i in range(len(train_set)):
        it = train_set[i]
        fr = frames[i]
        P, T, C = it["features"].shape
        assert C == 10 and T == task.det.max_points_per_pillar and 0 < P <= task.det.max_pillars
        assert it["mask"].shape == (P, T) and it["means"].shape == (P, 3) and it["coords"].shape == (P, 2)
        assert np.all(it["mask"].sum(1) >= 1)
        assert np.all((it["coords"] >= 0) & (it["coords"] < [grid.ny, grid.nx]))
        assert np.all(it["features"][~it["mask"]] == 0)
        b, ign = it["gt_boxes"], it["gt_ignore"]
        assert b.shape == (len(ign), 7) and ign.dtype == bool
        c = b[~ign, :3]
        assert np.all((c >= pcr[:3]) & (c < pcr[3:])), "every positive box lies inside the range"
        n_src_ignore = int(fr.boxes.ignore.sum())
        assert int(ign.sum()) == n_src_ignore, "ignore boxes are carried through augmentation"
        saw_ignore |= n_src_ignore > 0
        if fr.hard_negative:
            assert not (~ign).any(), "hard negatives get no pasted pedestrians"
        else:
            saw_pasted |= (~ign).sum() > positives_in_range(fr.boxes, pcr)
        assert it["frame_id"] == fr.frame_id
    assert saw_ignore and saw_pasted


def test_train_items_are_reproducible_from_the_global_seed(train_set) -> None:
    np.random.seed(5)
    a = train_set[0]
    np.random.seed(5)
    b = train_set[0]
    np.random.seed(6)
    c = train_set[0]
    assert np.array_equal(a["features"], b["features"]) and np.array_equal(a["gt_boxes"], b["gt_boxes"])
    assert not np.array_equal(a["gt_boxes"], c["gt_boxes"])


def test_val_items_are_the_unaugmented_frames(task: TANetPedTask, val_set) -> None:
    from datasets.augment import filter_range

    for i in range(len(val_set)):
        it, fr = val_set[i], val_set.frames[i]
        pts, boxes = filter_range(fr.points, fr.boxes, task.det.point_cloud_range)
        np.testing.assert_array_equal(it["gt_boxes"], boxes.boxes.astype(np.float32))
        np.testing.assert_array_equal(it["gt_ignore"], boxes.ignore)
        np.testing.assert_array_equal(it["points"], pts)
    assert np.array_equal(val_set[0]["features"], val_set[0]["features"])  # deterministic voxelisation


def test_gt_database_is_cached_by_key(task: TANetPedTask, train_set) -> None:
    frames = train_set.frames
    db = train_set.database
    assert db is not None and len(db) > 0
    key = gt_database_key(frames, task.augment_cfg.gt_min_points)
    files = list((frames.cache_dir / "gt_database").glob(f"*_{key}.npz"))
    assert len(files) == 1
    again = load_or_build_gt_database(frames, task.augment_cfg.gt_min_points)
    np.testing.assert_array_equal(again.points, db.points)
    assert gt_database_key(frames, 7) != key
    pcr = np.asarray(task.det.point_cloud_range)
    assert np.all((db.boxes[:, :3] >= pcr[:3]) & (db.boxes[:, :3] < pcr[3:]))
    assert np.all(db.num_points >= task.augment_cfg.gt_min_points)


def test_gt_database_off(data_root: Path) -> None:
    t = TANetPedTask(_conf(data_root, "detector.gt_database=false"))
    assert t.train_dataset().database is None


def test_collate_and_loss_logs(task: TANetPedTask, train_set) -> None:
    np.random.seed(1)
    items = [train_set[0], train_set[1]]
    T = items[0]["mask"].shape[1]
    empty = dict(items[1], features=np.zeros((0, T, 10), np.float32), mask=np.zeros((0, T), bool),
                 means=np.zeros((0, 3), np.float32), coords=np.zeros((0, 2), np.int32))
    batch = task.collate([items[0], empty])
    assert batch["batch_size"] == 2 and batch["coords"][-1].tolist() == [1, 0, 0]  # the padded pillar
    assert batch["frame_ids"] == [items[0]["frame_id"], items[1]["frame_id"]]
    torch.manual_seed(0)
    model = task.build_model()
    loss, logs = task.loss(model, task.collate(items))
    assert torch.isfinite(loss) and loss.requires_grad
    for k in ("loss_cr", "loss_fr", "cls", "box", "dir", "cls_fine", "box_fine", "dir_fine", "num_pos"):
        assert k in logs and not logs[k].requires_grad
    assert float(logs["num_pos"]) > 0


def test_coarse_targets_from_the_worker_equal_those_assigned_in_the_loss(task: TANetPedTask, train_set) -> None:
    """The training set assigns the CR targets (in the DataLoader worker); the loss must see the same tensors it
    would assign itself from the batch's ground truth."""
    from models.tanet import build_targets

    np.random.seed(2)
    items = [train_set[0], train_set[3]]
    assert all("coarse_targets" in it for it in items)
    for it in items:
        ct = it["coarse_targets"]
        assert ct.labels.dtype == np.int8 and ct.dir_targets.dtype == np.int8
        assert len(ct.labels) == len(task.anchors) and (ct.labels == 1).any()
    batch = task.collate(items)
    preds = torch.zeros((2, len(task.anchors), 7))
    a = build_targets(task.assigner, task.anchors, preds, batch["gt_boxes"], batch["gt_ignore"],
                      batch["coarse_targets"])
    b = build_targets(task.assigner, task.anchors, preds, batch["gt_boxes"], batch["gt_ignore"])
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
    with pytest.raises(ValueError, match="precomputed coarse targets"):
        build_targets(task.assigner, task.anchors, preds, batch["gt_boxes"], batch["gt_ignore"],
                      batch["coarse_targets"][:1])
    assert "coarse_targets" not in task.collate([dict(items[0]), {k: v for k, v in items[1].items()
                                                                  if k != "coarse_targets"}])


def test_thirty_steps_on_a_fixed_batch_halve_the_loss(data_root: Path) -> None:
    """Acceptance criterion: 30 AdamW steps on one fixed batch of two augmented simulator frames (with
    pedestrians) at least halve the task's total loss (coarse + fine stage). Network: the widths of
    ``trainer=tanet_cpu``, pillars of the default 100 points."""
    preset = configs.compose_config(["trainer=tanet_cpu"]).detector.arch
    arch = [f"detector.arch.{k}={v}" for k, v in preset.items() if v is not None]
    task = TANetPedTask(_conf(data_root, arch=arch))
    assert task.arch.num_filters == tuple(preset.num_filters)
    ts = task.train_dataset()
    np.random.seed(2)
    positives = [i for i in range(len(ts)) if not ts.frames[i].hard_negative]
    batch = task.collate([ts[positives[0]], ts[positives[-1]]])
    torch.manual_seed(0)
    model = task.build_model().train()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.01)
    losses = []
    for _ in range(30):
        loss, _ = task.loss(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.isfinite(losses).all()
    assert losses[-1] <= 0.5 * losses[0], losses


def test_evaluate_and_bev_image(task: TANetPedTask, val_set) -> None:
    from torch.utils.data import DataLoader

    torch.manual_seed(0)
    model = task.build_model().eval()
    loader = DataLoader(val_set, batch_size=2, collate_fn=task.collate)
    with torch.no_grad():
        m = task.evaluate(model, loader)
        imgs = task.images_for_tensorboard(model, next(iter(loader)))
    assert m["primary"] == m["ap3d@0.25/roi10"] and 0.0 <= m["primary"] <= 1.0
    for k in ("ap3d@0.50/roi10", "ap3d@0.25/roi5", "apbev@0.25/roi10", "precision@0.25/roi10", "loss"):
        assert k in m
    assert m["num_frames"] == len(val_set) and m["num_gt/roi10"] > 0
    assert set(imgs) == {"bev_0", "bev_1"}
    assert all(v.dtype == np.uint8 and v.shape == (500, 500, 3) for v in imgs.values())


def test_bev_image_draws_boxes_in_their_colours() -> None:
    pcr = TANetPedConfig().point_cloud_range
    gt = np.array([[5.0, 2.0, 0.35, 0.6, 0.5, 1.7, 0.3], [-3.0, -4.0, 0.35, 0.6, 0.5, 1.2, 0.0]])
    pred = np.array([[0.0, -6.0, 0.35, 0.6, 0.5, 1.7, 1.0]], np.float32)
    img = bev_image(np.zeros((0, 4), np.float32), gt, np.array([False, True]), pred, np.array([0.9]), pcr)
    green = (img[..., 1] > 200) & (img[..., 0] < 50)
    red = (img[..., 0] > 200) & (img[..., 1] < 100)
    rows, cols = np.nonzero(green)
    # x = 5 (forward) is up, y = 2 (left) is left of the centre column
    assert abs(rows.mean() - (10 - 5) * 25) < 10 and abs(cols.mean() - (10 - 2) * 25) < 10
    rows, cols = np.nonzero(red)
    assert abs(cols.mean() - (10 + 6) * 25) < 20
    assert ((img[..., 0] > 200) & (img[..., 1] > 200) & (img[..., 2] < 50)).any()  # the ignore box, yellow


# ------------------------------------------------------------------------------------------------ trainer


def test_trainer_in_process_writes_checkpoint_and_events(data_root: Path, tmp_path: Path) -> None:
    conf = _conf(data_root)
    tcfg = dataclasses.replace(conf.trainer, steps=3, eval_every=3, ckpt_every=3, device="cpu")
    metrics = Trainer(TANetPedTask(conf), tcfg, tmp_path, seed=0).fit()
    assert "primary" in metrics and "ap3d@0.50/roi10" in metrics
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 3 and (tmp_path / "best.pt").exists()
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))


@pytest.mark.slow
def test_train_py_smoke_subprocess(tmp_path: Path) -> None:
    """``python train.py detector=tanet_ped trainer=smoke`` on a fresh data_root: the tiny simulated dataset is
    generated, 20 steps (paper widths) train, last.pt and TensorBoard events are written."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    env.pop("RANK", None)
    env.pop("WORLD_SIZE", None)
    work = tmp_path / "out"
    res = subprocess.run([sys.executable, str(REPO / "train.py"), "detector=tanet_ped", "trainer=smoke",
                          f"work_dir={work}", f"data_root={tmp_path / 'data'}"], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-4000:]
    runs = list((work / "train" / "tanet_ped").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("smoke-")
    assert load_checkpoint(runs[0] / "last.pt")["step"] == 20
    assert list((runs[0] / "tb").glob("events.out.tfevents.*"))
    assert "GENERATING" in res.stdout and "final metrics" in res.stdout


_KITTI_SAMPLE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_sample"


@pytest.mark.skipif(not (_KITTI_SAMPLE / "training").is_dir(), reason="../shared/data/kitti_sample not present")
def test_sim_to_real_figures_are_logged_at_evaluation(data_root: Path, val_set) -> None:
    """trainer.sim_to_real_kitti_root: every evaluation also runs the sim-to-real check with the model in
    training (its figures match the check's own summary of the same records) and leaves the model in train mode."""
    from evaluation.sim_to_real import scalar_metrics

    t = TANetPedTask(_conf(data_root, f"trainer.sim_to_real_kitti_root={_KITTI_SAMPLE}"))
    torch.manual_seed(0)
    model = t.build_model().train()
    m = t.sim_to_real_metrics(model, _KITTI_SAMPLE)
    assert model.training
    assert set(m) == {f"sim2real/{v}/{k}" for v in ("full", "fov")
                      for k in ("recall", "false_per_sweep", "false_per_sweep_max")}
    assert 0.0 <= m["sim2real/full/recall"] <= 1.0 and m["sim2real/fov/false_per_sweep"] >= 0.0
    assert scalar_metrics({}) == {}
    with pytest.raises(FileNotFoundError, match="sim_to_real_kitti_root"):
        t.sim_to_real_metrics(model, data_root)
