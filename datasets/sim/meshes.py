"""Triangle-mesh primitives in numpy (metres, the primitive's own frame) and mesh utilities.

Every primitive returns a :class:`Mesh` with float64 vertices ``(V, 3)`` and int32 triangles ``(T, 3)``
(counter-clockwise seen from outside). Hard edges (box faces, cylinder caps) have their own vertices so that
averaged vertex normals stay flat there and smooth elsewhere.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Mesh", "box", "ellipsoid", "tapered_cylinder", "cylinder", "tube", "torus", "prism", "loft", "merge",
           "transform", "pose", "vertex_normals"]


@dataclass
class Mesh:
    """Vertices ``(V, 3)`` float64 and triangles ``(T, 3)`` int32 (indices into ``vertices``)."""

    vertices: np.ndarray
    triangles: np.ndarray


def box(size: tuple[float, float, float] | np.ndarray, centre: tuple[float, float, float] | np.ndarray = (0, 0, 0)
        ) -> Mesh:
    """Axis-aligned box of ``size`` (x, y, z extents) centred at ``centre``: 24 vertices, 12 triangles."""
    sx, sy, sz = np.asarray(size, dtype=np.float64) / 2
    c = np.asarray(centre, dtype=np.float64)
    verts, tris = [], []
    # (normal axis, sign): each face as a quad with its own 4 vertices.
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = [a for a in range(3) if a != axis]
            quad = np.zeros((4, 3))
            quad[:, axis] = sign
            quad[:, u] = [-1, 1, 1, -1]
            quad[:, v] = [-1, -1, 1, 1]
            n = len(verts) * 4
            # orientation: make (q1-q0) x (q2-q0) point along sign * axis
            e = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            order = [0, 1, 2, 3] if e[axis] * sign > 0 else [0, 3, 2, 1]
            quad = quad[order]
            verts.append(quad)
            tris.extend([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    V = np.concatenate(verts) * np.array([sx, sy, sz]) + c
    return Mesh(V, np.asarray(tris, dtype=np.int32))


def ellipsoid(radii: tuple[float, float, float] | np.ndarray, centre: tuple[float, float, float] | np.ndarray = (0, 0, 0),
              n_lat: int = 8, n_lon: int = 12) -> Mesh:
    """Ellipsoid with semi-axes ``radii`` (x, y, z) around ``centre``; poles on the z axis."""
    r = np.asarray(radii, dtype=np.float64)
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.outer(np.sin(lat), np.cos(lon)), np.outer(np.sin(lat), np.sin(lon)),
                     np.repeat(np.cos(lat)[:, None], n_lon, axis=1)], axis=-1).reshape(-1, 3)
    V = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * r + np.asarray(centre, dtype=np.float64)
    tris = []
    top, bottom = 0, len(V) - 1
    for j in range(n_lon):
        tris.append([top, 1 + j, 1 + (j + 1) % n_lon])
    for i in range(n_lat - 2):
        a0, b0 = 1 + i * n_lon, 1 + (i + 1) * n_lon
        for j in range(n_lon):
            j1 = (j + 1) % n_lon
            tris.append([a0 + j, b0 + j, b0 + j1])
            tris.append([a0 + j, b0 + j1, a0 + j1])
    last = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        tris.append([last + j, bottom, last + (j + 1) % n_lon])
    return Mesh(V, np.asarray(tris, dtype=np.int32))


def tapered_cylinder(length: float, r_top: tuple[float, float], r_bottom: tuple[float, float], n_seg: int = 10,
                     caps: bool = True) -> Mesh:
    """Elliptic, tapered cylinder hanging from the origin down the -z axis to ``z = -length``.

    ``r_top``/``r_bottom`` are (x, y) semi-axes at the top (z = 0) and bottom. Caps get their own vertices.
    """
    ang = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    ct, st = np.cos(ang), np.sin(ang)
    top = np.column_stack([r_top[0] * ct, r_top[1] * st, np.zeros(n_seg)])
    bot = np.column_stack([r_bottom[0] * ct, r_bottom[1] * st, np.full(n_seg, -length)])
    V = [top, bot]
    tris = []
    for j in range(n_seg):
        j1 = (j + 1) % n_seg
        tris.append([j, n_seg + j, n_seg + j1])
        tris.append([j, n_seg + j1, j1])
    if caps:
        base = 2 * n_seg
        V.extend([top, bot, [[0, 0, 0]], [[0, 0, -length]]])
        ct_idx, cb_idx = base + 2 * n_seg, base + 2 * n_seg + 1
        for j in range(n_seg):
            j1 = (j + 1) % n_seg
            tris.append([ct_idx, base + j, base + j1])
            tris.append([cb_idx, base + n_seg + j1, base + n_seg + j])
    return Mesh(np.concatenate(V).astype(np.float64), np.asarray(tris, dtype=np.int32))


def cylinder(radius: float, height: float, base: tuple[float, float, float] | np.ndarray = (0, 0, 0), n_seg: int = 16,
             top_radius: float | None = None) -> Mesh:
    """Upright closed circular cylinder standing on ``base`` (its bottom centre) up to ``base z + height``.

    ``top_radius`` (default ``radius``) makes a truncated cone (a lamp shade, a bin wider at the top).
    """
    rt = radius if top_radius is None else top_radius
    T = np.eye(4)
    T[:3, 3] = np.asarray(base, dtype=np.float64) + np.array([0.0, 0.0, height])
    return transform(tapered_cylinder(height, (rt, rt), (radius, radius), n_seg=n_seg), T)


def _frame_along(direction: np.ndarray) -> np.ndarray:
    """Right-handed rotation ``(3, 3)`` whose third column is the unit vector ``direction``."""
    z = np.asarray(direction, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def tube(a: tuple[float, float, float] | np.ndarray, b: tuple[float, float, float] | np.ndarray, radius: float,
         n_seg: int = 8) -> Mesh:
    """Closed circular cylinder of ``radius`` whose axis runs from point ``a`` to point ``b`` (a frame tube, an arm)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    if length <= 0:
        raise ValueError("tube: a and b coincide")
    T = np.eye(4)
    T[:3, :3] = _frame_along(a - b)  # the primitive hangs down its -z axis: -z must map onto b - a
    T[:3, 3] = a
    return transform(tapered_cylinder(length, (radius, radius), (radius, radius), n_seg=n_seg), T)


