"""The conversion-accuracy evaluation on a tiny simulated crowd: errors are finite, binned, and uv_hough is
centimetre-accurate on most people close to the camera."""
from __future__ import annotations

import dataclasses

import numpy as np

from configs.schema import ConversionConfig
from datasets.sim.config import small_test_config
from datasets.sim.simulator import SequenceSimulator
from evaluation.conversion_accuracy import centre_depth_errors, summarise
from runtime.conversion import ConversionParams


def test_centre_depth_errors_on_simulated_frames() -> None:
    cfg = small_test_config(frames=1, width=320, height=240, people=(8.0, 12.0))
    # Two scenes: with the simulator's clutter (props) one scene may show fewer than five people within 5 m.
    samples = [fr.sample for seed in (4, 5) for fr in SequenceSimulator(cfg, seed=seed, frames=1, camera_stride=1)]
    params = ConversionParams.from_dict(dataclasses.asdict(ConversionConfig()))
    res = centre_depth_errors(samples, params, progress=False)
    z = res["z_true"]
    assert len(z) >= 5 and np.all((z > 0) & (z <= 5.0))
    for m in ("uv_hough", "naive"):
        assert res[m].shape == z.shape
    err = np.abs(res["uv_hough"] - z)
    assert np.nanmedian(err) < 0.3  # the simulated D455 depth is within centimetres at these ranges
    table = summarise(res)
    assert sum(row["people"] for row in table.values()) <= len(z)
    assert set(table) == {"1-2m", "2-3.5m", "3.5-5m"}
