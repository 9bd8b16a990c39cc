"""Articulated pedestrians: body shape, clothing, gait and the posed triangle mesh.

Person frame: origin on the floor under the pelvis, x forward (the person's heading), y left, z up (metres).
The body is a kinematic tree of simple parts (head, neck, torso, pelvis, upper/lower arms, hands, upper/lower
legs, feet, optional carried bag/box). :meth:`PersonModel.pose` returns the vertices for a gait phase; the
walking gait ties leg and arm swing to the distance walked (one stride = one cycle of the phase).

Stature: the head apex is at ``H - 2 * foot_clearance`` in the neutral standing pose with the soles at
``foot_clearance``; gait only lowers the body, so the mesh always lies within ``[0, H]`` vertically.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import meshes as M
from .config import MaterialConfig, PedestrianConfig
from .materials import Material

__all__ = ["PersonSpec", "PersonModel", "draw_person_spec", "BEHAVIOURS"]

BEHAVIOURS = ("walk", "stand", "sit")


@dataclass
class PersonSpec:
    """A person's fixed attributes (drawn once per sequence)."""

    height: float  # stature, metres
    width_scale: float
    depth_scale: float
    speed: float  # preferred walking speed, m/s
    hip_swing: float  # radians amplitude at 1.3 m/s
    arm_swing: float
    behaviour: str  # one of BEHAVIOURS
    carry: str  # "none", "bag" (in the right hand) or "box" (in front, both hands)
    long_sleeves: bool
    long_hair: bool
    shirt: Material
    trousers: Material
    skin: Material
    hair: Material
    shoes: Material
    carried: Material


def _cloth_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    # Mix of saturated and muted clothing colours.
    hue = rng.uniform(0, 1)
    sat = rng.choice([rng.uniform(0.0, 0.2), rng.uniform(0.3, 0.9)])
    val = rng.uniform(0.12, 0.9)
    h6 = hue * 6
    c = val * sat
    x = c * (1 - abs(h6 % 2 - 1))
    rgb = [(c, x, 0), (x, c, 0), (0, c, x), (0, x, c), (x, 0, c), (c, 0, x)][int(h6) % 6]
    m = val - c
    return tuple(float(v + m) for v in rgb)


def draw_person_spec(cfg: PedestrianConfig, mats: MaterialConfig, rng: np.random.Generator, behaviour: str) -> PersonSpec:
    """Draw body, clothing and gait parameters; ``mats`` gives the reflectivity ranges."""
    u = lambda r: float(rng.uniform(r[0], r[1]))  # noqa: E731
    pattern = rng.random() < mats.shirt_pattern_prob
    axis = (0.0, 0.0, 1.0) if rng.random() < 0.7 else (0.0, 1.0, 0.0)
    shirt = Material("shirt", _cloth_colour(rng), "stripes" if pattern else "noise", u((0.03, 0.12)) if pattern else 0.05,
                     u((0.1, 0.35)) if pattern else u((0.02, 0.1)), axis, u(mats.cloth_reflectivity),
                     texture_phase=u((0, 1)))
    trousers = Material("trousers", _cloth_colour(rng) if rng.random() < 0.5 else
                        tuple(np.clip(rng.uniform(0.05, 0.35) + np.array([0, 0.01, 0.06]) * rng.random(), 0, 1).tolist()),
                        "noise", 0.04, u((0.02, 0.08)), (0, 0, 1), u(mats.cloth_reflectivity))
    tone = cfg.skin_tones[int(rng.integers(len(cfg.skin_tones)))]
    skin = Material("skin", tuple(np.clip(np.asarray(tone) * u((0.92, 1.05)), 0, 1).tolist()), "plain", 1.0, 0.0,
                    (0, 0, 1), u(mats.skin_reflectivity))
    hc = cfg.hair_colours[int(rng.integers(len(cfg.hair_colours)))]
    hair = Material("hair", tuple(hc), "noise", 0.01, 0.15, (0, 0, 1), 0.1)
    shoes = Material("shoes", tuple([float(rng.uniform(0.03, 0.4))] * 3), "plain", 1.0, 0.0, (0, 0, 1), 0.2)
    carried_col = (0.62, 0.45, 0.26) if rng.random() < 0.5 else _cloth_colour(rng)
    carried = Material("carried", carried_col, "noise", 0.05, 0.05, (0, 0, 1), u(mats.furniture_reflectivity))
    carry = "none"
    if behaviour != "sit" and rng.random() < cfg.carry_prob:
        carry = "bag" if rng.random() < 0.6 else "box"
    return PersonSpec(height=u(cfg.height), width_scale=u(cfg.width_scale), depth_scale=u(cfg.depth_scale),
                      speed=u(cfg.speed), hip_swing=np.radians(u(cfg.hip_swing_deg)),
                      arm_swing=np.radians(u(cfg.arm_swing_deg)), behaviour=behaviour, carry=carry,
                      long_sleeves=bool(rng.random() < 0.5), long_hair=bool(rng.random() < 0.35), shirt=shirt,
                      trousers=trousers, skin=skin, hair=hair, shoes=shoes, carried=carried)


