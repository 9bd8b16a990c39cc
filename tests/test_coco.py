"""COCO person data (datasets/coco.py): validation and skip counting, the shared writer, the KITTI 2D export, and
COCO AP (evaluation/coco_eval.py)."""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Dict, List

import cv2
import numpy as np
import pytest

from datasets.coco import (CocoFormatError, CocoImageEntry, CocoPersonDataset, export_kitti_2d, image_size,
                           load_coco_person, write_coco_json)
from datasets.sample import Boxes2D
from evaluation.coco_eval import coco_ground_truth, detections_to_results, evaluate_coco, gt_from_records


def _png(path: Path, w: int, h: int, value: int = 40) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), value, np.uint8))


def _json(folder: Path, images: List[Dict[str, Any]], anns: List[Dict[str, Any]],
          cats: Any = None) -> Path:
    p = folder / "ann.json"
    p.write_text(json.dumps({"images": images, "annotations": anns,
                             "categories": cats or [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}]}))
    return p


@pytest.fixture()
def messy(tmp_path: Path) -> Path:
    """Two 100x80 images: every kind of annotation the reader must handle."""
    _png(tmp_path / "img" / "a.png", 100, 80)
    _png(tmp_path / "img" / "b.png", 100, 80)
    images = [{"id": 7, "file_name": "img/a.png", "width": 100, "height": 80},
              {"id": 9, "file_name": "img/b.png", "width": 100, "height": 80}]
    anns = [
        {"id": 1, "image_id": 7, "category_id": 1, "bbox": [10, 10, 20, 40], "iscrowd": 0},    # normal
        {"id": 2, "image_id": 7, "category_id": 1, "bbox": [90, 50, 20, 40], "iscrowd": 0},    # partly outside
        {"id": 3, "image_id": 7, "category_id": 1, "bbox": [150, 10, 20, 20], "iscrowd": 0},   # fully outside
        {"id": 4, "image_id": 7, "category_id": 1, "bbox": [10, 10, 0, 20], "iscrowd": 0},    # w = 0
        {"id": 5, "image_id": 7, "category_id": 1, "bbox": [10, 10, 5, -3], "iscrowd": 0},    # h < 0
        {"id": 6, "image_id": 7, "category_id": 1, "bbox": [50, 5, 30, 30], "iscrowd": 1},    # crowd -> ignore
        {"id": 8, "image_id": 7, "category_id": 3, "bbox": [0, 0, 50, 50], "iscrowd": 0},     # a car
        {"id": 10, "image_id": 9, "category_id": 1, "bbox": [-5, -5, 20, 30], "iscrowd": 0},  # clipped at 0
    ]
    return _json(tmp_path, images, anns)


def test_load_counts_clips_and_skips(messy: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="datasets.coco"):
        records, counts, cat = load_coco_person(messy)
    assert cat["id"] == 1
    assert (counts.clipped, counts.outside, counts.degenerate, counts.other_category, counts.skipped) == (2, 1, 2, 1, 3)
    a, b = records
    assert a.image_id == 7 and a.path == messy.parent / "img" / "a.png"
    np.testing.assert_allclose(a.boxes, [[10, 10, 30, 50], [90, 50, 100, 80]])
    np.testing.assert_array_equal(a.ann_ids, [1, 2])
    np.testing.assert_allclose(a.ignore, [[50, 5, 80, 35]])
    np.testing.assert_allclose(b.boxes, [[0, 0, 15, 25]])
    text = caplog.text
    assert str(messy) in text and "annotation id 3" in text and "outside" in text
    assert "annotation id 4" in text and "annotation id 5" in text and "degenerate" in text


def test_dataset_items_and_images_root(messy: Path, tmp_path: Path) -> None:
    ds = CocoPersonDataset(messy)
    item = ds[0]
    assert item["image"].shape == (80, 100, 3) and item["image"].dtype == np.uint8
    assert item["boxes"].dtype == np.float32 and item["boxes"].shape == (2, 4) and item["ignore"].shape == (1, 4)
    item["boxes"][:] = 0  # a copy: the dataset is not modified
    assert ds.records[0].boxes[0, 2] == 30
    assert len(ds) == 2 and ds.num_boxes() == 3
    with pytest.raises(IndexError):
        ds[2]
    # file names relative to another images root
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    (messy.parent / "ann.json").rename(moved / "ann.json")
    assert len(CocoPersonDataset(moved / "ann.json", images_root=tmp_path)) == 2
    with pytest.raises(FileNotFoundError, match="a.png"):
        CocoPersonDataset(moved / "ann.json")


