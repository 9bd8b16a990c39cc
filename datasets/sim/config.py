"""Every parameter of the sensor-rig simulator, in one place: :class:`SimConfig` and its nested dataclasses.

Units: metres, seconds, radians unless a field name says otherwise (``_deg``, ``_px``, ``_mm``, ``_hz``).
Ranges are ``(low, high)`` tuples drawn uniformly. Frames: the **world** frame has the floor at ``z = 0``
(x, y horizontal, z up); the **LiDAR** frame is the project's reference (x forward, y left, z up), 0.50 m above
the floor; cameras use the optical frame (x right, y down, z forward).

:func:`config_hash` hashes every field that changes the generated data; fields marked
``metadata={"hash": False}`` (output location, worker count, progress bars) do not.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import Any

__all__ = [
    "RoomConfig", "FurnitureConfig", "MaterialConfig", "OutdoorConfig", "PedestrianConfig", "CrowdConfig", "RobotConfig",
    "LidarConfig", "LidarModelConfig", "RandomisationConfig", "CameraConfig", "DepthConfig", "LabelConfig",
    "MocapConfig", "SplitConfig", "GenerationConfig",
    "SimConfig", "config_hash", "config_to_dict", "small_test_config",
]

Range = tuple[float, float]


def _nohash(default: Any) -> Any:
    return field(default=default, metadata={"hash": False})


@dataclass
class RoomConfig:
    """Room/corridor layout (world frame, metres)."""

    corridor_prob: float = 0.35  # probability a scene is a corridor instead of a room
    room_length: Range = (8.0, 30.0)
    room_width: Range = (6.0, 18.0)
    corridor_length: Range = (12.0, 30.0)
    corridor_width: Range = (2.6, 4.5)
    ceiling_height: Range = (2.6, 3.4)
    wall_thickness: float = 0.15
    door_width: Range = (0.9, 1.3)
    door_height: Range = (2.0, 2.2)
    doors_per_wall: Range = (0.0, 2.0)  # drawn as an integer in [low, high]
    outdoor_prob: float = 0.0  # probability a scene is outdoor-like (OutdoorConfig) instead of a room / corridor


@dataclass
class FurnitureConfig:
    """How many of each object a room gets (integers drawn in ``[low, high]``, scaled by floor area / 100 m^2)."""

    pillars_per_100m2: Range = (0.0, 2.0)
    tables_per_100m2: Range = (0.0, 3.0)
    cabinets_per_100m2: Range = (0.0, 3.0)
    plants_per_100m2: Range = (0.0, 2.0)
    glass_panels_per_100m2: Range = (0.0, 1.5)
    corridor_scale: float = 0.4  # corridors get this fraction of the counts (they are narrow)
    pillar_size: Range = (0.3, 0.6)
    table_size: Range = (0.8, 1.8)
    table_height: Range = (0.70, 0.78)
    cabinet_size: Range = (0.4, 1.2)
    cabinet_height: Range = (0.8, 2.0)
    plant_height: Range = (0.6, 1.6)
    glass_panel_length: Range = (1.5, 4.0)
    glass_panel_height: Range = (1.8, 2.4)
    chairs_per_table: Range = (0.0, 3.0)
    wall_clearance: float = 0.6  # free margin kept along walls for furniture placement
    nav_cell: float = 0.1  # occupancy grid cell for navigation (metres)
    # Person-sized / pole-like non-person props (hard negatives; datasets/sim/props.py), per 100 m^2 like the above.
    coat_racks_per_100m2: Range = (0.0, 1.5)
    floor_lamps_per_100m2: Range = (0.0, 1.5)
    bins_per_100m2: Range = (0.0, 2.0)
    bicycles_per_100m2: Range = (0.0, 1.0)
    signs_per_100m2: Range = (0.0, 1.0)  # standing signs and whiteboards on legs
    coat_rack_height: Range = (1.6, 1.9)
    coats_per_rack: Range = (0.0, 3.0)  # coats hanging on a rack, integer in [low, high]
    floor_lamp_height: Range = (1.4, 1.9)
    bin_height: Range = (0.4, 1.0)
    bin_diameter: Range = (0.25, 0.6)
    bicycle_wheel_diameter: Range = (0.6, 0.72)
    sign_width: Range = (0.4, 1.8)  # boards wider than 0.9 m are whiteboards on two legs, else signs on one pole
    sign_height: Range = (1.2, 2.0)  # top of the board above the floor
    prop_gap: float = 0.5  # free space kept between a prop and other objects (walkers pass between them)


@dataclass
class MaterialConfig:
    """Surface appearance: reflectivity (LiDAR, 0..1), colours (RGB 0..1) and procedural textures."""

    wall_reflectivity: Range = (0.4, 0.8)
    floor_reflectivity: Range = (0.2, 0.5)
    furniture_reflectivity: Range = (0.1, 0.7)
    cloth_reflectivity: Range = (0.1, 0.5)
    skin_reflectivity: Range = (0.3, 0.5)
    glass_reflectivity: float = 0.05
    glass_return_prob: float = 0.12  # LiDAR: chance a ray hitting glass returns from it (else passes through)
    glass_transmit_prob: float = 0.8  # LiDAR: chance a non-returning glass ray continues to what is behind
    glass_camera_alpha: float = 0.25  # camera: glass colour weight over what is seen through it
    glass_tint: tuple[float, float, float] = (0.75, 0.85, 0.9)
    texture_scale: Range = (0.05, 0.6)  # spatial period of procedural textures (metres)
    texture_contrast: Range = (0.05, 0.3)
    shirt_pattern_prob: float = 0.35  # shirts with stripes instead of plain cloth
    # Props and outdoor scenes (LiDAR reflectivity 0..1).
    pole_reflectivity: Range = (0.5, 0.85)  # metal: poles, racks, lamp stands, bike frames, bollards
    bark_reflectivity: Range = (0.1, 0.3)
    vegetation_reflectivity: Range = (0.15, 0.45)  # canopies, bushes
    car_paint_reflectivity: Range = (0.25, 0.6)  # car windows use the glass material
    rubber_reflectivity: Range = (0.03, 0.15)  # tyres, car interiors, saddles
    sign_reflectivity: Range = (0.7, 1.0)  # retro-reflective sign plates and bollard bands
    ground_reflectivity: Range = (0.08, 0.3)  # asphalt / paving of the open area
    concrete_reflectivity: Range = (0.25, 0.55)  # pavements, kerbs, low walls
    facade_reflectivity: Range = (0.2, 0.7)


@dataclass
class OutdoorConfig:
    """Outdoor-like scenes (``RoomConfig.outdoor_prob``): an open paved area without a ceiling, facades and low
    walls with gaps at the edges, raised pavements with kerbs, street furniture (world frame, metres).

    Counts ``*_per_100m2`` are drawn like :class:`FurnitureConfig`'s (scaled by the open area / 100 m^2);
    ``cars``, ``kerb_sides`` and ``bollards_per_row`` are integers in ``[low, high]``. Bins, bicycles and signs
    take their sizes from :class:`FurnitureConfig`.
    """

    length: Range = (20.0, 40.0)
    width: Range = (15.0, 30.0)
    ground_margin: float = 15.0  # the ground plane reaches this far beyond the area (seen through the gaps)
    segment_length: Range = (4.0, 12.0)  # each edge is cut into segments: a facade, a low wall or a gap
    facade_prob: float = 0.55
    low_wall_prob: float = 0.25  # else a gap
    facade_height: Range = (3.5, 12.0)
    facade_thickness: Range = (0.3, 0.6)
    window_prob: float = 0.6  # facade segments with rows of glass windows
    pilaster_prob: float = 0.4  # facade segments with columns standing proud of the face (rows along walls)
    low_wall_height: Range = (0.4, 1.2)
    kerb_sides: Range = (1.0, 2.0)  # sides with a raised pavement whose edge is a kerb
    kerb_height: Range = (0.10, 0.20)
    pavement_depth: Range = (1.5, 4.0)
    trees_per_100m2: Range = (0.3, 1.5)
    tree_diameter: Range = (0.15, 0.5)
    tree_height: Range = (2.0, 5.0)  # trunk
    canopy_prob: float = 0.6  # trees with a canopy blob around the top of the trunk (above head height)
    canopy_radius: Range = (1.0, 2.5)
    bushes_per_100m2: Range = (0.5, 3.0)
    bush_size: Range = (0.5, 1.5)
    bollard_rows_per_100m2: Range = (0.0, 0.5)
    bollards_per_row: Range = (2.0, 8.0)
    bollard_spacing: Range = (1.2, 2.5)
    bollard_diameter: Range = (0.10, 0.20)
    bollard_height: Range = (0.8, 1.1)
    cars: Range = (0.0, 8.0)  # parked in a row along one or two sides
    car_length: Range = (4.0, 4.8)
    car_width: Range = (1.7, 1.9)
    car_height: Range = (1.4, 1.6)
    car_gap: Range = (0.6, 3.0)  # between parked cars
    poles_per_100m2: Range = (0.2, 1.0)
    pole_diameter: Range = (0.08, 0.2)
    pole_height: Range = (3.0, 6.0)
    street_light_prob: float = 0.5  # poles with an arm and a lamp head, else a sign plate
    bins_per_100m2: Range = (0.0, 0.8)
    bicycles_per_100m2: Range = (0.0, 0.8)
    signs_per_100m2: Range = (0.0, 0.4)
    pavement_prop_prob: float = 0.6  # trees, poles, bollard rows, bins stand on a pavement when there is one
    prop_gap: float = 0.8  # free space kept between outdoor props


@dataclass
class PedestrianConfig:
    """Articulated pedestrians: body sizes, gait, clothing and behaviour mix."""

    height: Range = (1.50, 1.95)  # stature (metres)
    width_scale: Range = (0.85, 1.25)  # shoulder/hip width multiplier
    depth_scale: Range = (0.85, 1.2)  # chest/belly depth multiplier
    speed: Range = (0.5, 1.8)  # preferred walking speed (m/s)
    stride_per_height: float = 0.8  # stride (two steps) length = this * height * sqrt(speed / 1.3)
    hip_swing_deg: Range = (18.0, 30.0)
    arm_swing_deg: Range = (12.0, 30.0)
    knee_bend_deg: float = 45.0
    standing_prob: float = 0.15  # fraction of people who stand still the whole sequence
    sitting_prob: float = 0.08  # fraction seated on chairs ('Person_sitting', ignore)
    carry_prob: float = 0.2  # fraction carrying a box or bag in one hand
    pause_prob: float = 0.3  # chance to pause at a reached waypoint
    pause_time: Range = (1.0, 4.0)
    mesh_segments: int = 10  # facets around limbs (mesh resolution)
    foot_clearance: float = 0.002  # soles float this high above the floor (avoids z-fighting with it)
    skin_tones: tuple[tuple[float, float, float], ...] = (
        (0.96, 0.80, 0.69), (0.90, 0.72, 0.58), (0.80, 0.60, 0.46), (0.63, 0.45, 0.33),
        (0.45, 0.31, 0.22), (0.32, 0.22, 0.16))
    hair_colours: tuple[tuple[float, float, float], ...] = (
        (0.08, 0.06, 0.05), (0.25, 0.16, 0.09), (0.45, 0.30, 0.15), (0.75, 0.62, 0.38), (0.55, 0.55, 0.55),
        (0.15, 0.12, 0.10))


@dataclass
class CrowdConfig:
    """Crowd size and social-force steering (world frame)."""

    count: Range = (2.0, 20.0)  # number of people, integer in [low, high]; empty scenes come from hard negatives
    hard_negative_ratio: float = 0.1  # fraction of sequences with no people at all (empty offices/corridors);
    # generate.py makes round(n * ratio) of each split's sequences hard negatives, a bare SequenceSimulator draws it
    person_radius: float = 0.3
    robot_radius: float = 0.45
    relax_time: float = 0.5  # s: how fast walkers reach their preferred velocity
    ped_repulsion: float = 2.0  # m/s^2 at contact
    ped_range: float = 0.5  # m: decay length of the pedestrian repulsion
    robot_repulsion: float = 3.0
    robot_range: float = 0.8
    wall_repulsion: float = 4.0
    wall_range: float = 0.25
    waypoint_tolerance: float = 0.5
    waypoint_distance: Range = (3.0, 15.0)
    heading_smoothing: float = 0.25  # s: time constant of the body heading following the velocity


@dataclass
class RobotConfig:
    """The Jackal's motion (planar, world frame)."""

    max_speed: float = 1.5  # m/s
    speed: Range = (0.4, 1.5)  # cruise speed per sequence
    max_yaw_rate: float = 1.2  # rad/s
    stationary_prob: float = 0.1  # sequences where the robot does not move
    waypoint_distance: Range = (3.0, 12.0)
    clearance: float = 0.5  # minimum distance of the robot centre to obstacles
    slow_distance: float = 1.5  # slow down when a person is closer than this


