"""Person-sized and pole-like non-person props (hard negatives): their triangle meshes, nothing about placement.

Every builder returns a :class:`Prop` in its **own frame** (metres): the ground it stands on at ``z = 0``, its
footprint centred on the origin, ``+x`` along its length (a bicycle's or a car's heading). A prop is a list of
closed, outward-wound :class:`Part` meshes, each with a material *key* (``"pole"``, ``"bark"``, ``"car_paint"``
...) that :mod:`datasets.sim.scene_builder` maps to a :class:`~datasets.sim.materials.Material`. ``half_extent`` is the
part of the footprint that blocks walkers (a tree's trunk, not its canopy). Sizes are arguments (the scene draws
them from :class:`~datasets.sim.config.FurnitureConfig` / :class:`~datasets.sim.config.OutdoorConfig`); the
``rng`` only draws shape details (number of hooks, coats, variants, blob bumps).

Indoor: :func:`coat_rack`, :func:`floor_lamp`, :func:`waste_bin`, :func:`bicycle`, :func:`standing_sign`.
Outdoor: :func:`tree`, :func:`bush`, :func:`bollard`, :func:`car`, :func:`street_pole`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import meshes as M

__all__ = ["Part", "Prop", "aabb_half_extent", "blob", "coat_rack", "floor_lamp", "waste_bin", "bicycle",
           "standing_sign", "tree", "bush", "bollard", "car", "street_pole", "CANOPY_MIN_HEIGHT"]

CANOPY_MIN_HEIGHT = 2.3  # metres: canopies start above the tallest walker (1.95 m), people pass under them


@dataclass
class Part:
    """One closed mesh of a prop (its own frame) and the key of its material."""

    mesh: M.Mesh
    material: str


@dataclass
class Prop:
    """A prop in its own frame: ``kind`` (``"bicycle"`` ...), parts, and the blocking footprint half sizes (x, y)."""

    kind: str
    parts: list[Part]
    half_extent: tuple[float, float]

    @property
    def height(self) -> float:
        """Top of the highest part above the prop's ground (metres)."""
        return float(max(p.mesh.vertices[:, 2].max() for p in self.parts))

    def placed(self, x: float, y: float, z: float, yaw: float) -> list[Part]:
        """The parts moved to world position ``(x, y, z)`` (ground under the prop) and heading ``yaw`` (rad)."""
        T = M.pose(x, y, z, yaw)
        return [Part(M.transform(p.mesh, T), p.material) for p in self.parts]

    def footprint(self, x: float, y: float, yaw: float) -> tuple[float, float, float, float]:
        """World axis-aligned box ``(x0, y0, x1, y1)`` around the blocking footprint placed at ``(x, y, yaw)``."""
        hx, hy = aabb_half_extent(self.half_extent, yaw)
        return x - hx, y - hy, x + hx, y + hy


def aabb_half_extent(half_extent: tuple[float, float], yaw: float) -> tuple[float, float]:
    """Half sizes of the axis-aligned box around a ``half_extent`` rectangle rotated by ``yaw``."""
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    hx, hy = half_extent
    return float(c * hx + s * hy), float(s * hx + c * hy)


def blob(rng: np.random.Generator, radii: tuple[float, float, float] | np.ndarray,
         centre: tuple[float, float, float] | np.ndarray, jitter: float = 0.25, n_lat: int = 8, n_lon: int = 12
         ) -> M.Mesh:
    """Irregular closed blob: an ellipsoid whose radius is modulated by a few smooth random waves.

    ``jitter`` is the largest relative radius change (the surface stays star-shaped around ``centre``, so it
    never self-intersects for ``jitter < 1``).
    """
    r = np.asarray(radii, dtype=np.float64)
    m = M.ellipsoid(r, (0.0, 0.0, 0.0), n_lat=n_lat, n_lon=n_lon)
    unit = m.vertices / r
    k = rng.normal(size=(4, 3)) * rng.uniform(1.5, 3.0, size=(4, 1))
    phase = rng.uniform(0, 2 * np.pi, 4)
    amp = rng.uniform(0.5, 1.0, 4)
    bump = np.sin(unit @ k.T + phase) @ amp / amp.sum()
    V = m.vertices * (1.0 + jitter * bump)[:, None] + np.asarray(centre, dtype=np.float64)
    return M.Mesh(V, m.triangles)


