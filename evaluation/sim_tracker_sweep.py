"""Tune the robot's tracker preset on a simulator split: the detectors run once, every setting replays them.

    python -m evaluation.sim_tracker_sweep --export-dir outputs/export [--split val] [--grid grid.yaml] \
        [--out DIR] [--max-frames N] [-o dataset=robot -o dataset.root=...] preset=robot,thesis n_init=1,3

The split is composed like ``eval.py`` composes it (``-o``: more Hydra overrides) and run once through the
pipeline (:func:`evaluation.run_eval.run_sequences`); its per-frame results are pickled into ``--out``, keyed on
the sha256 of ``runtime.json``, the split, ``--max-frames`` and the overrides, and reused by the next call. The
grid is the cartesian product of the ``key=v1,v2`` axes (``runtime.tracker`` fields, prefix optional; the values
a YAML flow list: ``noise_q=[..],[..]`` is two lists, ``null`` is None) and of ``--grid`` (YAML: key -> list; the
command line wins). ``preset=<name>`` is that preset file's values under the row's other keys; otherwise a row
overrides the export's own tracker. The ``preset=thesis`` row is always added: the reference. Each setting is
replayed on the fused detections (eval.py's ``fused`` row) and scored like eval.py's ablation rows
(:func:`evaluation.run_eval.ablation_metrics`); ``sweep_table.md`` and ``sweep.json`` (sorted by sAMOTA) go to
``--out``. Best (:func:`best_row`): the highest sAMOTA among the settings with at most half the thesis preset's
ID switches, else the highest sAMOTA (ties: fewer ID switches).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import logging
import pickle
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import yaml
from hydra.errors import HydraException
from tqdm import tqdm

import configs
from evaluation._frames import nan_to_none
from evaluation.ablation import AblationRow
from evaluation.report import fmt
from evaluation.run_eval import (EvalInputError, preset_overrides, ablation_metrics, load_pipeline_parts,
                                 load_sequences, run_sequences)
from runtime.config import load_runtime_config
from runtime.tracker import TrackerParams, params_from_config

__all__ = ["REFERENCE", "parse_axes", "expand_grid", "check_settings", "compose", "cached_results", "sweep",
           "best_row", "format_table", "main"]

log = logging.getLogger(__name__)

REFERENCE: Dict[str, Any] = {"preset": "thesis"}
_PREFIX = "runtime.tracker."
_KEY = "tracks/iou0.25/roi10"
Setting = Dict[str, Any]


# -------------------------------------------------------------------------------------------------- grid
def _check_key(key: str) -> str:
    """``key`` without the ``runtime.tracker.`` prefix; ``ValueError`` unless a tracker field or ``preset``."""
    fields = [f.name for f in dataclasses.fields(TrackerParams)]
    key = key[len(_PREFIX):] if key.startswith(_PREFIX) else key
    if key != "preset" and key not in fields:
        raise ValueError(f"{key!r}: not a runtime.tracker field nor 'preset' (fields: {', '.join(fields)})")
    return key


def parse_axes(args: Sequence[str], grid_file: Optional[Path] = None) -> Dict[str, List[Any]]:
    """``{key: values}`` of ``--grid`` and the ``key=v1,v2`` arguments (these win per key); ``ValueError`` on no
    ``=``, an unknown key, no value, or a grid file that is not a mapping."""
    axes: Dict[str, List[Any]] = {}
    if grid_file is not None:
        data = yaml.safe_load(Path(grid_file).read_text()) or {}
        if not isinstance(data, Mapping):
            raise ValueError(f"{grid_file}: expected a mapping key -> list of values")
        for k, v in data.items():
            axes[_check_key(str(k))] = list(v) if isinstance(v, list) else [v]
    for arg in args:
        key, sep, rhs = arg.partition("=")
        if not sep or not rhs:
            raise ValueError(f"{arg!r}: expected key=v1,v2,...")
        axes[_check_key(key.strip())] = yaml.safe_load(f"[{rhs}]")  # a YAML flow list: [1,2],[3] is two lists
    for k, v in axes.items():
        if not v:
            raise ValueError(f"{k}: no value")
    return axes


def expand_grid(axes: Mapping[str, Sequence[Any]]) -> List[Setting]:
    """The cartesian product of ``axes`` (in their order), plus the :data:`REFERENCE` setting when missing."""
    keys = list(axes)
    settings = [dict(zip(keys, combo)) for combo in itertools.product(*(axes[k] for k in keys))]
    return settings if REFERENCE in settings else settings + [dict(REFERENCE)]


def _row(setting: Setting) -> AblationRow:
    """The :class:`evaluation.ablation.AblationRow` of a setting: fused detections, ``runtime.tracker`` overrides."""
    over = {k: v for k, v in setting.items() if k != "preset"}
    tracker = {**preset_overrides(setting["preset"]), **over} if "preset" in setting else over
    return AblationRow(_name(setting), tracker=tracker, group="sim tracker sweep")


def check_settings(settings: Sequence[Setting], export_dir: Path) -> None:
    """Build every setting's tracker on the export's ``runtime.tracker`` (no model loaded): ``ValueError`` naming
    a bad value, ``EvalInputError`` without ``runtime.json``."""
    rt = Path(export_dir) / "runtime.json"
    if not rt.is_file():
        raise EvalInputError(f"{rt}: missing (run export.py first)")
    base = dataclasses.asdict(load_runtime_config(rt))["tracker"]
    for s in settings:
        params_from_config({**base, **_row(s).tracker})


def _name(setting: Setting) -> str:
    parts = [f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in setting.items()]
    return " ".join(parts) or "(export's tracker)"


# ------------------------------------------------------------------------------------------------- cache
def compose(export_dir: Path, split: str, max_frames: int = 0, overrides: Sequence[str] = ()) -> Any:
    """The typed config eval.py would run with ``split=.. eval.export_dir=.. eval.max_frames=.. *overrides``."""
    return configs.to_dataclass(configs.compose_config([f"split={split}", f"eval.export_dir={export_dir}",
                                                        f"eval.max_frames={max_frames}", *overrides]))


def _cache_file(conf: Any, out: Path, overrides: Sequence[str]) -> Path:
    h = hashlib.sha256((Path(conf.eval.export_dir) / "runtime.json").read_bytes())
    h.update(json.dumps([str(conf.split), conf.eval.max_frames, list(overrides)]).encode())
    return out / f"cache_{conf.split}_{conf.eval.max_frames}_{h.hexdigest()[:16]}.pkl"


def _run_pipeline(conf: Any) -> Dict[str, Any]:
    """One pipeline run over the split, as eval.py does it (its loaders, :func:`run_sequences`)."""
    ev = conf.eval
    runtime_cfg, det3d, det2d = load_pipeline_parts(ev.export_dir, ev.onnx_threads, ev.ap_score_floor, ev.variant)
    seqs, _ = load_sequences(conf)
    results = run_sequences(seqs, runtime_cfg, det3d, det2d, max_frames=ev.max_frames, camera_every=ev.camera_every,
                            camera_gap_lidar_only=ev.camera_gap_lidar_only)
    return {"runtime_cfg": runtime_cfg, "results": [dataclasses.replace(r, bev=None) for r in results],
            "camera_gap_lidar_only": ev.camera_gap_lidar_only}


def cached_results(conf: Any, out: Path, overrides: Sequence[str] = ()) -> Dict[str, Any]:
    """``{"runtime_cfg", "results" (SequenceResult list), "camera_gap_lidar_only"}``: the pickle in ``out`` for
    this export, split, ``max_frames`` and ``overrides``, else one pipeline run, pickled there (the tool's own
    folder: trusted). Raises ``EvalInputError`` when there is no model or no sequence."""
    path = _cache_file(conf, out, overrides)
    if path.is_file():
        log.info("cached pipeline results %s: no detector run", path)
        with path.open("rb") as f:
            return pickle.load(f)
    data = _run_pipeline(conf)
    out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as f:
        pickle.dump(data, f, protocol=pickle.HIGHEST_PROTOCOL)
    tmp.replace(path)
    log.info("pipeline results cached in %s", path)
    return data


# ------------------------------------------------------------------------------------------------- sweep
def _score(entry: Mapping[str, Any], setting: Setting) -> Dict[str, Any]:
    t, pr = entry.get("tracking") or {}, entry[_KEY]
    return {"setting": setting, "name": _name(setting), "reference": setting == REFERENCE,
            "tracker": entry["tracker"], "recall": pr["recall"], "precision": pr["precision"],
            **{k: t.get(k) for k in ("sAMOTA", "MOTA", "IDS", "FRAG", "HOTA")}, "seconds": entry["seconds"]}


def _rank(row: Mapping[str, Any]) -> Tuple[float, float]:
    """Sort key: sAMOTA (missing: lowest), then fewer ID switches."""
    ids = row["IDS"] if row["IDS"] is not None else float("inf")
    return (row["sAMOTA"] if row["sAMOTA"] is not None else float("-inf"), -ids)


def sweep(data: Mapping[str, Any], settings: Sequence[Setting]) -> List[Dict[str, Any]]:
    """One scored row per setting (replayed on the cached fused detections), sorted by sAMOTA (highest first;
    ties: fewer IDS)."""
    rows = []
    for s in tqdm(settings, desc="tracker settings", unit="setting"):
        entry = ablation_metrics(data["results"], data["runtime_cfg"], [_row(s)],
                                 camera_gap_lidar_only=data["camera_gap_lidar_only"])[0]
        rows.append(_score(entry, s))
    return sorted(rows, key=_rank, reverse=True)


def best_row(rows: Sequence[Mapping[str, Any]]) -> Optional[Mapping[str, Any]]:
    """Highest sAMOTA among the rows with IDS <= half the reference's IDS; none such: highest sAMOTA (ties: fewer
    IDS)."""
    ref = next((r for r in rows if r["reference"]), None)
    few = [r for r in rows if ref is not None and ref["IDS"] is not None and r["IDS"] is not None
           and r["IDS"] <= ref["IDS"] / 2]
    return max(few or rows, key=_rank) if rows else None


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table (percent for sAMOTA / MOTA / HOTA) and a line naming the best setting."""
    pct = lambda v: "–" if v is None else f"{100 * v:.2f}"  # noqa: E731
    lines = ["| setting | track recall @0.25 | track precision @0.25 | sAMOTA | MOTA | IDS | FRAG | HOTA |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = f"**{r['name']}** (reference)" if r["reference"] else r["name"]
        lines.append(f"| {name} | {fmt(r['recall'], 3)} | {fmt(r['precision'], 3)} | {pct(r['sAMOTA'])} | "
                     f"{pct(r['MOTA'])} | {fmt(r['IDS'])} | {fmt(r['FRAG'])} | {pct(r['HOTA'])} |")
    best = best_row(rows)
    if best is not None:
        lines.append(f"\nbest (highest sAMOTA with IDS <= half the thesis preset's, else highest sAMOTA): "
                     f"{best['name']}")
    return "\n".join(lines)


def _write(out: Path, rows: Sequence[Dict[str, Any]], meta: Mapping[str, Any]) -> str:
    text = format_table(rows)
    (out / "sweep_table.md").write_text(text + "\n")
    best = best_row(rows)
    doc = {"meta": dict(meta), "best": None if best is None else best["name"], "rows": list(rows)}
    (out / "sweep.json").write_text(json.dumps(nan_to_none(doc), indent=1))
    return text


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The command line (see the module docstring); 2 when there is nothing to evaluate."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("axes", nargs="*", help="key=v1,v2,...: runtime.tracker field (or preset) and its values")
    ap.add_argument("--export-dir", required=True, type=Path, help="export.py's folder (runtime.json, *.onnx)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--grid", type=Path, default=None, help="YAML mapping key -> list of values")
    ap.add_argument("--out", type=Path, default=None, help="default: <work_dir>/sim_tracker_sweep/<split>")
    ap.add_argument("--max-frames", type=int, default=0, help="first N frames per sequence; 0: all")
    ap.add_argument("-o", "--override", action="append", default=[], help="Hydra override of the composition "
                    "(e.g. dataset=robot, dataset.root=..., eval.camera_every=2); repeatable")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        settings = expand_grid(parse_axes(args.axes, args.grid))
        check_settings(settings, args.export_dir)  # bad values fail before the pipeline runs
        conf = compose(args.export_dir, args.split, args.max_frames, args.override)
        out = args.out or Path(conf.work_dir, "sim_tracker_sweep", args.split)
        data = cached_results(conf, out, args.override)
    except EvalInputError as exc:
        log.error("sim_tracker_sweep: %s", exc)
        return 2
    except (ValueError, TypeError, OSError, HydraException) as exc:
        ap.error(str(exc))
    if not any(r.labelled and r.frames for r in data["results"]):
        log.error("sim_tracker_sweep: no labelled frame to score")
        return 2
    rows = sweep(data, settings)
    meta = {"export_dir": str(args.export_dir), "split": args.split, "max_frames": args.max_frames,
            "overrides": list(args.override), "settings": len(settings)}
    log.info("tracker sweep, %d setting(s), %s:\n%s", len(rows), out / "sweep_table.md", _write(out, rows, meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
