"""Ouster OS1-64 model: beam pattern, returns, range noise, dropouts, glass and intensity.

The sweep is instantaneous (no motion distortion): every ray starts at the LiDAR origin at the frame's
timestamp. Output points are ``(N, 4)`` float32 ``x, y, z, intensity`` in the **LiDAR frame** (x forward,
y left, z up, metres; intensity 0..1), never NaN and never all-zero.

Intensity = ``reflectivity * |cos(incidence)|^p / (1 + (r / r_ref)^2)`` plus Gaussian noise, clipped to 0..1
(a ``"signal"`` sensor, like KITTI's HDL-64 reflectance); a ``"reflectivity"`` sensor (Ouster's calibrated
reflectivity channel) reports it without the range fall-off. Both are 0..1: the unit the detector expects.
A randomised sequence (:class:`datasets.sim.randomise.SensorDraw`) adds dead beams, mixed pixels at range jumps
and an intensity gain.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import LidarConfig
from .materials import MaterialTable
from .randomise import SensorDraw, mixed_pixel_ranges
from .raycast import FrameWorld, Hits

__all__ = ["LidarScan", "beam_directions", "simulate_lidar"]


@dataclass
class LidarScan:
    """One sweep.

    Attributes:
        points: ``(N, 4)`` float32 returned points (noisy range) and intensity, LiDAR frame.
        clean: ``(N, 3)`` float64 noise-free hit positions of the same returns (LiDAR frame).
        instance: ``(N,)`` person index of each return (-1 = not a person).
        ray_index: ``(N,)`` index into :func:`beam_directions` (beam-major: ``beam * columns + column``).
        first_hit_instance: ``(R,)`` person index of the first opaque surface of every ray before dropout
            (used for LiDAR occlusion ratios).
    """

    points: np.ndarray
    clean: np.ndarray
    instance: np.ndarray
    ray_index: np.ndarray
    first_hit_instance: np.ndarray


def beam_directions(cfg: LidarConfig) -> np.ndarray:
    """Unit ray directions ``(beams * columns, 3)`` in the LiDAR frame, beam-major (top beam first); the beam
    elevations are ``cfg.elevations_deg`` when given, else uniform in ``cfg.vfov_deg``."""
    if cfg.elevations_deg:
        if len(cfg.elevations_deg) != cfg.beams:
            raise ValueError(f"lidar.elevations_deg: {len(cfg.elevations_deg)} values for {cfg.beams} beams")
        elev = np.radians(np.sort(np.asarray(cfg.elevations_deg, dtype=np.float64))[::-1])
    else:
        elev = np.radians(np.linspace(cfg.vfov_deg[1], cfg.vfov_deg[0], cfg.beams))
    az = 2 * np.pi * np.arange(cfg.columns) / cfg.columns
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    d = np.stack([ce * np.cos(az)[None], ce * np.sin(az)[None], np.broadcast_to(se, (cfg.beams, cfg.columns))], axis=-1)
    return d.reshape(-1, 3)


def _resolve_glass(world: FrameWorld, hits: Hits, dirs: np.ndarray, table: MaterialTable, rng: np.random.Generator,
                   transmit_prob: float, max_layers: int = 3) -> np.ndarray:
    """Glass hits return with their material's ``return_prob``; the rest pass through with ``transmit_prob``
    (the ray continues to what is behind) or are lost.

    Updates ``hits`` in place for rays that continue; returns a bool mask of rays lost in glass.
    """
    lost = np.zeros(len(hits.t), dtype=bool)
    for _ in range(max_layers):
        glass = np.flatnonzero(world.is_glass(hits) & ~lost)
        if len(glass) == 0:
            break
        u = rng.random(len(glass))
        passing = glass[u >= table.return_prob[hits.material[glass]]]
        if len(passing) == 0:
            break
        through = rng.random(len(passing)) < transmit_prob
        lost[passing[~through]] = True
        cont = passing[through]
        if len(cont):
            hits.assign(cont, world.cast_beyond(hits, dirs, cont))
    return lost


def simulate_lidar(world: FrameWorld, T_world_from_lidar: np.ndarray, dirs_lidar: np.ndarray,
                   table: MaterialTable, cfg: LidarConfig, glass_transmit_prob: float,
                   rng: np.random.Generator, draw: SensorDraw | None = None) -> LidarScan:
    """Cast one sweep from the LiDAR pose ``T_world_from_lidar`` (4 x 4) and build the returns.

    ``dirs_lidar`` comes from :func:`beam_directions`; ``glass_transmit_prob`` is
    ``MaterialConfig.glass_transmit_prob``; ``draw``: a randomised sequence's dead beams, mixed pixels and
    intensity model (None: none of them, the ``"signal"`` intensity).
    """
    R, o = T_world_from_lidar[:3, :3], T_world_from_lidar[:3, 3]
    dirs_w = dirs_lidar @ R.T
    hits = world.cast(o, dirs_w)
    # The occlusion reference: first opaque surface (glass is see-through here), no dropout.
    first = hits.instance.copy()
    glass_any = world.is_glass(hits)
    if np.any(glass_any):
        idx = np.flatnonzero(glass_any)
        beyond = world.cast_beyond(hits, dirs_w, idx)
        for _ in range(2):
            g2 = world.is_glass(beyond)
            if not np.any(g2):
                break
            sub = np.flatnonzero(g2)
            beyond.assign(sub, world.cast_beyond(beyond, dirs_w[idx], sub))
        first[idx] = beyond.instance
    lost = _resolve_glass(world, hits, dirs_w, table, rng, glass_transmit_prob)
    t = hits.t
    if draw is not None and draw.mixed_pixel_prob > 0:
        t = mixed_pixel_ranges(t, cfg.beams, cfg.columns, draw.mixed_pixel_jump, draw.mixed_pixel_prob, rng)
    ok = np.isfinite(t) & (t >= cfg.min_range) & (t <= cfg.max_range) & ~lost
    if draw is not None and draw.dead_beams is not None and draw.dead_beams.any():
        ok &= ~np.repeat(draw.dead_beams, cfg.columns)
    mat = np.clip(hits.material, 0, None)
    is_glass = world.is_glass(hits)
    ok &= hits.cos_incidence >= cfg.grazing_cos
    ok &= rng.random(len(t)) >= cfg.dropout_prob
    # Non-glass materials may also have a return probability below 1 (dark, absorbing surfaces).
    ok &= is_glass | (rng.random(len(t)) < table.return_prob[mat])
    idx = np.flatnonzero(ok)
    r = t[idx]
    r_noisy = r + rng.normal(0.0, cfg.range_noise_sigma, len(idx))
    r_noisy = np.maximum(r_noisy, cfg.min_range * 0.5)
    d = dirs_lidar[idx]
    clean = d * r[:, None]
    xyz = d * r_noisy[:, None]
    refl = table.reflectivity[mat[idx]]
    inten = refl * hits.cos_incidence[idx] ** cfg.intensity_cos_power
    if draw is None or draw.intensity == "signal":
        inten = inten / (1.0 + (r / cfg.intensity_range_ref) ** 2)
    if draw is not None:
        inten = inten * draw.intensity_gain
    inten = np.clip(inten + rng.normal(0.0, cfg.intensity_noise_sigma, len(idx)), 0.0, 1.0)
    pts = np.column_stack([xyz, inten]).astype(np.float32)
    return LidarScan(points=pts, clean=clean, instance=hits.instance[idx], ray_index=idx, first_hit_instance=first)