def _disc(radius: float, thickness: float, z: float = 0.0, n_seg: int = 16) -> M.Mesh:
    """Flat upright cylinder (a foot plate) from ``z`` to ``z + thickness``."""
    return M.cylinder(radius, thickness, (0.0, 0.0, z), n_seg=n_seg)


# ---------------------------------------------------------------------------------------------------- indoor
def coat_rack(rng: np.random.Generator, height: float, coats: int) -> Prop:
    """Pole on a round base (or splayed feet) with 4-6 hooks near the top and ``coats`` hanging coats."""
    r_pole = rng.uniform(0.015, 0.025)
    parts = [Part(M.cylinder(r_pole, height - 0.03, (0, 0, 0), n_seg=10), "pole"),
             Part(M.ellipsoid((0.035, 0.035, 0.03), (0, 0, height - 0.03), n_lat=5, n_lon=8), "pole")]
    if rng.random() < 0.5:
        base_r = rng.uniform(0.18, 0.25)
        parts.append(Part(_disc(base_r, 0.03), "pole"))
    else:
        base_r = rng.uniform(0.25, 0.32)
        for a in np.linspace(0, 2 * np.pi, 4, endpoint=False) + rng.uniform(0, np.pi / 2):
            foot = np.array([base_r * np.cos(a), base_r * np.sin(a), 0.015])
            parts.append(Part(M.tube(foot, (0, 0, 0.25), 0.012, n_seg=6), "pole"))
    n_hooks = int(rng.integers(4, 7))
    hook_len = rng.uniform(0.15, 0.25)
    angles = np.linspace(0, 2 * np.pi, n_hooks, endpoint=False) + rng.uniform(0, np.pi)
    for a in angles:
        root = np.array([0.0, 0.0, height - 0.2])  # the hook tips stay below the knob on top
        tip = root + hook_len * np.array([np.cos(a) * 0.8, np.sin(a) * 0.8, 0.6])
        parts.append(Part(M.tube(root, tip, 0.008, n_seg=6), "pole"))
    reach = base_r
    for a in rng.permutation(angles)[:coats]:
        rx, ry, rz = rng.uniform(0.08, 0.14), rng.uniform(0.18, 0.26), rng.uniform(0.35, 0.55)
        d = 0.03 + rx
        top = height - 0.2 + 0.6 * hook_len
        coat = M.ellipsoid((rx, ry, rz), (d, 0.0, top - rz), n_lat=7, n_lon=10)
        parts.append(Part(M.transform(coat, M.pose(0.0, 0.0, 0.0, float(a))), "coat"))
        reach = max(reach, d + rx, ry)
    return Prop("coat_rack", parts, (reach, reach))


def floor_lamp(rng: np.random.Generator, height: float) -> Prop:
    """Thin pole on a round base with a conical shade at the top (``height`` = top of the shade)."""
    base_r = rng.uniform(0.12, 0.18)
    shade_h = rng.uniform(0.2, 0.35)
    r_bottom, r_top = rng.uniform(0.17, 0.25), rng.uniform(0.09, 0.15)
    parts = [Part(_disc(base_r, 0.03), "pole"),
             Part(M.cylinder(rng.uniform(0.01, 0.018), height - 0.6 * shade_h, (0, 0, 0.0), n_seg=8), "pole"),
             Part(M.cylinder(r_bottom, shade_h, (0, 0, height - shade_h), n_seg=16, top_radius=r_top), "shade")]
    r = max(base_r, r_bottom)
    return Prop("floor_lamp", parts, (r, r))


