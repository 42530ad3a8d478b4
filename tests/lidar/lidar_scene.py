"""Small generated clouds with known geometry for the lidar tests.

Not the project's synthetic scene (rdc.synthetic): just surfaces whose normals
and positions are known exactly, sampled at random, with Gaussian noise.
"""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
from scipy.spatial.transform import Rotation


def terrain_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A hilly terrain (metres): slopes of a few degrees to about 25 degrees."""
    return (
        1.5 * np.sin(x / 7.0) * np.cos(y / 9.0)
        + 0.8 * np.sin(0.31 * x + 0.17 * y)
        + 0.4 * np.cos(0.9 * y - 0.2 * x)
        + 0.02 * x
    )


def terrain_normals(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Upward unit normals of `terrain_height` (analytic gradient)."""
    dzdx = (
        1.5 / 7.0 * np.cos(x / 7.0) * np.cos(y / 9.0)
        + 0.8 * 0.31 * np.cos(0.31 * x + 0.17 * y)
        + 0.4 * 0.2 * np.sin(0.9 * y - 0.2 * x)
        + 0.02
    )
    dzdy = (
        -1.5 / 9.0 * np.sin(x / 7.0) * np.sin(y / 9.0)
        + 0.8 * 0.17 * np.cos(0.31 * x + 0.17 * y)
        - 0.4 * 0.9 * np.sin(0.9 * y - 0.2 * x)
    )
    n = np.column_stack([-dzdx, -dzdy, np.ones_like(x)])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# boxes: (x0, y0, x1, y1, height above the terrain at their centre)
BOXES = ((5.0, 5.0, 12.0, 10.0, 6.0), (20.0, 22.0, 26.0, 34.0, 9.0), (28.0, 4.0, 33.0, 9.0, 4.0))


def textured_scene(
    n_points: int, size_m: float = 40.0, noise_m: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and true normals (N, 3) on a terrain with three boxes (walls and roofs)."""
    rng = np.random.default_rng(seed)
    n_ground = n_points // 2
    x = rng.uniform(0, size_m, n_ground)
    y = rng.uniform(0, size_m, n_ground)
    parts = [np.column_stack([x, y, terrain_height(x, y)])]
    normals = [terrain_normals(x, y)]
    faces: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # origin, u, v, normal
    for x0, y0, x1, y1, h in BOXES:
        base = float(terrain_height(np.array([(x0 + x1) / 2]), np.array([(y0 + y1) / 2]))[0]) - 1.0
        top = base + h + 1.0
        o = np.array
        faces.append((o([x0, y0, top]), o([x1 - x0, 0, 0]), o([0, y1 - y0, 0]), o([0, 0, 1.0])))
        faces.append(
            (o([x0, y0, base]), o([x1 - x0, 0, 0]), o([0, 0, top - base]), o([0, -1.0, 0]))
        )
        faces.append((o([x0, y1, base]), o([x1 - x0, 0, 0]), o([0, 0, top - base]), o([0, 1.0, 0])))
        faces.append(
            (o([x0, y0, base]), o([0, y1 - y0, 0]), o([0, 0, top - base]), o([-1.0, 0, 0]))
        )
        faces.append((o([x1, y0, base]), o([0, y1 - y0, 0]), o([0, 0, top - base]), o([1.0, 0, 0])))
    areas = np.array([np.linalg.norm(np.cross(u, v)) for _, u, v, _ in faces])
    counts = rng.multinomial(n_points - n_ground, areas / areas.sum())
    for (origin, u, v, normal), count in zip(faces, counts, strict=True):
        a, b = rng.uniform(0, 1, (2, count))
        parts.append(origin + a[:, None] * u + b[:, None] * v)
        normals.append(np.tile(normal, (count, 1)))
    points = np.vstack(parts)
    if noise_m > 0:
        points = points + rng.normal(0.0, noise_m, points.shape)
    return points, np.vstack(normals)


def perturbation(
    angle_deg: float,
    axis: tuple[float, float, float],
    translation_m: tuple[float, float, float],
    centre: np.ndarray,
) -> np.ndarray:
    """4x4 rigid transform: rotation by `angle_deg` about `axis` through `centre`, then a shift."""
    rotation = Rotation.from_rotvec(
        np.radians(angle_deg) * np.asarray(axis) / np.linalg.norm(axis)
    ).as_matrix()
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = centre - rotation @ centre + np.asarray(translation_m)
    return transform


def write_las(
    path: Path,
    xyz: np.ndarray,
    *,
    version: str = "1.2",
    point_format: int = 3,
    scale: float = 0.001,
    crs: str | None = None,
    rgb: bool = True,
) -> Path:
    """Write `xyz` (system coordinates) as a LAS/LAZ file with laspy."""
    header = laspy.LasHeader(version=version, point_format=point_format)
    header.scales = np.array([scale, scale, scale])
    header.offsets = np.floor(xyz.min(axis=0))
    if crs is not None:
        import pyproj

        header.add_crs(pyproj.CRS.from_user_input(crs))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    names = set(las.point_format.dimension_names)
    n = len(xyz)
    las.intensity = (np.arange(n) % 1000).astype(np.uint16)
    if rgb and {"red", "green", "blue"} <= names:
        las.red = (np.arange(n) % 256 * 257).astype(np.uint16)
        las.green = np.full(n, 128 * 257, dtype=np.uint16)
        las.blue = np.zeros(n, dtype=np.uint16)
    las.write(path)
    return path
