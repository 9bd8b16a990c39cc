"""Domain randomisation of the simulated LiDAR, per sequence (:class:`SensorDraw`), and the KITTI-AGV geometry.

A randomised sequence (``SplitConfig.randomise``) draws once, from its own random stream: the LiDAR model
(beam pattern, columns, range noise), the mounting height and tilt, dropouts (random and dead beams), the
mixed-pixel fraction and an intensity gain -- or, with ``kitti_prob``, the **KITTI-AGV geometry** (an HDL-64 at
1.73 m whose cloud is moved down to the robot's reference height and cropped to the front camera's field of
view). A sequence that is not randomised gets :func:`nominal_draw`: the configured OS1-64 at ``lidar.height``,
exactly as before.

Frames (metres, radians): the **sensor frame** is the simulated LiDAR's own (tilted, at its height); the
**reference frame** is the robot's LiDAR frame the data is written in: level, ``lidar.height`` above the floor,
the robot's heading. Points and labels move from the first to the second by ``+ (height - lidar.height)`` in z
only (the tilt stays in: an uncalibrated mounting error, as in real data), which is what ``datasets.kitti_agv``
does to KITTI (``+1.23`` m).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .config import LidarConfig, LidarModelConfig, RandomisationConfig, SimConfig

__all__ = ["SensorDraw", "nominal_draw", "draw_sensor", "kitti_draw", "lidar_for_model", "fov_mask", "mixed_pixel_ranges"]


@dataclass(frozen=True)
class SensorDraw:
    """The LiDAR of one sequence.

    Attributes:
        model: the model's name (``"os1_64"`` for the nominal rig).
        lidar: the sequence's :class:`LidarConfig` (beams, columns, noise, dropout of the drawn model).
        height: sensor height above the floor (m).
        pitch, roll: tilt of the sensor (rad).
        dz: z offset sensor -> reference frame (``height - reference height``, m).
        dead_beams: ``(beams,)`` bool, beams without any return this sequence.
        mixed_pixel_prob: fraction of returns at range jumps placed between the two surfaces.
        mixed_pixel_jump: range jump (m) that makes a return an edge return.
        intensity_gain: factor on the intensity.
        intensity: ``"signal"`` (falls off with range) or ``"reflectivity"`` (range-compensated).
        kitti: the KITTI-AGV geometry is on (front-FOV crop, or the full sweep: the default, uncropped widths).
        crop_azimuth: centre of the crop (rad, sensor frame), when ``kitti``.
        crop_hfov, crop_vfov: crop widths (rad): horizontal full width, vertical ``(low, high)`` elevations.
    """

    model: str
    lidar: LidarConfig
    height: float
    pitch: float = 0.0
    roll: float = 0.0
    dz: float = 0.0
    dead_beams: np.ndarray | None = None
    mixed_pixel_prob: float = 0.0
    mixed_pixel_jump: float = 0.3
    intensity_gain: float = 1.0
    intensity: str = "signal"
    kitti: bool = False
    crop_azimuth: float = 0.0
    crop_hfov: float = 2 * np.pi
    crop_vfov: tuple[float, float] = (-np.pi / 2, np.pi / 2)

    def describe(self) -> dict:
        """The draw as plain JSON-able values (for a sequence's metadata)."""
        return {"model": self.model, "height": round(float(self.height), 4),
                "pitch_deg": round(float(np.degrees(self.pitch)), 3), "roll_deg": round(float(np.degrees(self.roll)), 3),
                "dz": round(float(self.dz), 4),
                "dead_beams": int(0 if self.dead_beams is None else self.dead_beams.sum()),
                "dropout_prob": round(self.lidar.dropout_prob, 4),
                "range_noise_sigma": round(self.lidar.range_noise_sigma, 4),
                "mixed_pixel_prob": round(self.mixed_pixel_prob, 4), "intensity_gain": round(self.intensity_gain, 4),
                "intensity": self.intensity, "kitti_geometry": self.kitti,
                "crop_azimuth_deg": round(float(np.degrees(self.crop_azimuth)), 2) if self.kitti else None,
                "kitti_view": ("full" if self.crop_hfov >= 2 * np.pi else "fov") if self.kitti else None}


def nominal_draw(cfg: SimConfig) -> SensorDraw:
    """The configured sensor, unrandomised (``cfg.lidar`` at ``cfg.lidar.height``, level)."""
    return SensorDraw(model="os1_64", lidar=cfg.lidar, height=cfg.lidar.height)


def lidar_for_model(base: LidarConfig, model: LidarModelConfig) -> LidarConfig:
    """``base`` with the beam pattern, columns, range noise and maximum range of ``model``."""
    return replace(base, beams=model.beams, columns=model.columns, vfov_deg=tuple(model.vfov_deg),
                   elevations_deg=tuple(model.elevations_deg), range_noise_sigma=model.range_noise_sigma,
                   max_range=model.max_range)


def _pick_model(dr: RandomisationConfig, rng: np.random.Generator) -> str:
    names = sorted(dr.models)
    w = np.array([max(dr.models[n].weight, 0.0) for n in names], dtype=np.float64)
    if not names or w.sum() <= 0:
        raise ValueError("randomisation.models: need at least one model with weight > 0")
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def _kitti_model(dr: RandomisationConfig) -> LidarModelConfig:
    """``dr.models[dr.kitti_model]``; ValueError naming the key when it is not a configured model."""
    if dr.kitti_model not in dr.models:
        raise ValueError(f"randomisation.kitti_model: {dr.kitti_model!r} is not one of randomisation.models "
                         f"{sorted(dr.models)}")
    return dr.models[dr.kitti_model]


def _kitti_crop(dr: RandomisationConfig, copy: int) -> dict:
    """The crop fields of :class:`SensorDraw` for copy direction ``copy`` (of ``kitti_copies``), in radians."""
    return {"crop_azimuth": 2 * np.pi * copy / max(1, dr.kitti_copies), "crop_hfov": float(np.radians(dr.kitti_hfov_deg)),
            "crop_vfov": (float(np.radians(dr.kitti_vfov_deg[0])), float(np.radians(dr.kitti_vfov_deg[1])))}


def draw_sensor(cfg: SimConfig, rng: np.random.Generator) -> SensorDraw:
    """One randomised sequence's LiDAR (every draw from ``rng``, in a fixed order)."""
    dr = cfg.randomisation
    kitti = bool(rng.random() < dr.kitti_prob)
    name = dr.kitti_model if kitti else _pick_model(dr, rng)
    model = _kitti_model(dr) if kitti else dr.models[name]
    if kitti:
        height = float(dr.kitti_height)
    elif rng.random() < dr.height_prob:
        height = float(rng.uniform(*dr.height_range))
    else:
        height = float(cfg.lidar.height)
    tilt = np.radians(dr.tilt_deg)
    pitch, roll = (float(v) for v in rng.uniform(-tilt, tilt, 2))
    noise = model.range_noise_sigma * float(rng.uniform(*dr.range_noise_scale))
    lidar = replace(lidar_for_model(cfg.lidar, model), range_noise_sigma=noise, height=height,
                    dropout_prob=float(rng.uniform(*dr.dropout_prob)))
    dead = rng.random(lidar.beams) < float(rng.uniform(*dr.beam_dropout_prob))
    copy = int(rng.integers(max(1, dr.kitti_copies)))
    mixed, gain = float(rng.uniform(*dr.mixed_pixel_prob)), float(rng.uniform(*dr.intensity_gain))
    # Drawn last and only when it can matter, so every other sequence (and every one at the default 0) keeps its
    # stream.
    full = kitti and dr.kitti_full_prob > 0 and bool(rng.random() < dr.kitti_full_prob)
    return SensorDraw(model=name, lidar=lidar, height=height, pitch=pitch, roll=roll,
                      dz=height - float(cfg.lidar.height), dead_beams=dead, mixed_pixel_prob=mixed,
                      mixed_pixel_jump=dr.mixed_pixel_jump, intensity_gain=gain, intensity=model.intensity, kitti=kitti,
                      **({} if full else _kitti_crop(dr, copy)))


def kitti_draw(cfg: SimConfig, rng: np.random.Generator) -> SensorDraw:
    """The KITTI-AGV geometry alone (a ``kitti_geometry`` split): the ``kitti_model`` at ``kitti_height``, level,
    its configured noise, the crop centred on one of the ``kitti_copies`` azimuths; nothing else randomised."""
    dr = cfg.randomisation
    model = _kitti_model(dr)
    height = float(dr.kitti_height)
    return SensorDraw(model=dr.kitti_model, lidar=replace(lidar_for_model(cfg.lidar, model), height=height),
                      height=height, dz=height - float(cfg.lidar.height), intensity=model.intensity, kitti=True,
                      **_kitti_crop(dr, int(rng.integers(max(1, dr.kitti_copies)))))


def fov_mask(xyz: np.ndarray, azimuth: float, hfov: float, vfov: tuple[float, float]) -> np.ndarray:
    """Points ``(N, 3)`` (sensor frame) inside the camera-like field of view centred on ``azimuth``: within
    ``hfov / 2`` of it horizontally and between the ``vfov`` elevations (rad); ``(N,)`` bool."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    d_az = np.angle(np.exp(1j * (np.arctan2(y, x) - azimuth)))
    elev = np.arctan2(z, np.hypot(x, y))
    return (np.abs(d_az) <= hfov / 2) & (elev >= vfov[0]) & (elev <= vfov[1])


def mixed_pixel_ranges(t: np.ndarray, beams: int, columns: int, jump: float, prob: float,
                       rng: np.random.Generator) -> np.ndarray:
    """Ranges ``t`` ``(beams * columns,)`` (beam-major, ``inf`` for no hit) with mixed pixels: a return whose
    horizontal neighbour (same beam, next or previous column) lies more than ``jump`` metres farther is, with
    probability ``prob``, moved to a uniform point between the two surfaces (the beam's footprint straddles an
    edge; real sensors report such points in the gap behind people and furniture). Returns a new array."""
    out = np.array(t, dtype=np.float64, copy=True)
    if prob <= 0 or len(out) != beams * columns:
        return out
    img = out.reshape(beams, columns)
    for shift in (1, -1):
        nb = np.roll(img, shift, axis=1)
        with np.errstate(invalid="ignore"):  # inf - inf where neither beam hit: masked by isfinite
            edge = np.isfinite(img) & np.isfinite(nb) & (nb - img > jump)
        pick = edge & (rng.random(img.shape) < prob)
        u = rng.random(int(pick.sum()))
        img[pick] = img[pick] + u * (nb[pick] - img[pick])
    return out