def waste_bin(rng: np.random.Generator, height: float, diameter: float) -> Prop:
    """Round bin, slightly wider at the top, with a lid on half of them."""
    r = diameter / 2
    parts = [Part(M.cylinder(r * rng.uniform(0.85, 1.0), height, (0, 0, 0), n_seg=16, top_radius=r), "bin")]
    if rng.random() < 0.5:
        parts.append(Part(M.cylinder(r * 1.04, 0.04, (0, 0, height - 0.02), n_seg=16), "bin"))
    return Prop("bin", parts, (r * 1.04, r * 1.04))


def bicycle(rng: np.random.Generator, wheel_diameter: float) -> Prop:
    """Parked upright bicycle along ``+x``: two tyres (tori), diamond frame tubes, fork, handlebar, saddle."""
    R = wheel_diameter / 2
    s = R / 0.34  # frame geometry below is for 0.68 m wheels
    wb = rng.uniform(1.0, 1.1) * s
    rear, front = np.array([-wb / 2, 0, R]), np.array([wb / 2, 0, R])
    bb = np.array([-wb / 2 + 0.42 * s, 0, R - 0.06 * s])
    seat = bb + s * np.array([-0.16, 0, 0.52])
    head_top = np.array([wb / 2 - 0.17 * s, 0, R + 0.52 * s])
    head_bot = np.array([wb / 2 - 0.13 * s, 0, R + 0.36 * s])
    r_t = rng.uniform(0.014, 0.02)
    frame = [(seat, head_top), (bb, head_bot), (bb, seat), (head_bot, head_top)]
    thin = [(rear, bb), (rear, seat), (front, head_bot)]
    parts = [Part(M.tube(a, b, r_t, n_seg=8), "bike_frame") for a, b in frame]
    parts += [Part(M.tube(a + off, b, r_t * 0.6, n_seg=6), "bike_frame")
              for a, b in thin for off in (np.array([0, 0.05, 0]), np.array([0, -0.05, 0]))]
    stem = head_top + s * np.array([-0.05, 0, 0.08])
    half_bar = rng.uniform(0.25, 0.32)
    parts += [Part(M.tube(head_top, stem, r_t, n_seg=8), "bike_frame"),
              Part(M.tube(stem - [0, half_bar, 0], stem + [0, half_bar, 0], 0.012, n_seg=8), "bike_frame"),
              Part(M.tube(seat, seat + s * np.array([-0.04, 0, 0.14]), 0.013, n_seg=8), "bike_frame"),
              Part(M.ellipsoid((0.13, 0.07, 0.03), seat + s * np.array([-0.06, 0, 0.17]), n_lat=5, n_lon=8), "tyre")]
    tyre_r = rng.uniform(0.017, 0.026)
    upright = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)  # x-y -> x-z
    for hub in (rear, front):
        T = upright.copy()
        T[:3, 3] = hub
        parts.append(Part(M.transform(M.torus(R - tyre_r, tyre_r, n_major=28, n_minor=6), T), "tyre"))
        parts.append(Part(M.tube(hub - [0, 0.05, 0], hub + [0, 0.05, 0], 0.02, n_seg=8), "bike_frame"))
    return Prop("bicycle", parts, (wb / 2 + R, max(half_bar, 0.1)))


def standing_sign(rng: np.random.Generator, width: float, height: float) -> Prop:
    """A board on legs: boards wider than 0.9 m are whiteboards on two legs with feet, narrower ones are signs on
    one pole with a round base. ``height`` is the top of the board above the floor; the board faces ``+-x``."""
    if width > 0.9:
        board_h = min(rng.uniform(0.8, 1.2), height - 0.6)
        parts = [Part(M.box((0.03, width, board_h), (0, 0, height - board_h / 2)), "board")]
        foot = rng.uniform(0.22, 0.3)
        for y in (-(width / 2 - 0.05), width / 2 - 0.05):
            parts.append(Part(M.tube((0, y, 0.0), (0, y, height), 0.018, n_seg=8), "pole"))
            parts.append(Part(M.tube((-foot, y, 0.02), (foot, y, 0.02), 0.02, n_seg=8), "pole"))
        return Prop("sign", parts, (foot, width / 2))
    board_h = min(rng.uniform(0.5, 1.0) * width / 0.6, height - 0.6)
    base_r = rng.uniform(0.18, 0.25)
    parts = [Part(M.box((0.02, width, board_h), (0.03, 0, height - board_h / 2)), "board"),
             Part(M.cylinder(0.02, height - 0.05, (0, 0, 0), n_seg=8), "pole"),
             Part(_disc(base_r, 0.04), "pole")]
    return Prop("sign", parts, (base_r, max(base_r, width / 2)))