def torus(major_radius: float, minor_radius: float, n_major: int = 24, n_minor: int = 8) -> Mesh:
    """Closed ring (torus) around the z axis in the x-y plane: tube ``minor_radius`` at ``major_radius`` from z."""
    if not 0 < minor_radius < major_radius:
        raise ValueError("torus: need 0 < minor_radius < major_radius")
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)[:, None]
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)[None, :]
    rho = major_radius + minor_radius * np.cos(v)
    z = np.broadcast_to(minor_radius * np.sin(v), (n_major, n_minor))
    V = np.stack([rho * np.cos(u), rho * np.sin(u), z], axis=-1).reshape(-1, 3)
    i = np.arange(n_major)[:, None]
    j = np.arange(n_minor)[None, :]
    p00 = i * n_minor + j
    p10 = ((i + 1) % n_major) * n_minor + j
    p11 = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    p01 = i * n_minor + (j + 1) % n_minor
    # (d/du x d/dv) points away from the tube axis: (p00, p10, p11) is counter-clockwise seen from outside.
    tris = np.concatenate([np.stack([p00, p10, p11], -1).reshape(-1, 3), np.stack([p00, p11, p01], -1).reshape(-1, 3)])
    return Mesh(V.astype(np.float64), tris.astype(np.int32))


