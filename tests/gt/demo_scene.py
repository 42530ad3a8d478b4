"""Procedural scenes with exact geometry, for the ground-truth tests and benchmark.

A scene is a triangle mesh (world frame: x east, y north, z up, metres) made
of a displaced terrain grid and solids (boxes, thin poles, an overhang), a
lidar cloud sampled on it (stratified: about one point per cell of a
`1 / sqrt(density)` grid on each triangle, like a scan pattern, plus isotropic
Gaussian noise) with the true face normals, and cameras looking at it. The
exact depth of a camera is the mesh ray-cast through its pixel centres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import embreex.mesh_construction as embree_mesh
import embreex.rtcore_scene as embree_scene
import numpy as np
import pycolmap

from rdc.formats.mesh import TriangleMesh
from rdc.gt.camera import camera_rays


def look_at(centre: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """(3, 4) cam_from_world [R | t] of a camera at `centre` looking at `target` (COLMAP axes)."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])  # rows: camera axes in the world frame
    return np.column_stack([rotation, -rotation @ centre])


def box_triangles(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(12, 3, 3) triangles of an axis-aligned box, outward-facing (counter-clockwise)."""
    x0, y0, z0 = lower
    x1, y1, z1 = upper
    v = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ]
    )
    quads = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return v[np.array(tris)]


def terrain_height(x: np.ndarray, y: np.ndarray, amplitude_m: float, seed: int = 0) -> np.ndarray:
    """Height (metres) of the smooth terrain the grid samples, at (x, y)."""
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, 4)
    return amplitude_m * (
        0.5 * np.sin(x / 9.0 + phase[0]) * np.cos(y / 7.0 + phase[1])
        + 0.3 * np.sin(x / 3.1 + phase[2])
        + 0.2 * np.cos(y / 2.3 + phase[3])
    )


def terrain_triangles(
    size_m: float, spacing_m: float, amplitude_m: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A displaced grid centred on the origin: (vertices (V, 3), faces (F, 3))."""
    n = round(size_m / spacing_m) + 1
    axis = np.linspace(-size_m / 2, size_m / 2, n)
    x, y = np.meshgrid(axis, axis)
    z = terrain_height(x, y, amplitude_m, seed)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c, d = a + 1, a + n, a + n + 1
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return vertices, faces


LABELS = ("ground", "box", "pole", "overhang", "post")
"""Object names of the label values 0, 1, 2, ... (-1: nothing, the sky)."""


@dataclass
class DemoScene:
    """Exact geometry, a lidar cloud sampled on it, and cameras."""

    mesh: TriangleMesh
    labels: np.ndarray
    """(F,) object of each face of `mesh`: see `LABELS`."""
    lidar_xyz: np.ndarray
    lidar_normals: np.ndarray
    cameras: list[tuple[pycolmap.Camera, np.ndarray]]
    """(camera, cam_from_world (3, 4)) pairs."""


def sample_surface(
    triangles: np.ndarray,
    density_per_m2: float,
    noise_m: float,
    rng: np.random.Generator,
    keep: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Stratified points on triangles (T, 3, 3), plus N(0, noise_m) noise: (xyz, unit normals).

    `keep(points)` (noiseless (N, 3) -> (N,) bool) drops points before the noise.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1) / 2
    normals = cross / np.maximum(2 * area, 1e-12)[:, None]
    expected = area * density_per_m2
    counts = np.floor(expected + rng.uniform(size=len(area))).astype(np.int64)
    tri = np.repeat(np.arange(len(area)), counts)
    # stratify within each triangle: low-discrepancy (golden ratio) sequence plus jitter
    rank = np.arange(len(tri)) - np.repeat(np.cumsum(counts) - counts, counts)
    total = np.repeat(np.maximum(counts, 1), counts)
    jitter = rng.uniform(size=(len(tri), 2)) / np.sqrt(total)[:, None]
    u = np.mod((rank + 0.5) / total + jitter[:, 0], 1.0)
    v = np.mod(rank * 0.6180339887498949 + jitter[:, 1], 1.0)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    points = a[tri] + u[:, None] * (b[tri] - a[tri]) + v[:, None] * (c[tri] - a[tri])
    if keep is not None:
        kept = keep(points)
        points, tri = points[kept], tri[kept]
    points += rng.normal(scale=noise_m, size=points.shape)
    return points, normals[tri]


def make_scene(
    density_per_m2: float = 400.0,
    noise_m: float = 0.015,
    size_m: float = 24.0,
    seed: int = 0,
    width: int = 320,
    height: int = 240,
) -> DemoScene:
    """The test scene: terrain, a box, a thin pole, an overhang; a PINHOLE and an OPENCV camera.

    The pole is 8 cm square and 4 m tall; the overhang is a 3 x 2 m slab
    20 cm thick, 2.5 m above the ground on one post.
    """
    rng = np.random.default_rng(seed)
    amplitude = 0.3
    vertices, faces = terrain_triangles(size_m, 0.5, amplitude, seed)
    ground = vertices[faces]

    solids = [
        box_triangles(np.array([1.0, 1.0, -1.0]), np.array([4.0, 3.5, 2.5])),
        box_triangles(np.array([-1.04, -0.04, -1.0]), np.array([-0.96, 0.04, 4.0])),  # pole
        box_triangles(np.array([-4.0, 2.0, 2.5]), np.array([-1.0, 4.0, 2.7])),  # overhang
        box_triangles(np.array([-3.6, 2.9, -1.0]), np.array([-3.4, 3.1, 2.5])),  # its post
    ]
    solid = np.concatenate(solids)
    triangles = np.concatenate([ground, solid])
    mesh = TriangleMesh(triangles.reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3))
    labels = np.concatenate(
        [np.zeros(len(ground), np.int64)] + [np.full(12, i + 1) for i in range(len(solids))]
    )

    def above_ground(points: np.ndarray) -> np.ndarray:
        """The solids' parts buried in the terrain are not scanned."""
        return points[:, 2] > terrain_height(points[:, 0], points[:, 1], amplitude, seed) + 0.01

    ground_xyz, ground_normals = sample_surface(ground, density_per_m2, noise_m, rng)
    solid_xyz, solid_normals = sample_surface(solid, density_per_m2, noise_m, rng, above_ground)
    xyz = np.concatenate([ground_xyz, solid_xyz])
    normals = np.concatenate([ground_normals, solid_normals])

    pinhole = pycolmap.Camera(
        camera_id=1,
        model="PINHOLE",
        width=width,
        height=height,
        params=np.array([0.8 * width, 0.8 * width, width / 2, height / 2]),
    )
    opencv = pycolmap.Camera(
        camera_id=2,
        model="OPENCV",
        width=width,
        height=height,
        params=np.array(
            [0.7 * width, 0.72 * width, 0.52 * width, 0.48 * height, -0.08, 0.01, 0.001, -0.0005]
        ),
    )
    target = np.array([0.0, 1.5, 1.0])
    cameras = [
        (pinhole, look_at(np.array([-2.0, -9.0, 3.0]), target)),
        (opencv, look_at(np.array([3.0, -8.0, 4.5]), target)),
        (pinhole, look_at(np.array([-7.0, -2.0, 1.6]), np.array([0.0, 3.0, 1.5]))),
    ]
    return DemoScene(mesh, labels, xyz, normals.astype(np.float32), cameras)


def render_truth(
    scene: DemoScene, camera: pycolmap.Camera, cam_from_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (H, W) float32 z-depth (metres, `inf` = sky) and (H, W) object label of a camera.

    Ray casting of the true mesh through every pixel centre, distortion included.
    """
    rays = camera_rays(camera)
    rotation, translation = cam_from_world[:, :3], cam_from_world[:, 3]
    centre = -rotation.T @ translation
    scene_ = embree_scene.EmbreeScene()
    embree_mesh.TriangleMesh(scene_, scene.mesh.vertices, scene.mesh.faces)
    directions = rays.directions @ rotation.astype(np.float32)
    origins = np.broadcast_to(centre.astype(np.float32), directions.shape)
    hit = scene_.run(origins, directions, output=1)
    depth = np.full(rays.num_pixels, np.inf, dtype=np.float32)
    label = np.full(rays.num_pixels, -1, dtype=np.int64)
    found = hit["primID"] >= 0
    depth[rays.pixels[found]] = hit["tfar"][found]
    label[rays.pixels[found]] = scene.labels[hit["primID"][found]]
    shape = (rays.height, rays.width)
    return depth.reshape(shape), label.reshape(shape)