# ---------------------------------------------------------------------------------------------------- outdoor
def tree(rng: np.random.Generator, height: float, diameter: float, canopy_radius: float | None) -> Prop:
    """Slightly tapered trunk (``height`` tall) with, when ``canopy_radius`` is given and the trunk is tall enough,
    a blob canopy around its top whose underside stays above :data:`CANOPY_MIN_HEIGHT`."""
    r = diameter / 2
    parts = [Part(M.cylinder(r * 1.1, height, (0, 0, 0), n_seg=12, top_radius=r * 0.7), "bark")]
    if canopy_radius is not None:
        rz = 0.7 * canopy_radius
        centre_z = height + 0.3 * rz
        rz = min(rz, (centre_z - CANOPY_MIN_HEIGHT) / (1.0 + 0.3))  # the blob bumps out by up to 30 %
        if rz > 0.4:
            rxy = canopy_radius * rng.uniform(0.85, 1.15, 2)
            parts.append(Part(blob(rng, (rxy[0], rxy[1], rz), (0, 0, centre_z), jitter=0.25), "canopy"))
    return Prop("tree", parts, (r * 1.1, r * 1.1))


def bush(rng: np.random.Generator, size: float) -> Prop:
    """One to three overlapping irregular blobs about ``size`` across, slightly sunk into the ground."""
    parts = []
    lo, hi = np.zeros(2), np.zeros(2)
    for k in range(int(rng.integers(1, 4))):
        scale = 1.0 if k == 0 else rng.uniform(0.5, 0.8)
        rx, ry = size / 2 * scale, size / 2 * scale * rng.uniform(0.7, 1.0)
        rz = size * scale * rng.uniform(0.3, 0.45)
        c = np.array([0.0, 0.0, 0.8 * rz]) if k == 0 else np.array([*rng.normal(0, size * 0.3, 2), 0.7 * rz])
        parts.append(Part(blob(rng, (rx, ry, rz), c, jitter=0.2, n_lat=7, n_lon=10), "bush"))
        lo, hi = np.minimum(lo, c[:2] - (rx, ry)), np.maximum(hi, c[:2] + (rx, ry))
    # Re-centre the footprint on the origin.
    mid = (lo + hi) / 2
    T = M.pose(-float(mid[0]), -float(mid[1]), 0.0, 0.0)
    parts = [Part(M.transform(p.mesh, T), p.material) for p in parts]
    half = (hi - lo) / 2 * 0.9
    return Prop("bush", parts, (float(half[0]), float(half[1])))


def bollard(rng: np.random.Generator, diameter: float, height: float) -> Prop:
    """Short post with a domed or flat top and, on half of them, a retro-reflective band near the top."""
    r = diameter / 2
    dome = rng.random() < 0.5
    body_h = height - (0.5 * r if dome else 0.0)
    parts = [Part(M.cylinder(r, body_h, (0, 0, 0), n_seg=12), "bollard")]
    if dome:
        parts.append(Part(M.ellipsoid((r, r, 0.5 * r), (0, 0, body_h), n_lat=6, n_lon=12), "bollard"))
    if rng.random() < 0.5:
        parts.append(Part(M.cylinder(r * 1.04, 0.06, (0, 0, body_h - 0.15), n_seg=12), "reflector"))
    return Prop("bollard", parts, (r, r))


