"""A short fault-injection soak (bench/soak_runtime.py, 10,000 frames there): no exception escapes
``Pipeline.step``, memory stays flat, tracking recovers after each fault."""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import soak_runtime  # noqa: E402


def test_short_soak() -> None:
    res = soak_runtime.soak(n_frames=700, seed=3)
    assert res["fault_episodes"] >= 10 and len(res["faults"]) >= 6, res["faults"]
    assert res["exceptions"] == {} and res["exceptions_clean"] == {}
    rss0, rss1 = res["rss_mb_start_end"]
    assert rss1 - rss0 < 100, res["rss_mb_start_end"]  # a 2-million-point cloud is ~32 MB; no growth per frame
    assert res["recovery_windows"] >= 3
    assert res["recall_after_faults"] >= res["recall_after_faults_clean"] - 0.05, res
    assert res["recall_overall_clean"] > 0.9  # the oracle detectors find people: the check means something
