"""A small rendered image set with exact camera poses, for photogrammetry on real pixels.

The surface is a textured pit: the upper envelope of five planes (a flat floor
and four sloped walls), so no part of it hides another when seen from above
and a ray's first hit is the nearest of its plane crossings. Cameras look down
from a grid above it with a few degrees of tilt; images are rendered at twice
their size and downsampled (no aliasing, so SIFT finds the same points again).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: z = a * x + b * y + c for each plane; the surface is their maximum.
#: Walls rise from |x| = 2.5 m and |y| = 2 m at a slope of 0.7: depth enough that the
#: focal length is found (over a flatter pit, it trades against depth).
PLANES = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.7, 0.0, -0.7 * 2.5],
        [-0.7, 0.0, -0.7 * 2.5],
        [0.0, 0.7, -0.7 * 2.0],
        [0.0, -0.7, -0.7 * 2.0],
    ]
)
TEXTURE_EXTENT_M = 40.0
TEXTURE_SIZE = 2048


@dataclass(frozen=True)
class RenderedView:
    name: str
    cam_from_world_r: F64
    cam_from_world_t: F64

    @property
    def centre(self) -> F64:
        return np.asarray(-self.cam_from_world_r.T @ self.cam_from_world_t)


@dataclass(frozen=True)
class RenderedScene:
    root: Path
    size: tuple[int, int]
    focal: float
    views: list[RenderedView]

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.views]

    def centre(self, name: str) -> F64:
        return next(v.centre for v in self.views if v.name == name)

    @property
    def pinhole_params(self) -> tuple[float, float, float, float]:
        w, h = self.size
        return (self.focal, self.focal, w / 2, h / 2)


def _texture(seed: int) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    size = TEXTURE_SIZE
    image = np.zeros((size, size, 3), np.float32)
    for cells, weight in ((16, 0.35), (64, 0.3), (256, 0.25), (512, 0.1)):
        noise = rng.random((cells, cells, 3)).astype(np.float32)
        image += weight * cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)
    out = np.clip(image * 255, 0, 255).astype(np.uint8)
    for _ in range(1500):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        colour = [int(c) for c in rng.integers(0, 255, 3)]
        if rng.random() < 0.5:
            cv2.circle(out, (x, y), int(rng.integers(3, 14)), colour, -1)
        else:
            w, h = (int(v) for v in rng.integers(4, 24, 2))
            cv2.rectangle(out, (x, y), (x + w, y + h), colour, -1)
    return out


def _rotation(axis: F64, angle: float) -> F64:
    return np.asarray(cv2.Rodrigues(np.asarray(axis, np.float64) * angle)[0])


def _render(
    texture: NDArray[np.uint8],
    cam_from_world_r: F64,
    centre: F64,
    size: tuple[int, int],
    focal: float,
) -> NDArray[np.uint8]:
    w, h = 2 * size[0], 2 * size[1]
    f = 2 * focal
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays_cam = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], axis=-1)
    rays = rays_cam.reshape(-1, 3) @ cam_from_world_r  # world directions (R^T d)
    t = np.full(len(rays), np.inf)
    for a, b, c in PLANES:
        denominator = rays[:, 2] - a * rays[:, 0] - b * rays[:, 1]
        numerator = a * centre[0] + b * centre[1] + c - centre[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = numerator / denominator
        ti[~(ti > 0)] = np.inf
        t = np.minimum(t, ti)
    points = centre + t[:, None] * rays
    scale = TEXTURE_SIZE / TEXTURE_EXTENT_M
    map_x = ((points[:, 0] + TEXTURE_EXTENT_M / 2) * scale).astype(np.float32).reshape(h, w)
    map_y = ((points[:, 1] + TEXTURE_EXTENT_M / 2) * scale).astype(np.float32).reshape(h, w)
    big = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return np.asarray(cv2.resize(big, size, interpolation=cv2.INTER_AREA))


def render_scene(
    root: Path,
    *,
    grid: tuple[int, int] = (4, 4),
    spacing_m: float = 1.3,
    height_m: float = 6.0,
    size: tuple[int, int] = (320, 240),
    focal: float = 300.0,
    folder: str = "cam",
    seed: int = 0,
) -> RenderedScene:
    """`grid` views of the pit into `root/folder/NNN.jpg`, with their true poses."""
    rng = np.random.default_rng(seed)
    texture = _texture(seed)
    looking_down = np.diag([1.0, -1.0, -1.0])  # cam_from_world: x right, y down the image
    views = []
    (root / folder).mkdir(parents=True, exist_ok=True)
    k = 0
    for j in range(grid[1]):
        for i in range(grid[0]):
            x = (i - (grid[0] - 1) / 2) * spacing_m
            y = (j - (grid[1] - 1) / 2) * spacing_m
            centre = np.array([x, y, height_m + rng.uniform(-0.5, 0.5)])
            tilt = _rotation(rng.normal(size=3) / np.sqrt(3), np.deg2rad(rng.uniform(2, 8)))
            yaw = _rotation(np.array([0.0, 0.0, 1.0]), np.deg2rad(rng.uniform(-20, 20)))
            r = tilt @ looking_down @ yaw
            image = _render(texture, r, centre, size, focal)
            name = f"{folder}/{k:03d}.jpg"
            cv2.imwrite(str(root / name), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            views.append(RenderedView(name, r, -r @ centre))
            k += 1
    return RenderedScene(root, size, focal, views)
