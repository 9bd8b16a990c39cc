"""runtime.replay and its file CLI datasets.replay: a tiny simulated robot-format sequence replayed with oracle
fake detectors."""
from __future__ import annotations

from _isolation import block_prelude

import csv
import dataclasses
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from runtime.pipeline import Pipeline
from datasets.replay import main, read_sequence
from runtime.replay import CSV_COLUMNS, replay

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 6


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    """6 simulated frames (cameras 160 x 120 on every frame) written in the robot format."""
    from datasets.robot_format import RobotSequenceWriter
    from datasets.sim.config import small_test_config
    from datasets.sim.simulator import SequenceSimulator

    cfg = small_test_config(frames=N_FRAMES, width=160, height=120, people=(4.0, 6.0))
    # seed 12: five people 2.5-9 m from the robot in every frame (with the simulator's clutter props, the earlier
    # seed 5 put three of its five beyond the LiDAR detector's 10 m range)
    sim = SequenceSimulator(cfg, seed=12, frames=N_FRAMES, camera_stride=1, name="replay_seq")
    root = tmp_path_factory.mktemp("robot")
    with RobotSequenceWriter(root, "replay_seq", sim.rig) as w:
        for f in sim:
            w.write(f.sample)
    return root / "replay_seq"


class Oracle:
    """Fake detectors that answer with the sequence's labels (keyed by point count / image hash)."""

    def __init__(self, seq_dir: Path) -> None:
        from datasets.robot_format import RobotSequence

        self.boxes3d, self.boxes2d = {}, {}
        for s in RobotSequence(seq_dir):
            self.boxes3d[len(s.points)] = s.boxes.positives.boxes
            for c in s.cameras:
                self.boxes2d[hashlib.md5(c.image.tobytes()).hexdigest()] = c.boxes2d.boxes

    def det3d(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = self.boxes3d[len(points)]
        return b, np.full(len(b), 0.9)

    def det2d(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for im in images:
            b = self.boxes2d[hashlib.md5(im.tobytes()).hexdigest()]
            out.append((b, np.full(len(b), 0.8)))
        return out


def _runtime_cfg() -> dict:
    from configs.schema import RuntimeConfig

    return dataclasses.asdict(RuntimeConfig())


def test_replay_writes_tracks_images_and_summary(sequence: Path, tmp_path: Path) -> None:
    oracle = Oracle(sequence)
    rig, frames = read_sequence(sequence)
    with Pipeline.from_config(_runtime_cfg(), rig, oracle.det3d, oracle.det2d) as p:
        summary = replay(frames, p, tmp_path)
    assert summary["frames"] == N_FRAMES and summary["skips"] == {}
    with open(tmp_path / "tracks.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == summary["track_rows"] >= 3 * N_FRAMES
    last = [r for r in rows if int(r["frame"]) == N_FRAMES - 1]
    assert len({r["id"] for r in last}) == len(last) >= 3
    assert all(np.isfinite(float(r[k])) for r in rows for k in ("x", "y", "vx", "confidence"))
    pngs = sorted((tmp_path / "bev").glob("*.png"))
    assert [p.stem for p in pngs] == [f"{i:06d}" for i in range(N_FRAMES)]
    img = cv2.imread(str(pngs[-1]))
    assert img.shape == (800, 800, 3) and (img.reshape(-1, 3).max(axis=1) > 0).mean() > 0.01
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert set(saved["latency_ms"]) == {"det3d", "det2d", "conversion", "fusion", "tracking", "total"}


def test_replay_cli_wiring(sequence: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """The CLI with Pipeline.from_export replaced by the oracle pipeline: --lidar-only, --frames, --video."""
    oracle = Oracle(sequence)
    seen = {}

    def fake_from_export(export_dir, rig=None, enable_lidar=None, enable_camera=None):
        seen.update(export_dir=export_dir, enable_lidar=enable_lidar, enable_camera=enable_camera)
        return Pipeline.from_config(_runtime_cfg(), rig, oracle.det3d, oracle.det2d, enable_lidar=enable_lidar,
                                    enable_camera=enable_camera)

    monkeypatch.setattr(Pipeline, "from_export", staticmethod(fake_from_export))
    out = tmp_path / "out"
    assert main(["--export-dir", str(tmp_path), "--sequence", str(sequence), "--out", str(out), "--frames", "3",
                 "--lidar-only", "--video"]) == 0
    assert seen == {"export_dir": tmp_path, "enable_lidar": True, "enable_camera": False}
    text = capsys.readouterr().out
    assert "p95 ms" in text and "det3d" in text and "det2d" not in text and "3 frames" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 3 and summary["camera"] is False
    assert (out / "bev.mp4").is_file() or (out / "bev").is_dir()


def test_replay_cli_without_onnx_files_fails_clearly(sequence: Path, tmp_path: Path) -> None:
    (tmp_path / "runtime.json").write_text(json.dumps(_runtime_cfg()))
    with pytest.raises(FileNotFoundError, match="yolo_person.onnx"):
        main(["--export-dir", str(tmp_path), "--sequence", str(sequence), "--out", str(tmp_path / "o"),
              "--camera-only", "--no-bev"])


_CHILD = block_prelude() + r"""
import numpy as np
from runtime.pipeline import Pipeline
from datasets.replay import read_sequence
from runtime.replay import replay
rig, frames = read_sequence(sys.argv[1], 2)
det3d = lambda p: (np.array([[5.0, 0, -0.1, 0.8, 0.6, 1.7, 0]]), np.array([0.9]))
det2d = lambda ims: [(np.zeros((0, 4)), np.zeros(0)) for _ in ims]
with Pipeline.from_config(__CFG__, rig, det3d, det2d) as p:
    s = replay(frames, p, sys.argv[2], bev=True)
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "open3d"))
assert not leaked, leaked
print("FRAMES", s["frames"])
"""


def test_replay_path_needs_no_torch_or_open3d(sequence: Path, tmp_path: Path) -> None:
    child = _CHILD.replace("__CFG__", repr(_runtime_cfg()))
    proc = subprocess.run([sys.executable, "-c", child, str(sequence), str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.split("FRAMES")[1]) == 2


def test_replay_of_a_rosbag(tmp_path: Path, monkeypatch) -> None:
    """--bag: the bag is imported into OUT/bag_import/<stem> (reused on a second run), then replayed."""
    pytest.importorskip("rosbags")
    sys.path.insert(0, str(ROOT / "tests"))
    from test_rosbag_import import _cloud, _image, _write_bag

    rng = np.random.default_rng(0)
    msgs = []
    for i in range(3):
        t = 50.0 + 0.1 * i
        msgs.append(("/ouster/points", "sensor_msgs/msg/PointCloud2", t,
                     _cloud(t, np.column_stack([rng.uniform(-5, 5, (200, 3)),  # intensity in the detector's 0..1
                                                             rng.uniform(0, 1, 200)]).astype(np.float32))))
        for k in range(5):
            msgs.append((f"/cam{k}/color/image_raw", "sensor_msgs/msg/Image", t,
                         _image(t, rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), "rgb8")))
            msgs.append((f"/cam{k}/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", t,
                         _image(t, np.full((480, 640), 2500, np.uint16), "16UC1")))
    bag = _write_bag(tmp_path / "run1", True, msgs)
    calls = []

    def fake_from_export(export_dir, rig=None, enable_lidar=None, enable_camera=None):
        det3d = lambda p: (np.array([[4.0, 0, -0.1, 0.8, 0.6, 1.7, 0]]), np.array([0.9]))  # noqa: E731
        def det2d(ims):
            calls.append(len(ims))
            return [(np.array([[300.0, 100, 340, 400]]), np.array([0.9]))] * len(ims)

        return Pipeline.from_config(_runtime_cfg(), rig, det3d, det2d)

    monkeypatch.setattr(Pipeline, "from_export", staticmethod(fake_from_export))
    out = tmp_path / "out"
    for _ in range(2):
        assert main(["--export-dir", str(tmp_path), "--bag", str(bag), "--out", str(out), "--odom-topic", "",
                     "--no-bev"]) == 0
    assert (out / "bag_import" / "run1" / "meta.json").is_file() and calls == [5] * 6
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 3 and summary["skips"] == {} and summary["track_rows"] >= 3
