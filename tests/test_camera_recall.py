"""evaluation.camera_recall: recall at IoU 0.5 by COCO size class and false boxes per image."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from datasets.coco import CocoImageEntry, write_coco_json
from datasets.sample import Boxes2D
from evaluation.camera_recall import main, match_image, summarise


def test_match_image_finds_best_score_per_person_and_false_boxes() -> None:
    gt = np.array([[0, 0, 10, 20], [100, 100, 140, 200]], float)
    ignore = np.array([[300, 300, 320, 340]], float)
    boxes = np.array([[0, 0, 10, 20],        # person 0, IoU 1
                      [0, 0, 10, 12],        # person 0, IoU 0.6, higher score
                      [100, 100, 140, 140],  # person 1, IoU 0.4: not a match, and false
                      [300, 300, 320, 340],  # on the ignore region: neither found nor false
                      [500, 500, 510, 520]], float)  # false
    scores = np.array([0.3, 0.9, 0.8, 0.7, 0.2])
    best_score, best_iou, false = match_image(gt, ignore, boxes, scores)
    np.testing.assert_allclose(best_score, [0.9, 0.0])
    np.testing.assert_allclose(best_iou, [1.0, 0.4])
    np.testing.assert_allclose(sorted(false), [0.2, 0.8])
    # No detections / no people.
    bs, bi, fs = match_image(gt, np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0))
    assert bs.tolist() == [0.0, 0.0] and bi.tolist() == [0.0, 0.0] and len(fs) == 0
    bs, _, fs = match_image(np.zeros((0, 4)), np.zeros((0, 4)), boxes[:1], scores[:1])
    assert len(bs) == 0 and fs.tolist() == [0.3]
    with pytest.raises(ValueError, match="2 boxes but 1 scores"):
        match_image(gt, ignore, boxes[:2], scores[:1])


def test_summarise_splits_by_coco_size() -> None:
    areas = np.array([10 * 20, 31 * 31, 40 * 40, 200 * 100])  # small, small, medium, large
    best_score = np.array([0.0, 0.3, 0.6, 0.9])
    best_iou = np.array([0.1, 0.6, 0.7, 0.9])
    rep = summarise(areas, best_score, best_iou, np.array([0.1, 0.3, 0.7]), images=2, score_cuts=[0.05, 0.5])
    s, m, lg = (rep["by_size"][k] for k in ("small", "medium", "large"))
    assert (s["people"], m["people"], lg["people"]) == (2, 1, 1) and s["share"] == 0.5
    assert s["recall@0.5"] == {"0.05": 0.5, "0.5": 0.0} and lg["recall@0.5"] == {"0.05": 1.0, "0.5": 1.0}
    assert s["median_best_iou"] == pytest.approx(0.35)
    assert rep["recall@0.5"] == {"0.05": 0.75, "0.5": 0.5}
    assert rep["false_per_image"] == {"0.05": 1.5, "0.5": 0.5}


def test_the_cli_names_a_missing_export(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    assert main(["--export-dir", str(tmp_path / "nope"), "--json", str(tmp_path / "coco.json")]) == 2
    assert "yolo_person.onnx" in caplog.text


def write_coco(folder: Path, images: list, boxes: list) -> Path:
    """A COCO person json (the project's writer, :func:`datasets.coco.write_coco_json`) for ``images`` (RGB uint8),
    written as PNGs beside it, with per-image ``(N, 4)`` x1, y1, x2, y2 boxes."""
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for i, (im, bx) in enumerate(zip(images, boxes), start=1):
        cv2.imwrite(str(folder / f"{i}.png"), cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
        boxes2d = Boxes2D.create(np.asarray(bx).reshape(-1, 4))
        entries.append(CocoImageEntry(f"{i}.png", im.shape[1], im.shape[0], boxes2d))
    return write_coco_json(folder / "coco.json", entries)
