"""``python -m evaluation.sim_tracker_sweep``: grid parsing, preset rows, and the sweep end to end on the tiny
``sim_smoke`` split with the tiny random-weight export of tests/test_eval_cli.py (its fixtures, reused): one table
row per setting, the thesis row the reference, and the cached pipeline results reused by a second call."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Dict, List

import pytest

import configs
from evaluation import sim_tracker_sweep as sts

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_eval_cli import export_dir, smoke_data  # noqa: E402,F401  (module fixtures: tiny export, sim_smoke split)


def _preset(name: str) -> Dict[str, Any]:
    values = configs.tracker_preset(name)
    values.pop("per_class")
    return values


def test_grid_parsing(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yaml"
    grid.write_text("n_term: [3, 5]\nmetric: giou_3d\nn_init: [9]\n")
    axes = sts.parse_axes(["runtime.tracker.n_init=1,3", "birth_score=null,0.5",
                           "noise_r=[1,2,3,4,5,6,7],[7,6,5,4,3,2,1]", "preset=robot,thesis"], grid)
    assert axes == {"n_term": [3, 5], "metric": ["giou_3d"], "n_init": [1, 3], "birth_score": [None, 0.5],
                    "noise_r": [[1, 2, 3, 4, 5, 6, 7], [7, 6, 5, 4, 3, 2, 1]], "preset": ["robot", "thesis"]}
    settings = sts.expand_grid(axes)
    assert len(settings) == 2 * 1 * 2 * 2 * 2 * 2 + 1 and settings[-1] == sts.REFERENCE  # the reference added
    assert settings[0] == {"n_term": 3, "metric": "giou_3d", "n_init": 1, "birth_score": None,
                           "noise_r": [1, 2, 3, 4, 5, 6, 7], "preset": "robot"}
    assert sts.expand_grid({"preset": ["thesis", "robot"]}) == [{"preset": "thesis"}, {"preset": "robot"}]
    assert sts.expand_grid({}) == [{}, sts.REFERENCE]  # the export's own tracker and the reference
    for bad in (["n_init"], ["bogus=1"], ["per_class=1"], ["n_init="]):
        with pytest.raises(ValueError):
            sts.parse_axes(bad)


def test_preset_row_is_the_preset_under_the_other_keys() -> None:
    assert dict(sts._row({"preset": "robot"}).tracker) == _preset("robot")
    assert dict(sts._row({"preset": "thesis", "n_init": 1}).tracker) == {**_preset("thesis"), "n_init": 1}
    assert dict(sts._row({"n_init": 1}).tracker) == {"n_init": 1}  # on top of the export's own tracker


def _table_rows(text: str) -> List[str]:
    return [line for line in text.splitlines() if line.startswith("| ")][1:]  # without the header


def test_sweep_on_the_smoke_split_reuses_the_cache(export_dir: Path, smoke_data: Dict[str, Any],  # noqa: F811
                                                    tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: List[int] = []
    real = sts.run_sequences

    def spy(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(sts, "run_sequences", spy)
    out = tmp_path / "sweep"
    argv = ["--export-dir", str(export_dir), "--split", "test", "--max-frames", "3", "--out", str(out),
            "-o", "dataset=sim_smoke", "-o", f"data_root={smoke_data['data']}", "-o", "eval.onnx_threads=1",
            "preset=robot,thesis", "n_term=3,5"]
    assert sts.main(argv) == 0 and len(calls) == 1
    settings = sts.expand_grid(sts.parse_axes(["preset=robot,thesis", "n_term=3,5"]))
    assert len(settings) == 5
    table = (out / "sweep_table.md").read_text()
    assert len(_table_rows(table)) == len(settings)
    assert sum("(reference)" in r for r in _table_rows(table)) == 1 and "\nbest (" in table
    doc = json.loads((out / "sweep.json").read_text())
    rows = doc["rows"]
    assert len(rows) == len(settings) and sorted(r["name"] for r in rows) == sorted(sts._name(s) for s in settings)
    assert [r["setting"] for r in rows if r["reference"]] == [sts.REFERENCE]
    assert all(r["sAMOTA"] is not None and r["IDS"] is not None for r in rows)
    samota = [r["sAMOTA"] for r in rows]
    assert samota == sorted(samota, reverse=True) and doc["best"] in {r["name"] for r in rows}
    ref = next(r for r in rows if r["reference"])
    assert ref["tracker"] == _preset("thesis")
    five = next(r for r in rows if r["setting"] == {"preset": "robot", "n_term": 5})
    assert five["tracker"] == {**_preset("robot"), "n_term": 5}

    assert sts.main(argv[:-2] + ["n_init=1"]) == 0 and len(calls) == 1  # same export, split, frames: no pipeline
    rows2 = json.loads((out / "sweep.json").read_text())["rows"]
    assert {r["name"] for r in rows2} == {"n_init=1", "preset=thesis"}
    assert next(r for r in rows2 if r["reference"])["sAMOTA"] == ref["sAMOTA"]
    assert sts.main(argv[:-2] + ["--max-frames", "2"]) == 0 and len(calls) == 2  # another key: run again
