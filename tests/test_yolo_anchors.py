"""Person-shaped YOLO anchors (datasets.yolo_anchors) and the detector.anchors key that carries them."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import configs
from datasets.coco import CocoImageEntry, write_coco_json
from datasets.sample import Boxes2D
from datasets.yolo_anchors import anchors_for_variant, box_sizes, kmeans_anchors, main, mean_best_iou
from runtime.yolo_post import YoloParams


def _tall_boxes(n: int = 600, seed: int = 0) -> np.ndarray:
    """People-like (w, h): three size groups, aspect ~0.3."""
    rng = np.random.default_rng(seed)
    h = rng.choice([40.0, 120.0, 300.0], n) * rng.uniform(0.9, 1.1, n)
    return np.column_stack([h * rng.uniform(0.25, 0.35, n), h])


def test_kmeans_finds_the_size_groups_and_beats_the_darknet_anchors() -> None:
    wh = _tall_boxes()
    c = kmeans_anchors(wh, 3)
    assert c[:, 1] == pytest.approx([40.0, 120.0, 300.0], rel=0.06)  # sorted by area
    assert np.all(c[:, 0] / c[:, 1] < 0.4)
    assert mean_best_iou(wh, c) > 0.75 > mean_best_iou(wh, np.array(YoloParams.yolov4_tiny().anchors))
    assert kmeans_anchors(wh, 3, seed=1) == pytest.approx(c, rel=0.02)  # the groups, whatever the start


def test_anchors_fill_the_used_slots_of_each_variant() -> None:
    wh = _tall_boxes()
    tiny = anchors_for_variant(wh, "yolov4-tiny")
    assert tiny.shape == (6, 2) and np.all(tiny[0] == tiny[1])  # slot 0 is used by no head: a copy
    assert np.all(np.diff(tiny[1:].prod(axis=1)) > 0)
    assert anchors_for_variant(wh, "yolov4").shape == (9, 2)
    with pytest.raises(ValueError, match="3 boxes for 5 anchors"):
        kmeans_anchors(wh[:3], 5)


def test_box_sizes_are_letterboxed_and_the_cli_prints_an_override(tmp_path: Path, capsys) -> None:
    entries = [CocoImageEntry(file_name=f"{i}.png", width=640, height=480,
                              boxes=Boxes2D.create(np.array([[10.0, 10.0, 40.0, 130.0]]))) for i in range(8)]
    path = write_coco_json(tmp_path / "coco.json", entries)
    wh = box_sizes(path, 320)
    assert wh.shape == (8, 2) and wh[0] == pytest.approx([15.0, 60.0])  # scale 320 / 640
    assert main(["--json", str(path), "--variant", "yolov4-tiny", "--input-size", "320"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["boxes"] == 8 and out["mean_best_iou"] == pytest.approx(1.0)
    assert out["override"].startswith("detector.anchors=[15,60,15,60,")


def test_detector_anchors_reach_the_task_and_are_checked(tmp_path: Path) -> None:
    from training.yolo_task import YoloPersonTask

    anchors = "[5,20,5,20,10,40,20,80,40,160,80,320]"
    cfg = configs.to_dataclass(configs.compose_config(["detector=yolo_person_tiny", f"detector.anchors={anchors}"]))
    assert YoloPersonTask(cfg).params.anchors[2] == (10.0, 40.0)
    with pytest.raises(ValueError, match="detector.anchors"):
        configs.to_dataclass(configs.compose_config(["detector=yolo_person_tiny", "detector.anchors=[5,20]"]))
    with pytest.raises(ValueError, match="detector.anchors"):
        configs.to_dataclass(configs.compose_config([
            "detector=yolo_person_tiny", "detector.anchors=[5,20,5,20,10,40,20,80,40,160,80,-1]"]))
