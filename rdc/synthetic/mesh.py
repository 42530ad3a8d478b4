"""Triangle soup with per-face surface attributes, and a builder of simple solids.

Every face carries what texturing needs to be a function of the 3D position only:
a material, two texture axes (`u_axis`, `v_axis`, unit vectors of the scene
frame) and an offset, so that a surface point `P` (metres) has texture
coordinates `(P @ u_axis + offset_u, P @ v_axis + offset_v)` in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


class Material(IntEnum):
    """Surface materials; each has its own procedural texture atlas."""

    GRASS = 0
    PAVING = 1
    BRICK = 2
    PLASTER = 3
    ROOF = 4
    METAL = 5
    WOOD = 6
    ROCK = 7
    CONCRETE = 8


class LasClass(IntEnum):
    """ASPRS classification written in the LAS file for points on a face."""

    UNCLASSIFIED = 1
    GROUND = 2
    BUILDING = 6


@dataclass
class Mesh:
    """A triangle soup in the scene frame (x east, y north, z up, metres)."""

    triangles: F64
    """(N, 3, 3) vertex coordinates."""
    material: NDArray[np.uint8]
    las_class: NDArray[np.uint8]
    u_axis: NDArray[np.float32]
    """(N, 3) unit texture axis u of each face."""
    v_axis: NDArray[np.float32]
    uv_offset: NDArray[np.float32]
    """(N, 2) texture offset, metres."""
    tint: NDArray[np.float32]
    """(N, 3) colour multiplier of each face (per-object colour variation)."""

    def __len__(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def normals(self) -> NDArray[np.float32]:
        """(N, 3) unit face normals (orientation arbitrary)."""
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        n = np.cross(b - a, c - a)
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.maximum(length, 1e-12)).astype(np.float32)


def _unit(v: ArrayLike) -> F64:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def auto_axes(triangles: F64) -> tuple[F64, F64]:
    """Texture axes from each face's normal: horizontal faces get (x, y), others (tangent, z)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    flat = np.abs(n[:, 2]) > 0.85
    u = np.cross(np.array([0.0, 0.0, 1.0]), n)
    u_len = np.linalg.norm(u, axis=1, keepdims=True)
    u = np.where(flat[:, None], [1.0, 0.0, 0.0], u / np.maximum(u_len, 1e-12))
    v = np.where(flat[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    return u, v


class MeshBuilder:
    """Accumulates faces; `build()` returns the `Mesh`."""

    def __init__(self, rng: np.random.Generator):
        self._rng = rng
        self._parts: list[tuple[F64, int, int, F64, F64, F64, F64]] = []

    def random_offset(self) -> F64:
        """A texture offset (metres) that gives each object its own part of the atlas."""
        return self._rng.uniform(0.0, 500.0, size=2)

    def add(
        self,
        triangles: ArrayLike,
        material: Material,
        las_class: LasClass,
        u_axis: ArrayLike | None = None,
        v_axis: ArrayLike | None = None,
        offset: ArrayLike | None = None,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """Add faces `(n, 3, 3)`; axes `(3,)` or `(n, 3)`, automatic from the normals when None."""
        tris = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        n = tris.shape[0]
        if u_axis is None or v_axis is None:
            u, v = auto_axes(tris)
        else:
            u = np.broadcast_to(_unit(u_axis), (n, 3))
            v = np.broadcast_to(_unit(v_axis), (n, 3))
        off = self.random_offset() if offset is None else np.asarray(offset, dtype=np.float64)
        self._parts.append(
            (
                tris,
                int(material),
                int(las_class),
                np.asarray(u, dtype=np.float64),
                np.asarray(v, dtype=np.float64),
                np.broadcast_to(off, (n, 2)).astype(np.float64),
                np.broadcast_to(np.asarray(tint, dtype=np.float64), (n, 3)),
            )
        )

    def quad(
        self,
        corners: ArrayLike,
        material: Material,
        las_class: LasClass,
        offset: ArrayLike | None = None,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """A planar quad (4, 3) in order; u runs along corner 0 -> 1, v towards corner 3."""
        p = np.asarray(corners, dtype=np.float64)
        u = _unit(p[1] - p[0])
        side = p[3] - p[0]
        v = _unit(side - (side @ u) * u)
        tris = np.stack([p[[0, 1, 2]], p[[0, 2, 3]]])
        self.add(tris, material, las_class, u, v, offset, tint)

    def polygon_fan(
        self,
        points: ArrayLike,
        material: Material,
        las_class: LasClass,
        offset: ArrayLike | None = None,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """A planar convex polygon (k, 3) as a fan; u along its first edge."""
        p = np.asarray(points, dtype=np.float64)
        u = _unit(p[1] - p[0])
        normal = _unit(np.cross(p[1] - p[0], p[2] - p[0]))
        v = np.cross(normal, u)
        tris = np.stack([np.stack([p[0], p[i], p[i + 1]]) for i in range(1, len(p) - 1)])
        self.add(tris, material, las_class, u, v, offset, tint)

    def prism(
        self,
        base: ArrayLike,
        top_z: float,
        material_sides: Material,
        material_caps: Material,
        las_class: LasClass,
        bottom_cap: bool = False,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """A vertical prism over a convex polygon `base` (k, 3) (its z = bottom) up to `top_z`."""
        b = np.asarray(base, dtype=np.float64)
        t = b.copy()
        t[:, 2] = top_z
        offset = self.random_offset()
        k = len(b)
        for i in range(k):
            j = (i + 1) % k
            if np.linalg.norm(b[j] - b[i]) < 1e-9:
                continue
            self.quad([b[i], b[j], t[j], t[i]], material_sides, las_class, offset, tint)
        self.polygon_fan(t, material_caps, las_class, offset, tint)
        if bottom_cap:
            self.polygon_fan(b[::-1], material_caps, las_class, offset, tint)

    def box(
        self,
        centre_xy: ArrayLike,
        z0: float,
        z1: float,
        size_xy: tuple[float, float],
        yaw_rad: float,
        material_sides: Material,
        material_caps: Material,
        las_class: LasClass,
        bottom_cap: bool = False,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """A box, rotated by `yaw_rad` about z, from `z0` to `z1`."""
        self.prism(
            rectangle(centre_xy, size_xy, yaw_rad, z0),
            z1,
            material_sides,
            material_caps,
            las_class,
            bottom_cap,
            tint,
        )

    def beam(
        self,
        p0: ArrayLike,
        p1: ArrayLike,
        width: float,
        height: float,
        material: Material,
        las_class: LasClass,
        tint: ArrayLike = (1.0, 1.0, 1.0),
    ) -> None:
        """A beam of rectangular section (width horizontal, height) from `p0` to `p1`."""
        a = np.asarray(p0, dtype=np.float64)
        b = np.asarray(p1, dtype=np.float64)
        axis = _unit(b - a)
        side = np.cross(axis, [0.0, 0.0, 1.0])
        side = _unit(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0])
        up = np.cross(side, axis)
        hw, hh = width / 2, height / 2
        ring = [
            side * hw + up * hh,
            -side * hw + up * hh,
            -side * hw - up * hh,
            side * hw - up * hh,
        ]
        offset = self.random_offset()
        for i in range(4):
            j = (i + 1) % 4
            corners = [a + ring[i], b + ring[i], b + ring[j], a + ring[j]]
            self.quad(corners, material, las_class, offset, tint)
        self.polygon_fan([a + r for r in ring[::-1]], material, las_class, offset, tint)
        self.polygon_fan([b + r for r in ring], material, las_class, offset, tint)

    def build(self) -> Mesh:
        """The accumulated faces as one `Mesh`."""
        if not self._parts:
            raise ValueError("no faces were added")
        tris, mats, classes, us, vs, offs, tints = zip(*self._parts, strict=True)
        counts = [t.shape[0] for t in tris]
        return Mesh(
            triangles=np.concatenate(tris),
            material=np.repeat(np.array(mats, dtype=np.uint8), counts),
            las_class=np.repeat(np.array(classes, dtype=np.uint8), counts),
            u_axis=np.concatenate(us).astype(np.float32),
            v_axis=np.concatenate(vs).astype(np.float32),
            uv_offset=np.concatenate(offs).astype(np.float32),
            tint=np.concatenate(tints).astype(np.float32),
        )


def rectangle(centre_xy: ArrayLike, size_xy: tuple[float, float], yaw_rad: float, z: float) -> F64:
    """Corners (4, 3) of a rectangle rotated by `yaw_rad`, counter-clockwise, at height `z`."""
    cx, cy = np.asarray(centre_xy, dtype=np.float64)
    hx, hy = size_xy[0] / 2, size_xy[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    xy = local @ np.array([[c, s], [-s, c]]) + [cx, cy]
    return np.column_stack([xy, np.full(4, z)])


def icosphere(subdivisions: int) -> tuple[F64, NDArray[np.int64]]:
    """Unit sphere: vertices (V, 3) and faces (F, 3) of a subdivided icosahedron."""
    t = (1.0 + 5**0.5) / 2.0
    verts = [
        [-1, t, 0],
        [1, t, 0],
        [-1, -t, 0],
        [1, -t, 0],
        [0, -1, t],
        [0, 1, t],
        [0, -1, -t],
        [0, 1, -t],
        [t, 0, -1],
        [t, 0, 1],
        [-t, 0, -1],
        [-t, 0, 1],
    ]
    faces = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ]
    v = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in verts]
    f: list[tuple[int, int, int]] = [(a, b, c) for a, b, c in faces]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}
        new_faces: list[tuple[int, int, int]] = []
        for a, b, c in f:
            mids = []
            for i, j in ((a, b), (b, c), (c, a)):
                key = (min(i, j), max(i, j))
                if key not in cache:
                    m = v[i] + v[j]
                    v.append(m / np.linalg.norm(m))
                    cache[key] = len(v) - 1
                mids.append(cache[key])
            ab, bc, ca = mids
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = new_faces
    return np.array(v), np.array(f, dtype=np.int64)