def test_image_cache_keeps_decoded_images_up_to_its_budget(messy: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import datasets.coco as coco_mod

    reads: List[str] = []
    real = coco_mod.read_image_rgb
    monkeypatch.setattr(coco_mod, "read_image_rgb", lambda p: reads.append(Path(p).name) or real(p))
    one_image = 80 * 100 * 3
    ds = CocoPersonDataset(messy, cache_bytes=one_image)  # room for one of the two images
    first = [ds[i]["image"] for i in (0, 1, 0, 1, 0)]
    assert reads == ["a.png", "b.png", "b.png"]            # a.png decoded once, b.png every time
    assert first[0] is first[2] and not first[0].flags.writeable  # the cached array, read-only
    with pytest.raises(ValueError):
        first[0][0, 0, 0] = 1                              # an in-place edit of a shared image fails loudly
    assert first[1].flags.writeable and np.array_equal(first[1], first[3])
    plain = CocoPersonDataset(messy)
    plain[0]
    assert plain.cache_bytes == 0 and not plain._cache
    with pytest.raises(ValueError, match="cache_bytes"):
        CocoPersonDataset(messy, cache_bytes=-1)


def test_missing_image_file_is_named(tmp_path: Path) -> None:
    _png(tmp_path / "ok.png", 10, 10)
    p = _json(tmp_path, [{"id": 1, "file_name": "ok.png", "width": 10, "height": 10},
                         {"id": 2, "file_name": "gone/missing.png", "width": 10, "height": 10}], [])
    with pytest.raises(FileNotFoundError, match=r"image id 2: file .*gone/missing\.png does not exist"):
        load_coco_person(p)


def test_bad_json_errors(tmp_path: Path) -> None:
    _png(tmp_path / "a.png", 10, 10)
    with pytest.raises(CocoFormatError, match="no category named 'person'"):
        load_coco_person(_json(tmp_path, [{"id": 1, "file_name": "a.png", "width": 10, "height": 10}], [],
                               cats=[{"id": 1, "name": "car"}]))
    with pytest.raises(CocoFormatError, match="no positive width/height"):
        load_coco_person(_json(tmp_path, [{"id": 1, "file_name": "a.png", "width": 0, "height": 10}], []))
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(CocoFormatError, match="not valid JSON"):
        load_coco_person(tmp_path / "broken.json")
    with pytest.raises(FileNotFoundError, match="nope.json"):
        load_coco_person(tmp_path / "nope.json")
    # the json's size disagrees with the file
    ds = CocoPersonDataset(_json(tmp_path, [{"id": 1, "file_name": "a.png", "width": 12, "height": 10}], []))
    with pytest.raises(CocoFormatError, match="is 10x10 but the json says 12x10"):
        ds[0]


def test_writer_round_trip_through_the_reader(tmp_path: Path) -> None:
    _png(tmp_path / "seq" / "0.png", 64, 48)
    _png(tmp_path / "seq" / "1.png", 64, 48)
    boxes = Boxes2D.create(boxes=[[1, 2, 11, 30], [20, 5, 40, 45]], ignore=[False, True],
                           classes=["Pedestrian", "Person_sitting"])
    out = write_coco_json(tmp_path / "coco.json", [CocoImageEntry("seq/0.png", 64, 48, boxes),
                                                   CocoImageEntry("seq/1.png", 64, 48)])
    data = json.loads(out.read_text())
    assert data["categories"] == [{"id": 1, "name": "person", "supercategory": "person"}]
    assert [a["iscrowd"] for a in data["annotations"]] == [0, 1]
    assert data["annotations"][0]["bbox"] == [1.0, 2.0, 10.0, 28.0]
    records, counts, _ = load_coco_person(out)
    np.testing.assert_allclose(records[0].boxes, [[1, 2, 11, 30]])
    np.testing.assert_allclose(records[0].ignore, [[20, 5, 40, 45]])
    assert len(records[1].boxes) == 0 and counts.skipped == 0
    with pytest.raises(ValueError, match="size 0x48"):
        write_coco_json(tmp_path / "bad.json", [CocoImageEntry("seq/0.png", 0, 48)])


def test_kitti_2d_export(tmp_path: Path) -> None:
    root = tmp_path / "kitti" / "training"
    labels = {
        "000000": ["Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01"],
        "000001": ["Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57",
                   "Cyclist 0.00 3 -1.65 676.60 163.95 688.98 193.93 1.86 0.60 2.02 4.59 1.32 45.84 -1.55",
                   "Person_sitting 0.00 0 -1.65 100.00 150.00 140.00 200.00 1.20 0.60 0.80 4.59 1.32 15.84 -1.55",
                   "Pedestrian 0.50 1 -1.65 1200.00 150.00 1260.00 260.00 1.70 0.60 0.80 4.59 1.32 15.84 -1.55",
                   "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10"],
    }
    for fid, rows in labels.items():
        (root / "label_2").mkdir(parents=True, exist_ok=True)
        (root / "label_2" / f"{fid}.txt").write_text("\n".join(rows) + "\n")
        _png(root / "image_2" / f"{fid}.png", 1242, 375)
    out = tmp_path / "export" / "kitti_person.json"
    stats = export_kitti_2d(root / "label_2", root / "image_2", out)
    assert stats == {"images": 2, "person": 2, "ignore": 3, "dropped": 1}
    records, counts, _ = load_coco_person(out)
    assert [r.file_name for r in records] == ["../kitti/training/image_2/000000.png",
                                              "../kitti/training/image_2/000001.png"]
    assert (records[0].width, records[0].height) == (1242, 375) == image_size(root / "image_2" / "000000.png")
    np.testing.assert_allclose(records[0].boxes, [[712.40, 143.00, 810.73, 307.92]], atol=1e-3)
    np.testing.assert_allclose(records[1].boxes, [[1200, 150, 1242, 260]])  # clipped at the image's right edge
    assert counts.clipped == 1 and len(records[1].ignore) == 3  # Cyclist, Person_sitting, DontCare
    (root / "label_2" / "000002.txt").write_text(labels["000000"][0] + "\n")  # a label without its image
    with pytest.raises(FileNotFoundError, match="000002.png"):
        export_kitti_2d(root / "label_2", root / "image_2", out, frame_ids=["000002"])


def test_kitti_sample_export_if_present(tmp_path: Path) -> None:
    """The real KITTI frames of ../shared/data (skipped when absent): 000000's pedestrian is the one person."""
    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_sample" / "training"
    if not (root / "label_2").is_dir():
        pytest.skip(f"needs {root}")
    stats = export_kitti_2d(root / "label_2", root / "image_2", tmp_path / "k.json")
    records, _, _ = load_coco_person(tmp_path / "k.json")
    assert stats["person"] == 1 and len(records[0].boxes) == 1 and len(records[1].ignore) >= 1


# -------------------------------------------------------------------------------------------------- COCOeval


def _gt() -> Any:
    images = [{"id": 1, "width": 200, "height": 150}, {"id": 2, "width": 200, "height": 150}]
    boxes = [np.array([[10, 10, 30, 60], [100, 20, 180, 140]]), np.array([[50, 50, 60, 70]])]
    ignore = [np.zeros((0, 4)), np.array([[150, 0, 200, 40]])]
    return coco_ground_truth(images, boxes, ignore), boxes


def test_cocoeval_identical_predictions_give_ap_one() -> None:
    gt, boxes = _gt()
    dets = [np.column_stack([b[:, :2], b[:, 2:] - b[:, :2], np.full(len(b), 0.9)]) for b in boxes]
    # a detection on the ignore region is neither a true nor a false positive
    dets[1] = np.vstack([dets[1], [155, 5, 40, 30, 0.95]])
    m = evaluate_coco(gt, detections_to_results([1, 2], dets))
    for k in ("AP", "AP50", "AP75", "AP_small", "AP_large", "AR100"):  # areas 1000 and 200 small, 9600 large
        assert m[k] == pytest.approx(1.0), (k, m)
    assert np.isnan(m["AP_medium"])  # no medium ground truth: undefined, not -1


def test_cocoeval_false_positive_and_empty() -> None:
    gt, boxes = _gt()
    dets = [np.array([[10, 10, 20, 50, 0.9], [0, 100, 20, 20, 0.95]]), np.zeros((0, 5))]
    m = evaluate_coco(gt, detections_to_results([1, 2], dets))
    assert 0.0 < m["AP50"] < 1.0
    empty = evaluate_coco(gt, [])
    assert empty["AP50"] == 0.0 and empty["AP_large"] == 0.0 and np.isnan(empty["AP_medium"])
    with pytest.raises(ValueError, match="not in the ground truth"):
        evaluate_coco(gt, detections_to_results([5], [np.array([[0, 0, 1, 1, 0.5]])]))


def test_gt_from_records_matches_the_reader(messy: Path) -> None:
    records, _, _ = load_coco_person(messy)
    gt = gt_from_records(records)
    anns = gt.loadAnns(gt.getAnnIds(imgIds=[7]))
    assert sorted((a["iscrowd"], a["bbox"][2]) for a in anns) == [(0, 10.0), (0, 20.0), (1, 30.0)]
