"""Tracker tuning on KITTI tracking with Hydra: one job per setting (``eval.py`` in KITTI tracking mode) and one
table of the whole sweep when it ends.

A job (:func:`run_job`) tracks the benchmark's detections with the composed ``runtime.tracker`` and writes
``kitti_tracking.json`` (the :func:`evaluation.kitti_tracking.evaluate_kitti_tracking` results plus the job's
overrides) into its Hydra output folder. :class:`SweepTable`, a Hydra callback registered in
``configs/config.yaml``, reads them back when a multirun ends, writes ``sweep_table.md`` in the sweep folder and
logs the table and the best setting (highest mean sAMOTA of 3D@0.25 and 3D@0.50; ties: fewer ID switches)::

    python eval.py -m eval.kitti_tracking_root=../shared/data/kitti_tracking_dev runtime/tracker=ab3dmot \\
        runtime.tracker.lost_max_age_s=0,1,2 runtime.tracker.lost_gate_m=0.5,1.0

:func:`collect` and :func:`format_sweep` also work on a finished sweep folder
(``python -m evaluation.tracker_sweep outputs/multirun/eval/<date>``).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from evaluation._frames import nan_to_none

__all__ = ["RESULT_FILE", "TABLE_FILE", "run_job", "collect", "best_row", "format_sweep", "SweepTable"]

log = logging.getLogger(__name__)

RESULT_FILE = "kitti_tracking.json"
TABLE_FILE = "sweep_table.md"
_SETTING = "runtime.tracker"


def run_job(conf: Any, output_dir: Path, overrides: Sequence[str]) -> Dict[str, Any]:
    """Track and score KITTI tracking with ``conf.runtime.tracker``; writes ``output_dir/kitti_tracking.json``."""
    from evaluation.kitti_tracking import evaluate_kitti_tracking, format_table
    from runtime.tracker import params_from_config

    ev = conf.eval
    root = Path(ev.kitti_tracking_root)
    if not (root / "label_02").is_dir():
        raise FileNotFoundError(f"eval.kitti_tracking_root={root}: no label_02/ folder")
    dets = Path(ev.kitti_tracking_dets) if ev.kitti_tracking_dets else root / "detections" / "pointrcnn_Pedestrian"
    if not dets.is_dir():
        raise FileNotFoundError(f"eval.kitti_tracking_dets={dets}: no such folder")
    seqs = list(ev.kitti_tracking_sequences) or sorted(p.stem for p in (root / "label_02").glob("*.txt"))
    params = params_from_config(dataclasses.asdict(conf.runtime.tracker))
    res = evaluate_kitti_tracking(root, dets, seqs, {_SETTING: params})
    res["meta"]["overrides"] = list(overrides)
    res["meta"]["tracker"] = dataclasses.asdict(conf.runtime.tracker)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / RESULT_FILE).write_text(json.dumps(nan_to_none(res), indent=1))
    log.info("KITTI tracking, %s:\n%s\nwrote %s", " ".join(overrides) or "(no overrides)", format_table(res),
             output_dir / RESULT_FILE)
    return res


def collect(sweep_dir: Path) -> List[Dict[str, Any]]:
    """One row per job of a sweep folder: ``setting`` (the job's overrides) and the 3D@0.25 / 3D@0.50 figures."""
    rows = []
    for f in sorted(Path(sweep_dir).glob(f"*/{RESULT_FILE}"), key=lambda p: (len(p.parent.name), p.parent.name)):
        res = json.loads(f.read_text())
        row: Dict[str, Any] = {"job": f.parent.name, "overrides": list(res["meta"].get("overrides", []))}
        for key in ("3d@0.25", "3d@0.50"):
            r = res[_SETTING][key]
            row[key] = {"sAMOTA": r["sAMOTA"], "MOTA": r["best"]["mota"], "IDS": r["best"]["ids"],
                        "FRAG": r["best"]["frag"], "FP": r["best"]["fp"], "FN": r["best"]["fn"]}
        rows.append(row)
    common = set.intersection(*(set(r["overrides"]) for r in rows)) if len(rows) > 1 else set()
    for r in rows:  # the overrides that tell the jobs apart
        r["setting"] = " ".join(o for o in r["overrides"] if o not in common)
        r["common"] = " ".join(o for o in r["overrides"] if o in common)
    return rows


def best_row(rows: Sequence[Dict[str, Any]]) -> Optional[Dict[str, Any]]:
    """Highest mean sAMOTA over 3D@0.25 and 3D@0.50; ties broken by fewer ID switches."""
    def key(r: Dict[str, Any]) -> tuple:
        s = [r[k]["sAMOTA"] for k in ("3d@0.25", "3d@0.50")]
        return (sum(v if v is not None else -1.0 for v in s) / 2, -(r["3d@0.25"]["IDS"] + r["3d@0.50"]["IDS"]))
    return max(rows, key=key) if rows else None


def _pct(v: Any) -> str:
    return "nan" if v is None else f"{100 * v:.2f}"


def format_sweep(rows: Sequence[Dict[str, Any]]) -> str:
    """A Markdown table of the sweep (percent; IDS / FRAG / FP / FN counts) and a line naming the best."""
    head = ("| job | setting | sAMOTA 3D@0.25 | MOTA | IDS | FRAG | FP | FN | sAMOTA 3D@0.5 | MOTA | IDS | FRAG |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [f"common overrides: {rows[0]['common'] or '(none)'}\n" if rows else "", head]
    for r in rows:
        a, b = r["3d@0.25"], r["3d@0.50"]
        lines.append(f"| {r['job']} | {r['setting'] or '(none)'} | {_pct(a['sAMOTA'])} | {_pct(a['MOTA'])} | {a['IDS']} "
                     f"| {a['FRAG']} | {a['FP']} | {a['FN']} | {_pct(b['sAMOTA'])} | {_pct(b['MOTA'])} | {b['IDS']} "
                     f"| {b['FRAG']} |")
    best = best_row(rows)
    if best is not None:
        lines.append(f"\nbest (mean sAMOTA of 3D@0.25 and 3D@0.5): job {best['job']}: {best['setting'] or '(none)'}")
    return "\n".join(lines)


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - Hydra is a dependency of the entry points, not of this module's functions
    Callback = object  # type: ignore[misc, assignment]


class SweepTable(Callback):  # type: ignore[misc, valid-type]
    """Hydra callback: at the end of a multirun, the table of the KITTI tracking jobs (if any) of the sweep."""

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        rows = collect(sweep_dir)
        if not rows:
            return
        text = format_sweep(rows)
        (sweep_dir / TABLE_FILE).write_text(text + "\n")
        log.info("tracker sweep, %d setting(s), %s:\n%s", len(rows), sweep_dir / TABLE_FILE, text)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1 or not Path(args[0]).is_dir():
        sys.stderr.write("usage: python -m evaluation.tracker_sweep SWEEP_DIR\n")
        return 2
    rows = collect(Path(args[0]))
    if not rows:
        sys.stderr.write(f"{args[0]}: no */{RESULT_FILE}\n")
        return 2
    sys.stdout.write(format_sweep(rows) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