def prism(profile: np.ndarray | list[tuple[float, float]], depth: float) -> Mesh:
    """Convex polygon ``profile`` ``(K, 2)`` in the x-z plane extruded along y over ``[-depth / 2, depth / 2]``.

    Closed; the profile may be given in either winding. Side faces and caps have their own vertices (flat).
    """
    p = np.asarray(profile, dtype=np.float64).reshape(-1, 2)
    if len(p) < 3:
        raise ValueError("prism: the profile needs at least 3 points")
    k = len(p)
    hy = depth / 2
    c = p.mean(axis=0)
    verts, tris = [], []
    for j in range(k):  # one quad per profile edge
        a, b = p[j], p[(j + 1) % k]
        n = len(verts)
        verts.extend([(a[0], -hy, a[1]), (b[0], -hy, b[1]), (b[0], hy, b[1]), (a[0], hy, a[1])])
        tris.extend([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    for y in (-hy, hy):  # caps: fans around the centroid
        n = len(verts)
        verts.append((c[0], y, c[1]))
        verts.extend((q[0], y, q[1]) for q in p)
        tris.extend([n, n + 1 + j, n + 1 + (j + 1) % k] for j in range(k))
    V = np.asarray(verts, dtype=np.float64)
    F = np.asarray(tris, dtype=np.int32)
    return Mesh(V, _outward(V, F, np.array([c[0], 0.0, c[1]])))


def _outward(V: np.ndarray, F: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Triangles ``F`` re-wound so that their normals point away from ``centre`` (valid for convex solids)."""
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", n, V[F].mean(axis=1) - centre) < 0
    F = F.copy()
    F[flip] = F[flip][:, [0, 2, 1]]
    return F


def loft(rings: list[tuple[float, float, float]] | np.ndarray, n_seg: int = 10, x_offsets: np.ndarray | None = None
         ) -> Mesh:
    """Closed tube through elliptic rings ``(z, rx, ry)`` (ordered top to bottom), with flat caps.

    ``x_offsets`` (one per ring, metres) shifts ring centres along x (e.g. a chest in front of the spine).
    """
    r = np.asarray(rings, dtype=np.float64).reshape(-1, 3)
    k = len(r)
    xo = np.zeros(k) if x_offsets is None else np.asarray(x_offsets, dtype=np.float64)
    ang = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    ca, sa = np.cos(ang), np.sin(ang)
    side = np.stack([np.column_stack([xo[i] + r[i, 1] * ca, r[i, 2] * sa, np.full(n_seg, r[i, 0])]) for i in range(k)])
    V = [side.reshape(-1, 3)]
    tris = []
    for i in range(k - 1):
        a, b = i * n_seg, (i + 1) * n_seg
        for j in range(n_seg):
            j1 = (j + 1) % n_seg
            tris.append([a + j, b + j, b + j1])
            tris.append([a + j, b + j1, a + j1])
    base = k * n_seg
    V.extend([side[0], side[-1], [[xo[0], 0, r[0, 0]]], [[xo[-1], 0, r[-1, 0]]]])
    ct, cb = base + 2 * n_seg, base + 2 * n_seg + 1
    for j in range(n_seg):
        j1 = (j + 1) % n_seg
        tris.append([ct, base + j, base + j1])
        tris.append([cb, base + n_seg + j1, base + n_seg + j])
    return Mesh(np.concatenate(V).astype(np.float64), np.asarray(tris, dtype=np.int32))


def transform(mesh: Mesh, T: np.ndarray) -> Mesh:
    """``mesh`` moved by the 4 x 4 rigid transform ``T``."""
    T = np.asarray(T, dtype=np.float64)
    return Mesh(mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.triangles)


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """4 x 4 rigid transform: rotation ``yaw`` (radians) about z, then translation ``(x, y, z)`` (metres)."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, z]
    return T


def merge(meshes: list[Mesh]) -> tuple[Mesh, np.ndarray]:
    """Concatenate meshes; also returns the source index of each triangle ``(T,)`` int32."""
    if not meshes:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32)), np.zeros(0, dtype=np.int32)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    V = np.concatenate([m.vertices for m in meshes])
    F = np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]).astype(np.int32)
    src = np.concatenate([np.full(len(m.triangles), i, dtype=np.int32) for i, m in enumerate(meshes)])
    return Mesh(V, F), src


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3)`` (unit length; zero where a vertex has no triangle)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(triangles)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        for c in range(3):
            vn[:, c] += np.bincount(f[:, k], weights=fn[:, c], minlength=len(v))
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, n, out=np.zeros_like(vn), where=n > 0)