@dataclass
class LidarConfig:
    """Ouster OS1-64 model (LiDAR frame)."""

    beams: int = 64
    columns: int = 1024
    vfov_deg: Range = (-16.6, 16.6)  # beam elevations, uniform between these
    elevations_deg: tuple[float, ...] = ()  # explicit beam elevations (top first); empty: uniform in vfov_deg
    rate_hz: float = 10.0
    height: float = 0.50  # above the floor
    min_range: float = 0.3
    max_range: float = 100.0
    range_noise_sigma: float = 0.015  # metres, Gaussian along the ray
    dropout_prob: float = 0.02  # random missing returns
    grazing_cos: float = 0.05  # returns at |cos(incidence)| below this are dropped
    intensity_range_ref: float = 20.0  # intensity falls off as 1 / (1 + (r / ref)^2)
    intensity_cos_power: float = 1.0
    intensity_noise_sigma: float = 0.02


@dataclass
class LidarModelConfig:
    """One LiDAR a randomised sequence may be simulated with (replaces those fields of :class:`LidarConfig`).

    ``weight``: relative probability of the model; ``elevations_deg`` empty: ``beams`` uniform in ``vfov_deg``.
    ``intensity``: what the sensor's driver reports, both mapped to the detector's 0..1 at the format boundary:
    ``"reflectivity"`` (range-compensated, Ouster's reflectivity channel / 255) or ``"signal"`` (falls off with
    range, like KITTI's HDL-64 reflectance 0..1).
    """

    weight: float = 1.0
    beams: int = 64
    columns: int = 1024
    vfov_deg: Range = (-16.6, 16.6)
    elevations_deg: tuple[float, ...] = ()
    range_noise_sigma: float = 0.015
    max_range: float = 100.0
    intensity: str = "signal"


