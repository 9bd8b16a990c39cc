"""EMA weights (training.ema, trainer.ema_decay): the average's math, what the trainer evaluates, stores and
resumes, and what export loads."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from torch import nn

from configs.schema import ToyConfig, TrainerConfig
from training.checkpoint import inference_weights, load_checkpoint
from training.ema import ModelEMA
from training.toy_task import ToyTask
from training.trainer import Trainer

from tests.test_trainer import CrashingToy, same_state, tcfg


def _net() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))


def test_ema_follows_the_ramped_formula_and_copies_integer_buffers() -> None:
    model = _net()
    ema = ModelEMA(model, decay=0.9, ramp_steps=2.0)
    expected = {k: v.clone() for k, v in model.state_dict().items()}
    for t in range(1, 6):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn_like(p))
        model.train()(torch.randn(8, 3))  # moves the BatchNorm running statistics and num_batches_tracked
        d = 0.9 * (1.0 - math.exp(-t / 2.0))
        assert ema.current_decay() == pytest.approx(d)
        ema.update(model)
        for k, v in model.state_dict().items():
            expected[k] = d * expected[k] + (1 - d) * v if v.dtype.is_floating_point else v.clone()
    got = ema.module.state_dict()
    for k, v in expected.items():
        assert torch.allclose(got[k], v, atol=1e-6), k
    assert int(got["1.num_batches_tracked"]) == 5 and ema.updates == 5
    assert not any(p.requires_grad for p in ema.module.parameters()) and not ema.module.training
    assert not torch.equal(got["0.weight"], model.state_dict()["0.weight"])  # an average, not a copy


def test_ema_state_round_trip_and_bad_arguments() -> None:
    model = _net()
    a = ModelEMA(model, 0.99, 10)
    for _ in range(3):
        a.update(model)
    b = ModelEMA(_net(), 0.99, 10)
    b.load_state_dict(a.state_dict())
    assert b.updates == 3 and same_state(a.module.state_dict(), b.module.state_dict())
    with pytest.raises(ValueError, match="decay"):
        ModelEMA(model, 1.0, 10)
    with pytest.raises(ValueError, match="ramp_steps"):
        ModelEMA(model, 0.9, 0)


def test_trainer_config_rejects_bad_ema_values() -> None:
    with pytest.raises(ValueError, match="trainer.ema_decay"):
        TrainerConfig(ema_decay=1.0)
    with pytest.raises(ValueError, match="trainer.ema_ramp_steps"):
        TrainerConfig(ema_ramp_steps=0)


def test_trainer_evaluates_and_stores_the_ema_weights(tmp_path: Path) -> None:
    toy = ToyConfig(n_train=100)
    t = Trainer(ToyTask(toy), tcfg(steps=20, eval_every=20, ema_decay=0.9, ema_ramp_steps=5), tmp_path, seed=0)
    metrics = t.fit()
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["ema"]["updates"] == 20
    assert not same_state(ckpt["ema"]["model"], ckpt["model"])
    assert same_state(inference_weights(ckpt), ckpt["ema"]["model"])
    # the logged metrics are those of the EMA weights, not of the raw ones
    task = ToyTask(toy)
    on = {}
    for name, weights in (("ema", ckpt["ema"]["model"]), ("raw", ckpt["model"])):
        m = task.build_model()
        m.load_state_dict(weights)
        loader = torch.utils.data.DataLoader(task.val_dataset(), batch_size=8, collate_fn=task.collate)
        with torch.no_grad():
            on[name] = task.evaluate(m.eval(), loader)
    assert metrics["mse"] == pytest.approx(on["ema"]["mse"], rel=1e-9)
    assert metrics["mse"] != pytest.approx(on["raw"]["mse"], rel=1e-6)


def test_without_ema_the_checkpoint_exports_the_trained_weights(tmp_path: Path) -> None:
    Trainer(ToyTask(ToyConfig()), tcfg(steps=10), tmp_path, seed=0).fit()
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["ema"] is None and same_state(inference_weights(ckpt), ckpt["model"])


def test_resume_continues_the_ema_bit_for_bit(tmp_path: Path) -> None:
    toy = ToyConfig(n_train=100)
    cfg = tcfg(steps=30, ema_decay=0.95, ema_ramp_steps=4)
    Trainer(ToyTask(toy), cfg, tmp_path / "a", seed=3).fit()
    with pytest.raises(RuntimeError, match="simulated crash"):
        Trainer(CrashingToy(toy, crash_at=16), cfg, tmp_path / "b", seed=3).fit()  # checkpoint at step 10
    assert load_checkpoint(tmp_path / "b" / "last.pt")["ema"]["updates"] == 10
    Trainer(ToyTask(toy), cfg, tmp_path / "b", seed=3).fit()
    a, b = (load_checkpoint(tmp_path / r / "last.pt") for r in "ab")
    assert b["ema"]["updates"] == 30 and same_state(a["ema"], b["ema"]) and same_state(a["model"], b["model"])


def test_export_loads_the_ema_weights() -> None:
    import dataclasses

    from configs.schema import YoloPersonConfig
    from deploy.export_yolo import load_yolo
    from models.yolo import build_yolo

    det = YoloPersonConfig(name="yolo_person_tiny", variant="yolov4-tiny")
    raw, avg = build_yolo("yolov4-tiny", 1), build_yolo("yolov4-tiny", 1)
    with torch.no_grad():
        for p in avg.parameters():
            p.add_(1.0)
    ckpt = {"step": 7, "model": raw.state_dict(), "ema": {"model": avg.state_dict(), "updates": 7},
            "config": {"detector": dataclasses.asdict(det)}}
    loaded = load_yolo(ckpt, "fake.pt").model
    assert same_state(loaded.state_dict(), avg.state_dict())
    ckpt["ema"] = None
    assert same_state(load_yolo(ckpt, "fake.pt").model.state_dict(), raw.state_dict())


def test_run_hash_ignores_the_ema_keys_only_while_the_ema_is_off() -> None:
    """Run folders made before trainer.ema_* existed keep their hash (EMA off trains exactly as before); an
    enabled EMA or another ramp is part of the hash."""
    import dataclasses as dc

    from training.checkpoint import config_hash

    def cfg(**kw):
        return {"task": "toy", "seed": 0, "trainer": dc.asdict(TrainerConfig(**kw))}

    before = cfg()
    del before["trainer"]["ema_decay"], before["trainer"]["ema_ramp_steps"]  # a config from before the keys
    assert config_hash(cfg()) == config_hash(before)
    assert config_hash(cfg(ema_decay=0.998)) != config_hash(cfg())
    assert config_hash(cfg(ema_decay=0.998, ema_ramp_steps=200)) != config_hash(cfg(ema_decay=0.998))
    assert config_hash(cfg(steps=7)) != config_hash(cfg())