def _Ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _Rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _flex(a: float) -> np.ndarray:
    """Rotation that swings a limb hanging down -z forward (+x) by ``a`` radians."""
    return _Ry(-a)


def _se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


class PersonModel:
    """Part meshes of one person plus the forward kinematics of its gait.

    ``triangles`` and ``part_material`` (a key of :attr:`materials` per triangle) are fixed; :meth:`pose` gives
    the vertices in the person frame.
    """

    PARTS = ("head", "neck", "torso", "pelvis", "upper_arm_l", "lower_arm_l", "hand_l", "upper_arm_r",
             "lower_arm_r", "hand_r", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r", "carried")

    def __init__(self, spec: PersonSpec, cfg: PedestrianConfig) -> None:
        self.spec, self.cfg = spec, cfg
        H = spec.height
        s = H / 1.75  # lengths scale with stature
        ws, ds = spec.width_scale, spec.depth_scale
        n = cfg.mesh_segments
        self.clear = cfg.foot_clearance
        self.seat_height = 0.45  # set by the caller for sitting people (metres)
        top = H - 2 * self.clear  # head apex in the neutral pose, before the soles are lifted
        # Joint heights (neutral pose, person frame before lifting the soles).
        self.ankle_h = 0.045 * H
        self.shank_len = 0.235 * H
        self.thigh_len = 0.24 * H
        self.hip_z = self.ankle_h + self.shank_len + self.thigh_len
        self.hip_y = 0.085 * s * ws
        self.shoulder_z = 0.815 * H
        self.shoulder_y = (0.185 * ws - 0.035) * s
        self.upper_arm_len = 0.172 * H
        self.forearm_len = 0.145 * H
        self.neck_z = 0.84 * H
        head_rz = 0.066 * H
        head_c = top - head_rz
        parts: dict[str, tuple[M.Mesh, str | np.ndarray]] = {}
        head = M.ellipsoid((0.098 * s, 0.078 * s, head_rz), (0.01 * s, 0, head_c), n_lat=8, n_lon=12)
        self.head_centre = np.array([0.01 * s, 0.0, head_c])
        parts["head"] = (head, self._hair_mask(head, head_rz))
        neck_top = head_c - 0.6 * head_rz
        parts["neck"] = (M.transform(M.tapered_cylinder(neck_top - (self.neck_z - 0.02 * H), (0.05 * s, 0.05 * s),
                                                        (0.055 * s, 0.055 * s), n_seg=n),
                                     _se3(np.eye(3), np.array([0, 0, neck_top]))), "skin")
        torso_rings = [(self.neck_z + 0.005 * H, 0.065 * s * ds, 0.08 * s * ws),
                       (self.shoulder_z + 0.005 * H, 0.10 * s * ds, 0.165 * s * ws),
                       (self.shoulder_z - 0.03 * H, 0.115 * s * ds, 0.18 * s * ws),
                       (0.73 * H, 0.118 * s * ds, 0.165 * s * ws),
                       (0.63 * H, 0.10 * s * ds, 0.145 * s * ws),
                       (0.56 * H, 0.105 * s * ds, 0.155 * s * ws)]
        parts["torso"] = (M.loft(torso_rings, n_seg=n + 4, x_offsets=[0, 0, 0.01 * s, 0.012 * s, 0.0, 0.0]), "shirt")
        pelvis_rings = [(0.585 * H, 0.103 * s * ds, 0.15 * s * ws), (0.51 * H, 0.11 * s * ds, 0.16 * s * ws),
                        (0.465 * H, 0.09 * s * ds, 0.13 * s * ws)]
        parts["pelvis"] = (M.loft(pelvis_rings, n_seg=n + 4), "trousers")
        # Limbs hang from their joint down -z (joint-local frames).
        sleeve = "shirt"
        forearm_mat = "shirt" if spec.long_sleeves else "skin"
        for side in ("l", "r"):
            parts[f"upper_arm_{side}"] = (M.tapered_cylinder(self.upper_arm_len + 0.02 * s, (0.048 * s, 0.048 * s),
                                                             (0.038 * s, 0.038 * s), n_seg=n), sleeve)
            parts[f"lower_arm_{side}"] = (M.tapered_cylinder(self.forearm_len, (0.037 * s, 0.037 * s),
                                                             (0.028 * s, 0.028 * s), n_seg=n), forearm_mat)
            parts[f"hand_{side}"] = (M.ellipsoid((0.03 * s, 0.022 * s, 0.055 * s), (0, 0, -0.05 * s), n_lat=5, n_lon=8),
                                     "skin")
            parts[f"thigh_{side}"] = (M.tapered_cylinder(self.thigh_len + 0.03 * s, (0.085 * s * ds, 0.08 * s * ws),
                                                         (0.058 * s, 0.056 * s), n_seg=n), "trousers")
            parts[f"shank_{side}"] = (M.tapered_cylinder(self.shank_len + 0.01 * s, (0.058 * s, 0.055 * s),
                                                         (0.04 * s, 0.04 * s), n_seg=n), "trousers")
            foot_len = 0.14 * H
            fh = self.ankle_h + 0.01 * s
            parts[f"foot_{side}"] = (M.loft([(0.0, 0.045 * s, 0.04 * s), (-fh, 0.05 * s, 0.045 * s)], n_seg=8,
                                            x_offsets=[0.0, 0.0]), "shoes")
            parts[f"foot_{side}"] = (M.merge([parts[f"foot_{side}"][0],
                                              M.box((foot_len * 0.75, 0.085 * s, fh * 0.6),
                                                    (0.3 * foot_len, 0, -fh * 0.7))])[0], "shoes")
        carried = {"bag": M.box((0.32 * s, 0.12 * s, 0.30 * s), (0, 0, -0.24 * s)),
                   "box": M.box((0.32 * s, 0.38 * s, 0.26 * s), (0, 0, 0))}.get(spec.carry)
        if carried is not None:
            parts["carried"] = (carried, "carried")
        self.part_names = [p for p in self.PARTS if p in parts]
        meshes = [parts[p][0] for p in self.part_names]
        merged, src = M.merge(meshes)
        self.local_vertices = merged.vertices
        self.triangles = merged.triangles
        self.vertex_part = np.concatenate([np.full(len(m.vertices), i) for i, m in enumerate(meshes)])
        mats = []
        for p in self.part_names:
            key = parts[p][1]
            if isinstance(key, np.ndarray):
                mats.append(np.where(key, "hair", "skin"))
            else:
                mats.append(np.full(len(parts[p][0].triangles), key))
        self.triangle_material_key = np.concatenate(mats)
        self._foot_parts = [self.part_names.index("foot_l"), self.part_names.index("foot_r")]
        self.materials = {"shirt": spec.shirt, "trousers": spec.trousers, "skin": spec.skin, "hair": spec.hair,
                          "shoes": spec.shoes, "carried": spec.carried}

    def _hair_mask(self, head: M.Mesh, rz: float) -> np.ndarray:
        """Per-triangle True where the head is hair (top and back; down to the neck for long hair)."""
        c = head.vertices[head.triangles].mean(axis=1) - self.head_centre
        rx = np.abs(head.vertices[:, 0] - self.head_centre[0]).max()
        back_limit = -0.95 if self.spec.long_hair else -0.35
        top = c[:, 2] > 0.45 * rz - 0.35 * np.clip(c[:, 0] / rx, -1, 0) * rz
        back = (c[:, 0] < -0.25 * rx) & (c[:, 2] > back_limit * rz)
        return top | back

    def gait_envelope(self, phases: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """Person-frame xy extents ``(lo (2,), hi (2,))`` of the posed mesh over ``phases`` evenly spaced phases of
        one stride at full amplitude, and standing (computed once, then cached; idle motion at ``t = 0``)."""
        cached = getattr(self, "_envelope", None)
        if cached is None or cached[0] != phases:
            poses = [self.pose(2 * np.pi * k / phases, 1.0) for k in range(phases)] + [self.pose(0.0, 0.0)]
            xy = np.concatenate([v[:, :2] for v in poses])
            cached = (phases, xy.min(axis=0), xy.max(axis=0))
            self._envelope = cached
        return cached[1].copy(), cached[2].copy()

    def pose(self, phase: float, gait: float, t: float = 0.0) -> np.ndarray:
        """Vertices ``(V, 3)`` in the person frame.

        Args:
            phase: gait phase (radians); one period per stride.
            gait: 0 (standing) .. 1 (full walking amplitude); ignored for sitting people.
            t: time (s) for small idle motions.
        """
        sp = self.spec
        T: dict[str, np.ndarray] = {}
        sitting = sp.behaviour == "sit"
        lean = 0.05 * gait
        root_R = _Ry(lean)
        if sitting:
            hip_a = {"l": np.pi / 2, "r": np.pi / 2 - 0.1}
            knee_a = {}
            sh_a = {"l": 0.35, "r": 0.45}
            el_a = {"l": 1.1, "r": 1.0}
        else:
            hip_a = {"l": sp.hip_swing * gait * np.sin(phase), "r": sp.hip_swing * gait * np.sin(phase + np.pi)}
            knee_a = {k: np.radians(self.cfg.knee_bend_deg) * gait * max(0.0, np.cos(ph)) ** 1.5 + 0.05 * gait
                      for k, ph in (("l", phase), ("r", phase + np.pi))}
            idle = 0.03 * np.sin(0.7 * t + sp.height * 10)
            sh_a = {"l": -sp.arm_swing * gait * np.sin(phase) + idle, "r": -sp.arm_swing * gait * np.sin(phase + np.pi) - idle}
            el_a = {"l": 0.2 + 0.25 * gait * (1 + np.sin(phase + np.pi)) / 2,
                    "r": 0.2 + 0.25 * gait * (1 + np.sin(phase)) / 2}
        if sp.carry == "bag":
            sh_a["r"], el_a["r"] = 0.3 * sh_a["r"], 0.1
        elif sp.carry == "box":
            sh_a = {"l": 0.55, "r": 0.55}
            el_a = {"l": 0.9, "r": 0.9}
        hip_origin = np.array([0.0, 0.0, self.hip_z])
        T["pelvis"] = _se3(np.eye(3), np.zeros(3))
        upper = _se3(root_R, hip_origin) @ _se3(np.eye(3), -hip_origin)  # torso leans about the hip centre
        for p in ("head", "neck", "torso"):
            T[p] = upper
        for side, sy in (("l", 1.0), ("r", -1.0)):
            shoulder = upper @ _se3(np.eye(3), np.array([0.0, sy * self.shoulder_y, self.shoulder_z]))
            abd = _Rx(sy * (0.07 if sp.carry != "box" else -0.12))
            T_ua = shoulder @ _se3(abd @ _flex(sh_a[side]), np.zeros(3))
            T[f"upper_arm_{side}"] = T_ua
            T_la = T_ua @ _se3(_flex(el_a[side]), np.array([0, 0, -self.upper_arm_len]))
            T[f"lower_arm_{side}"] = T_la
            T[f"hand_{side}"] = T_la @ _se3(np.eye(3), np.array([0, 0, -self.forearm_len]))
            T_th = _se3(_flex(hip_a[side]), np.array([0.0, sy * self.hip_y, self.hip_z]))
            T[f"thigh_{side}"] = T_th
            if sitting:
                knee_world_z = self.hip_z + self.sit_offset()[2]  # thigh horizontal; shank hangs to the floor
                drop = knee_world_z - self.ankle_h - self.clear
                tilt = np.arccos(np.clip(drop / self.shank_len, -1, 1)) if drop < self.shank_len else 0.0
                knee_rel = _flex(-hip_a[side] + tilt)
            else:
                knee_rel = _flex(-knee_a[side])
            T_sh = T_th @ _se3(knee_rel, np.array([0, 0, -self.thigh_len]))
            T[f"shank_{side}"] = T_sh
            ankle = T_sh @ np.array([0, 0, -self.shank_len, 1.0])
            foot_pitch = 0.0 if sitting else -0.15 * gait * np.sin(phase + (0 if side == "l" else np.pi) - 0.6)
            T[f"foot_{side}"] = _se3(_Ry(foot_pitch), ankle[:3])
        if sp.carry == "bag":
            T["carried"] = T["hand_r"] @ _se3(np.eye(3), np.array([0, 0, -0.05]))
            T["carried"][:3, :3] = np.eye(3)  # hangs vertically from the hand
        elif sp.carry == "box":
            hl, hr = T["hand_l"][:3, 3], T["hand_r"][:3, 3]
            c = (hl + hr) / 2 + np.array([0.06, 0.0, 0.05]) * (sp.height / 1.75)
            T["carried"] = _se3(np.eye(3), c)
        Rs = np.stack([T[p][:3, :3] for p in self.part_names])
        ts = np.stack([T[p][:3, 3] for p in self.part_names])
        vp = self.vertex_part
        V = np.einsum("vij,vj->vi", Rs[vp], self.local_vertices) + ts[vp]
        feet = np.isin(vp, self._foot_parts)
        if sitting:
            V += self.sit_offset()
            V[:, 2] += max(0.0, self.clear - V[feet, 2].min())  # short people's feet dangle, never below the floor
        else:
            V[:, 2] += self.clear - V[feet, 2].min()
        return V

    def sit_offset(self) -> np.ndarray:
        """Translation (person frame) that puts the thighs' underside on the seat (:attr:`seat_height` metres)."""
        thigh_r = 0.078 * self.spec.height / 1.75
        return np.array([-0.06, 0.0, self.seat_height + thigh_r - self.hip_z])