def _hdl64_elevations() -> tuple[float, ...]:
    """Velodyne HDL-64E (KITTI's LiDAR): 32 upper beams +2.0 .. -8.33 deg, 32 lower beams -8.83 .. -24.33 deg."""
    upper = [2.0 - i * (10.33 / 31) for i in range(32)]
    lower = [-8.83 - i * (15.5 / 31) for i in range(32)]
    return tuple(round(v, 3) for v in upper + lower)


def _default_lidar_models() -> dict[str, LidarModelConfig]:
    return {
        "os1_64": LidarModelConfig(weight=0.4),
        "hdl64": LidarModelConfig(weight=0.25, beams=64, columns=2048, vfov_deg=(-24.33, 2.0),
                                  elevations_deg=_hdl64_elevations(), range_noise_sigma=0.02, max_range=120.0),
        "os1_32": LidarModelConfig(weight=0.2, beams=32, columns=1024, vfov_deg=(-22.5, 22.5),
                                   intensity="reflectivity"),
        "vlp16": LidarModelConfig(weight=0.15, beams=16, columns=1800, vfov_deg=(-15.0, 15.0),
                                  range_noise_sigma=0.03),
    }


@dataclass
class RandomisationConfig:
    """Per-sequence domain randomisation of the splits with ``randomise: true`` (docs/sim.md, "Domain
    randomisation"): the LiDAR and the scene mix. The points and labels are always written in the robot's reference LiDAR frame
    (:attr:`LidarConfig.height` above the floor, level): a sensor simulated at height ``h`` has its cloud moved
    by ``h - lidar.height`` in z, as ``datasets.kitti_agv`` moves KITTI (1.73 m -> 0.50 m); its tilt is left in
    (an uncalibrated mounting error).

    Attributes:
        enabled: off: randomised splits are simulated like the others.
        fraction: the share of a ``randomise`` split's sequences that are randomised (spread evenly over the
            split; the others are the robot's own rig, so the detector still sees mostly what it is deployed on).
        models: the LiDAR models to draw from (``weight`` each).
        height_prob: probability that a sequence draws its mounting height from ``height_range`` (else
            ``lidar.height``).
        height_range: metres above the floor.
        tilt_deg: pitch and roll drawn uniformly in ``+-tilt_deg``.
        kitti_prob: probability that a sequence is simulated in the **KITTI-AGV geometry**: the ``kitti_model``
            at ``kitti_height``, the cloud moved down to the reference height and cropped to the front camera's
            field of view (``kitti_hfov_deg`` x ``kitti_vfov_deg``, centred on one of ``kitti_copies``
            azimuths, as the rotated copies of ``datasets.kitti_agv``); only pedestrians inside the crop are
            labelled.
        kitti_full_prob: the share of those KITTI-AGV sequences kept as the whole moved-down 360-deg sweep, the
            other view of ``datasets.kitti_agv`` (``crop_to_fov=False``), with its empty ring round the sensor
            (an HDL-64 at 1.73 m first hits the floor ~3.7 m away) and every pedestrian labelled.
        dropout_prob, range_noise_scale: per sequence, the random-missing-return probability and a factor on the
            model's range noise.
        beam_dropout_prob: per sequence, the probability that a beam is dead for the whole sequence (drawn
            per beam in this range).
        mixed_pixel_prob: per sequence, the fraction of returns at a range jump (> ``mixed_pixel_jump`` m to
            the next column) placed between the two surfaces (a beam footprint split over an edge).
        intensity_gain: per sequence, a gain on the intensity (sensor-to-sensor calibration differences).
        outdoor_prob: probability that a randomised sequence is an outdoor-like scene (``room.outdoor_prob``
            for the others); 0: indoor only.
    """

    enabled: bool = True
    fraction: float = 1.0
    models: dict[str, LidarModelConfig] = field(default_factory=_default_lidar_models)
    height_prob: float = 0.5
    height_range: Range = (0.3, 1.8)
    tilt_deg: float = 1.5
    kitti_prob: float = 0.2
    kitti_model: str = "hdl64"
    kitti_height: float = 1.73
    kitti_hfov_deg: float = 81.0
    kitti_vfov_deg: Range = (-15.7, 13.4)
    kitti_copies: int = 5
    kitti_full_prob: float = 0.0
    dropout_prob: Range = (0.0, 0.08)
    range_noise_scale: Range = (0.7, 2.0)
    beam_dropout_prob: Range = (0.0, 0.06)
    mixed_pixel_prob: Range = (0.0, 0.4)
    mixed_pixel_jump: float = 0.3
    intensity_gain: Range = (0.6, 1.4)
    outdoor_prob: float = 0.3


