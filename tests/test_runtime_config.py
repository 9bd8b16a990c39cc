"""runtime.json through one validating loader (runtime.config): file name and dotted key in every error, the
schema's types and ranges, defaults for keys an older export lacks."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from runtime.config import (RuntimeConfig, RuntimeConfigError, TrackerConfig, load_runtime_config,
                            runtime_config_dict, runtime_config_from_dict)


def _write(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "runtime.json"
    p.write_text(json.dumps(data))
    return p


def test_round_trip_and_defaults_for_missing_keys(tmp_path: Path) -> None:
    full = dataclasses.asdict(RuntimeConfig())
    assert dataclasses.asdict(load_runtime_config(_write(tmp_path, full))) == full
    old = json.loads(json.dumps(full))
    for k in ("lost_max_age_s", "noise_q", "two_stage_score"):  # an export written before these existed
        del old["tracker"][k]
    del old["pipeline"]
    cfg = load_runtime_config(_write(tmp_path, old))
    assert cfg.tracker == TrackerConfig() and cfg.pipeline == RuntimeConfig().pipeline


@pytest.mark.parametrize("data, key, why", [
    ({"tracker": {"n_init": 0}}, "runtime.tracker.n_init", "must be >= 1"),
    ({"lidar_score_threshold": "0.5"}, "runtime.lidar_score_threshold", "expected a number"),
    ({"lidar_score_threshold": -5}, "runtime.lidar_score_threshold", "must be >= 0.0"),
    ({"tracker": 3}, "runtime.tracker", "expected a mapping"),
    ({"fusion": {"r_dist": 0.4, "rdist": 1}}, "runtime.fusion.rdist", "unknown key"),
    ({"pipeline": {"parallel": "yes"}}, "runtime.pipeline.parallel", "expected true or false"),
    ({"tracker": {"per_class": {"Pedestrian": {"n_term": "x"}}}}, "runtime.tracker.per_class.Pedestrian.n_term",
     "expected an integer"),
    ({"fusion": {"lidar_range": [3.0, "10"]}}, "runtime.fusion.lidar_range[1]", "expected a number"),
    ({"tracker": {"metric": "iou_3d", "iou_threshold": -0.2}}, "runtime.tracker.iou_threshold", ">= 0.0"),
])
def test_errors_name_the_file_and_the_dotted_key(tmp_path: Path, data: dict, key: str, why: str) -> None:
    p = _write(tmp_path, data)
    with pytest.raises(RuntimeConfigError) as e:
        load_runtime_config(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and key in msg and why in msg, msg


def test_truncated_or_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "runtime.json"
    p.write_text(json.dumps(dataclasses.asdict(RuntimeConfig()))[:200])
    with pytest.raises(RuntimeConfigError, match=r"runtime\.json: not valid JSON \(line 1"):
        load_runtime_config(p)
    with pytest.raises(RuntimeConfigError, match="cannot be read"):
        load_runtime_config(tmp_path / "absent.json")


def test_pipeline_validates_its_config(tmp_path: Path) -> None:
    from runtime.calib import default_jackal_rig
    from runtime.pipeline import Pipeline

    bad = runtime_config_dict({})
    bad["camera_score_threshold"] = 2.0
    with pytest.raises(RuntimeConfigError, match=r"my robot: runtime\.camera_score_threshold=2\.0"):
        Pipeline.from_config(bad, default_jackal_rig(), source="my robot")
    (tmp_path / "runtime.json").write_text("{")
    with pytest.raises(RuntimeConfigError, match="not valid JSON"):
        Pipeline.from_export(tmp_path)
    with pytest.raises(FileNotFoundError, match="runtime.json: missing"):
        Pipeline.from_export(tmp_path / "nothing")
    ok = runtime_config_from_dict({"tracker": {"lost_max_age_s": 1}})
    assert ok.tracker.lost_max_age_s == 1.0 and isinstance(ok.tracker.lost_max_age_s, float)