def car(rng: np.random.Generator, length: float, width: float, height: float) -> Prop:
    """Parked car along ``+x`` (front at ``+x``): chamfered body, glass greenhouse with an interior block behind
    it, roof, mirrors and four tyres. ``length`` x ``width`` x ``height`` are the overall sizes (metres)."""
    L, Wd, H = length, width, height
    c = rng.uniform(0.14, 0.2)  # ground clearance
    zb = H * rng.uniform(0.55, 0.62)  # belt line
    hood = rng.uniform(0.9, 1.15)
    body = [(-L / 2, c + 0.12), (-L / 2 + 0.12, c), (L / 2 - 0.12, c), (L / 2, c + 0.15), (L / 2, zb - 0.18),
            (L / 2 - 0.35, zb), (-L / 2 + 0.15, zb), (-L / 2, zb - 0.1)]
    rear_b, front_b = -L / 2 + 0.25, L / 2 - hood
    rear_t, front_t = rear_b + rng.uniform(0.2, 0.45), front_b - rng.uniform(0.6, 0.8)
    glass = [(rear_b, zb - 0.02), (front_b, zb - 0.02), (front_t, H - 0.04), (rear_t, H - 0.04)]
    roof = [(rear_t - 0.02, H - 0.07), (front_t + 0.02, H - 0.07), (front_t, H), (rear_t, H)]
    parts = [Part(M.prism(body, Wd - 0.04), "car_paint"),
             Part(M.prism(glass, Wd - 0.16), "glass"),
             Part(M.prism(roof, Wd - 0.18), "car_paint"),
             Part(M.box((front_b - rear_b - 0.9, Wd - 0.4, 0.4), ((front_b + rear_b) / 2 - 0.1, 0, zb + 0.15)),
                  "car_interior")]  # seats and headrests, seen through the windows
    for y in (-1, 1):
        parts.append(Part(M.box((0.12, 0.12, 0.09), (front_b - 0.05, y * (Wd / 2 - 0.02), zb + 0.1)), "car_paint"))
        yy = y * (Wd / 2 - 0.09)  # window pillars, just proud of the glass: A, C (sloped) and B (upright)
        for xa, xb in ((front_b, front_t), (rear_b, rear_t)):
            parts.append(Part(M.tube((xa, yy, zb - 0.02), (xb, yy, H - 0.05), 0.04, n_seg=6), "car_paint"))
        xm = (front_t + rear_t) / 2 + 0.15
        parts.append(Part(M.box((0.1, 0.08, H - zb), (xm, yy, (H + zb) / 2 - 0.02)), "car_paint"))
    rw = rng.uniform(0.3, 0.34)
    axle = L / 2 - rng.uniform(0.75, 0.9)
    for x in (-axle, axle):
        for y in (-1, 1):
            a, b = (x, y * (Wd / 2 - 0.22), rw), (x, y * Wd / 2, rw)
            parts.append(Part(M.tube(a, b, rw, n_seg=16), "tyre"))
    return Prop("car", parts, (L / 2, Wd / 2 + 0.05))


def street_pole(rng: np.random.Generator, diameter: float, height: float, light: bool) -> Prop:
    """Street-light (``light``: an arm and a lamp head at the top) or sign pole (a plate at 2.0-2.6 m), on a
    thicker base section."""
    r = diameter / 2
    parts = [Part(M.cylinder(r, height, (0, 0, 0), n_seg=12, top_radius=r * 0.8), "pole"),
             Part(M.cylinder(r * 1.5, rng.uniform(0.3, 0.8), (0, 0, 0), n_seg=12), "pole")]
    if light:
        arm = rng.uniform(0.6, 1.8)
        tip = np.array([arm, 0.0, height + 0.2])
        parts += [Part(M.tube((0, 0, height - 0.15), tip, r * 0.4, n_seg=8), "pole"),
                  Part(M.box((0.5, 0.22, 0.12), tip + [0.2, 0, -0.02]), "lamp")]
    else:
        w, h = rng.uniform(0.4, 0.8), rng.uniform(0.4, 0.8)
        z = rng.uniform(2.0, 2.6)
        parts.append(Part(M.box((0.02, w, h), (r + 0.02, 0, min(z, height - h / 2))), "sign"))
    return Prop("pole", parts, (r * 1.5, r * 1.5))