@dataclass
class CameraConfig:
    """Colour rendering of the five RealSense D455 cameras (rig from ``runtime.calib.default_jackal_rig``)."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 87.0
    vfov_deg: float = 58.0
    tilt_up_deg: float = 11.0
    ambient: Range = (0.25, 0.45)  # per sequence lighting
    light_elevation_deg: Range = (45.0, 85.0)
    light_strength: Range = (0.6, 0.9)
    fill_strength: float = 0.25  # "headlight" term (n . view) so surfaces facing the camera are never black
    exposure: Range = (0.85, 1.2)
    white_balance_jitter: float = 0.06
    image_noise_sigma: float = 2.5  # DN, Gaussian
    blur_sigma_px: float = 0.6  # optical blur (0 disables)
    miss_colour: tuple[float, float, float] = (0.05, 0.05, 0.06)
    shadows: bool = True  # cast shadow rays towards the light (stopped at the ceiling)
    shadow_max_distance: float = 1.0  # occluders farther along the light ray cast no shadow (soft room light)
    shadow_strength: float = 0.6  # fraction of the direct light removed in shadow


@dataclass
class DepthConfig:
    """D455 stereo depth model (aligned to colour; z along the optical axis, millimetres)."""

    baseline: float = 0.095  # metres
    disparity_error_px: float = 0.08  # sigma of the disparity; gives sigma_z = z^2 / (baseline * fx) * this
    min_depth: float = 0.4
    max_depth: float = 10.0
    edge_jump_rel: float = 0.06  # a neighbour depth jump above this fraction of z marks a contour
    edge_hole_prob: float = 0.5  # contour pixels dropped (0 mm)
    edge_flying_prob: float = 0.25  # contour pixels set to a mix of foreground and background depth
    edge_width_px: int = 1  # contour band half-width (dilation)
    random_hole_prob: float = 0.003
    glass_invalid_prob: float = 0.7  # stereo on glass: invalid, else the depth of what is seen through it


@dataclass
class LabelConfig:
    """Label definitions (see docs/sim.md)."""

    box_pad: float = 0.002  # horizontal numerical guard added around the mesh's tight extents (metres)
    # "tight": that frame's mesh extents (l varies with the stride, 0.25-1.05 m); "envelope": a standing or
    # walking person's l / w are the extents of the whole gait cycle (constant along the track, as KITTI's
    # annotators draw pedestrians; measured in docs/sim.md, not the default). Sitting people are tight either way.
    box_style: str = "tight"
    envelope_phases: int = 16  # gait phases sampled (full amplitude) for the envelope
    max_range_3d: float = 40.0  # people farther from the LiDAR are not labelled
    min_points_3d: int = 1  # people with fewer LiDAR returns are not labelled in 3D
    min_visible_px: int = 20  # people with fewer visible pixels get no 2D label
    ignore_below_height_px: float = 12.0  # 2D boxes lower than this are flagged ignore
    silhouette_max_rays: int = 120_000  # cap on rays for one person's unoccluded silhouette (stride grows)
    silhouette_margin_px: int = 4

    def __post_init__(self) -> None:
        if self.box_style not in ("envelope", "tight"):
            raise ValueError(f"sim.labels.box_style: expected 'envelope' or 'tight', got {self.box_style!r}")
        if self.envelope_phases < 1:
            raise ValueError(f"sim.labels.envelope_phases: expected >= 1, got {self.envelope_phases}")


@dataclass
class MocapConfig:
    """OptiTrack-style motion capture stream (world = mocap frame)."""

    enabled: bool = True
    rate_hz: float = 100.0
    position_noise: float = 0.0008  # metres, per axis
    rotation_noise_deg: float = 0.2
    dropout_prob: float = 0.005  # a body's sample missing (marker occlusion)
    robot_body: str = "jackal"
    helmet_prefix: str = "helmet"
    robot_body_offset: tuple[float, float, float] = (0.0, 0.0, 0.12)  # body origin in the LiDAR frame
    helmet_offset: float = 0.03  # helmet marker above the top of the head


@dataclass
class SplitConfig:
    """One named split: how many sequences, their length, and the camera rendering stride."""

    sequences: int
    frames: int  # LiDAR frames per sequence (10 Hz)
    camera_stride: int  # render the cameras every this many LiDAR frames (0 = never)
    seed_base: int  # scene seeds are seed_base + index: disjoint ranges per split
    randomise: bool = False  # domain randomisation (SimConfig.randomisation) for this split's sequences
    kitti_geometry: bool = False  # every sequence in the KITTI-AGV geometry (nothing else randomised)


@dataclass
class GenerationConfig:
    """Which splits to generate and where (output location and parallelism do not change the hash)."""

    seed: int = 0
    splits: dict[str, SplitConfig] = field(default_factory=lambda: {
        "train": SplitConfig(sequences=16, frames=200, camera_stride=8, seed_base=0, randomise=True),
        "val": SplitConfig(sequences=4, frames=150, camera_stride=10, seed_base=1_000_000),
        "test": SplitConfig(sequences=2, frames=600, camera_stride=10, seed_base=2_000_000),
        "test_kitti": SplitConfig(sequences=2, frames=200, camera_stride=0, seed_base=3_000_000,
                                  kitti_geometry=True),
    })
    data_root: str = _nohash("data_cache")
    workers: int = _nohash(2)
    progress: bool = _nohash(True)
    coco_export: bool = True


@dataclass
class SimConfig:
    """The simulator's single home for parameters. ``SimConfig()`` gives the default dataset."""

    room: RoomConfig = field(default_factory=RoomConfig)
    furniture: FurnitureConfig = field(default_factory=FurnitureConfig)
    materials: MaterialConfig = field(default_factory=MaterialConfig)
    pedestrians: PedestrianConfig = field(default_factory=PedestrianConfig)
    crowd: CrowdConfig = field(default_factory=CrowdConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    randomisation: RandomisationConfig = field(default_factory=RandomisationConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    outdoor: OutdoorConfig = field(default_factory=OutdoorConfig)
    generation: GenerationConfig = field(default_factory=GenerationConfig)
    substeps: int = 10  # motion integration steps per LiDAR frame
    version: int = 4  # bump when the simulator's output changes for the same parameters


def _hashable(obj: Any) -> Any:
    if is_dataclass(obj):
        return {f.name: _hashable(getattr(obj, f.name)) for f in fields(obj) if f.metadata.get("hash", True)}
    if isinstance(obj, dict):
        return {str(k): _hashable(v) for k, v in sorted(obj.items())}
    if isinstance(obj, (list, tuple)):
        return [_hashable(v) for v in obj]
    return obj


def config_to_dict(cfg: SimConfig) -> dict:
    """All fields as plain JSON-able data (including the non-hashed ones)."""
    return json.loads(json.dumps(asdict(cfg)))


def config_hash(cfg: SimConfig, length: int = 12) -> str:
    """Hex digest of every field that changes the generated data (not ``data_root``/``workers``/``progress``)."""
    blob = json.dumps(_hashable(cfg), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


def small_test_config(frames: int = 4, width: int = 160, height: int = 120, people: Range = (6.0, 10.0),
                      camera_stride: int = 1) -> SimConfig:
    """A tiny configuration for unit tests: few frames, small images, a guaranteed crowd."""
    cfg = SimConfig()
    cfg.camera = replace(cfg.camera, width=width, height=height)
    cfg.crowd = replace(cfg.crowd, count=people, hard_negative_ratio=0.0)
    cfg.generation = replace(cfg.generation, progress=False, workers=1, splits={
        "train": SplitConfig(sequences=2, frames=frames, camera_stride=camera_stride, seed_base=0),
        "val": SplitConfig(sequences=1, frames=frames, camera_stride=camera_stride, seed_base=1_000_000),
        "test": SplitConfig(sequences=1, frames=frames, camera_stride=camera_stride, seed_base=2_000_000),
    })
    return cfg
