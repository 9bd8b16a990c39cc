"""KITTI tracking benchmark mode (evaluation.kitti_tracking) on one dev sequence; skipped without shared data."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_tracking_dev"
pytestmark = pytest.mark.shared_data


@pytest.fixture(scope="module")
def root() -> Path:
    if not DATA.exists():
        pytest.skip(f"shared data not available: {DATA}")
    return DATA


def test_kitti_mode_one_sequence(root: Path, tmp_path: Path) -> None:
    from evaluation.kitti_tracking import format_table, main

    out = tmp_path / "r.json"
    assert main(["--kitti-root", str(root), "--sequences", "0015", "--configs", "ab3dmot", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["input"] == "detections" and res["meta"]["ego_motion_compensation"] is False
    r = res["ab3dmot"]["3d@0.25"]
    assert 0.0 < r["sAMOTA"] <= 1.0 and 0.0 < r["best"]["mota"] <= 1.0 and r["best"]["num_gt"] > 0
    assert r["best"]["recall"] > 0.3 and r["frames"]["0015"]["frames"] == 376
    assert set(res["ab3dmot"]) == {"3d@0.25", "3d@0.50", "2d@0.50"}
    assert "ab3dmot" in format_table(res)


def test_ground_truth_ignores_and_projection(root: Path) -> None:
    from datasets.kitti import KittiTrackingSequence
    from evaluation.kitti_tracking import ground_truth_frames, project_boxes

    seq = KittiTrackingSequence(root, "0015")
    gt = ground_truth_frames(seq)
    n_counted = sum(int((~f.ignore).sum()) for f in gt.values())
    n_all = sum(len(f) for f in gt.values())
    assert 0 < n_counted < n_all <= 752 + 200  # truncated / occluded pedestrians become ignore boxes
    assert any(f.dontcare is not None and len(f.dontcare) for f in gt.values())
    # Projecting the 3D ground truth reproduces the labelled 2D boxes of untruncated pedestrians roughly.
    f = next(f for f in gt.values() if (~f.ignore).any())
    k = ~f.ignore
    from runtime.nms import iou_2d_xyxy
    iou = np.diag(iou_2d_xyxy(project_boxes(f.boxes[k], seq.calib), f.boxes2d[k]))
    assert (iou > 0.5).all(), iou


def test_tracking_result_files_and_missing_or_empty(root: Path, tmp_path: Path, caplog) -> None:
    from datasets.kitti import KittiTrackingSequence
    from evaluation.kitti_tracking import evaluate_kitti_tracking

    # The ground truth written as a KITTI tracking result scores perfectly in 3D.
    lines = [ln for ln in (root / "label_02" / "0010.txt").read_text().splitlines() if " Pedestrian " in ln]
    (tmp_path / "0010.txt").write_text("\n".join(ln + " 0.9" for ln in lines) + "\n")
    res = evaluate_kitti_tracking(root, tmp_path, ["0010"])
    r = res["results"]["3d@0.25"]["operating_point"]
    assert res["meta"]["input"] == "tracking_results"
    assert r["mota"] == pytest.approx(1.0) and r["ids"] == 0 and r["precision"] == 1.0
    # An empty detection file: recall 0, logged.
    (tmp_path / "0010.txt").write_text("")
    res = evaluate_kitti_tracking(root, tmp_path, ["0010"], configs=["thesis"])
    assert res["thesis"]["3d@0.25"]["operating_point"]["recall"] == 0.0
    assert "no detections" in caplog.text
    assert len(KittiTrackingSequence(root, "0010").frames) == 294


def test_cli_refuses_missing_inputs(tmp_path: Path, capsys) -> None:
    from evaluation.kitti_tracking import main

    for argv, msg in (([" --kitti-root", str(tmp_path / "nope")], "no such folder"),
                      (["--kitti-root", str(tmp_path)], "no label_02/")):
        with pytest.raises(SystemExit) as e:
            main([a.strip() for a in argv])
        assert e.value.code == 2 and msg in capsys.readouterr().err
    (tmp_path / "label_02").mkdir()
    (tmp_path / "label_02" / "0001.txt").write_text("")
    with pytest.raises(SystemExit):
        main(["--kitti-root", str(tmp_path), "--dets", str(tmp_path / "dets")])
    assert "--dets" in capsys.readouterr().err
    (tmp_path / "dets").mkdir()
    with pytest.raises(SystemExit):
        main(["--kitti-root", str(tmp_path), "--dets", str(tmp_path / "dets")])
    assert "calib/0001.txt is missing" in capsys.readouterr().err


def test_cli_refuses_configs_for_result_files(root: Path, tmp_path: Path, capsys) -> None:
    from evaluation.kitti_tracking import main

    lines = [ln for ln in (root / "label_02" / "0010.txt").read_text().splitlines() if " Pedestrian " in ln]
    (tmp_path / "0010.txt").write_text("\n".join(ln + " 0.9" for ln in lines) + "\n")
    with pytest.raises(SystemExit):
        main(["--kitti-root", str(root), "--dets", str(tmp_path), "--sequences", "0010", "--configs", "ab3dmot"])
    assert "tracking results" in capsys.readouterr().err
    out = tmp_path / "r.json"
    assert main(["--kitti-root", str(root), "--dets", str(tmp_path), "--sequences", "0010", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "FP" in table and "FN" in table and "GT" in table


def test_kitti_ped_beats_ab3dmot_on_the_dev_sequences(root: Path) -> None:
    """The kitti_ped preset's acceptance on the dev sequences (docs/tracker.md): >= 3 sAMOTA points above ab3dmot
    at 3D IoU 0.25 and 0.5, no more ID switches."""
    from evaluation.kitti_tracking import evaluate_kitti_tracking

    res = evaluate_kitti_tracking(root, root / "detections" / "pointrcnn_Pedestrian", ["0001", "0010", "0015"],
                                  ["ab3dmot", "kitti_ped"])
    for key in ("3d@0.25", "3d@0.50"):
        a, k = res["ab3dmot"][key], res["kitti_ped"][key]
        assert k["sAMOTA"] >= a["sAMOTA"] + 0.03, key
        assert k["best"]["ids"] <= a["best"]["ids"], key


def test_hydra_sweep_writes_one_table(root: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    sweep = tmp_path / "sweep"
    res = subprocess.run([sys.executable, str(repo / "eval.py"), "-m", f"eval.kitti_tracking_root={root}",
                          "eval.kitti_tracking_sequences=[0015]", "runtime/tracker=ab3dmot",
                          "runtime.tracker.lost_max_age_s=0,2", f"hydra.sweep.dir={sweep}",
                          f"work_dir={tmp_path / 'work'}"], capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    table = (sweep / "sweep_table.md").read_text()
    assert "runtime.tracker.lost_max_age_s=0" in table and "runtime.tracker.lost_max_age_s=2" in table
    assert "best (mean sAMOTA" in table
    for job in ("0", "1"):
        r = json.loads((sweep / job / "kitti_tracking.json").read_text())
        assert r["runtime.tracker"]["3d@0.25"]["sAMOTA"] > 0.5
