"""The demo's val-split choice of the fusion's LiDAR near bound (evaluation.fusion_choice) and its job runner."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from evaluation.fusion_choice import FUSED_ROW, KEY, NO_LIDAR_RANGE_ROW, choose_lidar_range

ROOT = Path(__file__).resolve().parents[1]


def _row(name: str, tp: int, fp: int, fn: int, frames: str = "camera") -> dict:
    return {"row": name, "frames": frames, KEY: {"tp": tp, "fp": fp, "fn": fn, "recall": tp / (tp + fn),
                                                 "precision": tp / (tp + fp)}}


def _metrics(rule: tuple[int, int, int], off: tuple[int, int, int], split: str = "val") -> dict:
    return {"meta": {"split": split}, "ablation": [_row("LiDAR only", 1, 1, 1), _row(FUSED_ROW, *rule),
                                                   _row(NO_LIDAR_RANGE_ROW, *off)]}


def test_the_rule_is_dropped_only_when_that_raises_the_fused_f1() -> None:
    better = choose_lidar_range(_metrics(rule=(80, 20, 20), off=(90, 22, 10)))
    assert better["overrides"] == ["runtime.fusion.enable_lidar_range=false"]
    assert better["f1_no_rule"] > better["f1_rule"]
    assert better["recall_rule"] == pytest.approx(0.8) and better["recall_no_rule"] == pytest.approx(0.9)
    # more recall bought with more false boxes than it gains: the thesis rule stays
    worse = choose_lidar_range(_metrics(rule=(80, 20, 20), off=(85, 60, 15)))
    assert worse["overrides"] == [] and worse["f1_no_rule"] < worse["f1_rule"]
    tie = choose_lidar_range(_metrics(rule=(80, 20, 20), off=(80, 20, 20)))
    assert tie["overrides"] == []


def test_bad_metrics_name_the_file_and_the_missing_row() -> None:
    with pytest.raises(ValueError, match="test split"):
        choose_lidar_range(_metrics((1, 1, 1), (1, 1, 1), split="test"), "m.json")
    m = _metrics((1, 1, 1), (1, 1, 1))
    m["ablation"] = m["ablation"][:2]
    with pytest.raises(ValueError, match="m.json: no ablation row 'no lidar range'"):
        choose_lidar_range(m, "m.json")
    with pytest.raises(ValueError, match="no 'ablation' list"):
        choose_lidar_range({"meta": {"split": "val"}}, "m.json")
    # rows of all frames do not count: the rule only acts on camera frames
    m = {"meta": {"split": "val"}, "ablation": [_row(FUSED_ROW, 1, 1, 1, "all"), _row(NO_LIDAR_RANGE_ROW, 2, 1, 1)]}
    with pytest.raises(ValueError, match="no ablation row 'fused'"):
        choose_lidar_range(m)


def _demo_module():
    spec = importlib.util.spec_from_file_location("demo_script", ROOT / "scripts" / "demo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_jobs_run_together_each_to_its_log_and_a_failure_names_its_log(tmp_path: Path) -> None:
    demo = _demo_module()
    code = "import time; time.sleep(0.5); print('{}')"
    jobs = [([sys.executable, "-c", code.format(n)], tmp_path / f"{n}.log") for n in ("a", "b")]
    res = demo._run_many(jobs)
    assert [Path(r["log"]).read_text() for r in res] == ["a\n", "b\n"]
    assert all(0.4 < r["wall_s"] for r in res)
    bad = [([sys.executable, "-c", "print('ok')"], tmp_path / "ok.log"),
           ([sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"], tmp_path / "bad.log")]
    with pytest.raises(RuntimeError, match=r"exited with 3; last lines of .*bad\.log:\nboom"):
        demo._run_many(bad)
