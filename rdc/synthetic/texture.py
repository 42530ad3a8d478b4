"""Procedural surface colour: a function of the surface point only, the same from every view.

Each material has a periodic texture atlas (multi-octave noise, mortar and
joints, grain, stains; RGB, mipmapped) sampled at the point's texture
coordinates in metres (`rdc.synthetic.mesh`), with the mip level chosen from the
pixel's footprint on the surface so that distant surfaces do not alias. On top,
materials made of cells (bricks, tiles, slabs, planks, panels) give each cell
its own colour from a hash of its integer index: that pattern never repeats, so
no two places of the site look alike to a feature matcher. Plaster walls get
windows the same way. The ground atlas covers the whole site without repeating.

No lighting depends on the viewpoint (see `shade`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from rdc.synthetic.mesh import Material
from rdc.synthetic.seeding import rng_for

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Floats = NDArray[np.floating[Any]]

#: Direction towards the sun (scene frame, unit), for fixed Lambert shading.
SUN_DIRECTION = np.array([0.45, -0.55, 0.70]) / np.linalg.norm([0.45, -0.55, 0.70])
AMBIENT = 0.5
DIFFUSE = 0.6


@dataclass(frozen=True)
class CellPattern:
    """Rectangular cells (metres) with their own colour; rows staggered by half a cell or not."""

    width_m: float
    height_m: float
    stagger: bool
    joint_m: float
    palette: F32  # (k, 3) colours, 0..1
    variation: float  # relative brightness variation between cells


@dataclass
class MaterialTexture:
    """One material: its atlas mip pyramid and its cell pattern."""

    texel_m: float
    levels: list[NDArray[np.uint8]]  # (S / 2**L, S / 2**L, 3)
    cells: CellPattern | None = None
    windows: bool = False

    @property
    def period_m(self) -> float:
        """The atlas repeats every `period_m` along u and v."""
        return self.texel_m * self.levels[0].shape[0]


def _upsample2_periodic(grid: F32, axis: int) -> F32:
    """Cubic upsampling by 2 along `axis` of a periodic grid."""
    pad = 2
    if axis == 0:
        padded = np.pad(grid, ((pad, pad), (0, 0)), mode="wrap")
        big = cv2.resize(
            padded, (grid.shape[1], 2 * padded.shape[0]), interpolation=cv2.INTER_CUBIC
        )
        return np.asarray(big[2 * pad : 2 * pad + 2 * grid.shape[0]], dtype=np.float32)
    padded = np.pad(grid, ((0, 0), (pad, pad)), mode="wrap")
    big = cv2.resize(padded, (2 * padded.shape[1], grid.shape[0]), interpolation=cv2.INTER_CUBIC)
    return np.asarray(big[:, 2 * pad : 2 * pad + 2 * grid.shape[1]], dtype=np.float32)


def fractal_noise(
    rng: np.random.Generator,
    size: int,
    base_cells: int,
    octaves: int,
    persistence: float = 0.55,
    stretch: int = 1,
) -> F32:
    """Periodic multi-octave value noise (size, size), about mean 0.5 and std 0.17, clipped 0..1.

    Built coarse to fine: upsample by 2, add the next octave's random values,
    repeat. `stretch` > 1 makes features `stretch` times longer along the rows
    (wood grain). `size`, `base_cells` and `stretch` are powers of two.
    """
    grid = rng.random((base_cells, max(base_cells // stretch, 1)), dtype=np.float32)
    amp = 1.0
    octave = 1
    while grid.shape[0] < size or grid.shape[1] < size:
        for axis in (0, 1):
            if grid.shape[axis] < size:
                grid = _upsample2_periodic(grid, axis)
        if octave < octaves and grid.shape[0] <= size // 2:
            amp *= persistence
            grid += np.float32(amp) * rng.random(grid.shape, dtype=np.float32)
            octave += 1
    grid -= grid.mean()
    grid *= np.float32(0.17 / max(float(grid.std()), 1e-6))
    return np.clip(grid + 0.5, 0.0, 1.0)


def _smooth_band(x: F32, lo: float, hi: float) -> F32:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _lerp(a: NDArray[np.floating], b: NDArray[np.floating], t: F32) -> F32:
    """`a + (b - a) * t` with t (S, S) weighting colours (3,) or images (S, S, 3), float32."""
    a32 = np.asarray(a, dtype=np.float32)
    out = np.subtract(np.asarray(b, dtype=np.float32), a32, dtype=np.float32)
    if out.ndim < 3:
        out = np.broadcast_to(out, (*t.shape, 3)).copy()
    out *= t[..., None]
    out += a32
    return out


def _rgb(*values: float) -> F32:
    return np.array(values, dtype=np.float32)


def _joint_mask(size: int, cell_w: int, cell_h: int, stagger: bool, joint: float) -> F32:
    """1 on the joints (the first `joint` texels of each cell row and column), else 0."""
    rows = np.arange(size)[:, None]
    cols = np.arange(size)[None, :]
    shift = ((rows // cell_h) % 2) * (cell_w // 2) if stagger else 0
    in_row = (rows % cell_h) < joint
    in_col = ((cols + shift) % cell_w) < joint
    return (in_row | in_col).astype(np.float32)


def _make_grass(rng: np.random.Generator, size: int) -> F32:
    base = fractal_noise(rng, size, 8, 9, 0.6)
    patches = fractal_noise(rng, size, 4, 5, 0.5)
    fine = fractal_noise(rng, size, 64, 4, 0.7)
    specks = fractal_noise(rng, size, size // 8, 2, 0.5)
    grass = _lerp(_rgb(0.16, 0.30, 0.09), _rgb(0.50, 0.58, 0.22), base)
    grass *= (0.75 + 0.5 * fine)[..., None]
    dirt = _lerp(_rgb(0.36, 0.27, 0.17), _rgb(0.62, 0.52, 0.38), fine)
    out = _lerp(grass, dirt, _smooth_band(patches, 0.66, 0.69))
    flowers = (specks > 0.83).astype(np.float32)
    out = _lerp(out, _rgb(0.92, 0.88, 0.55), flowers * 0.9)
    dark = (specks < 0.2).astype(np.float32) * _smooth_band(base, 0.4, 0.6)
    return _lerp(out, _rgb(0.08, 0.12, 0.05), dark * 0.7)


def _make_cells(
    rng: np.random.Generator,
    size: int,
    cell: tuple[int, int],
    stagger: bool,
    joint_texels: float,
    joint_colour: F32,
    grime_strength: float,
) -> F32:
    """White-ish cells (their colour comes from the hash) with coloured joints and grime."""
    noise = fractal_noise(rng, size, 16, 8, 0.6)
    grime = fractal_noise(rng, size, 4, 6, 0.55)
    speck = fractal_noise(rng, size, size // 4, 2, 0.5)
    lum = (0.8 + 0.35 * (noise - 0.5) + 0.25 * (speck - 0.5)).astype(np.float32)
    out = np.repeat(lum[..., None], 3, axis=2)
    out *= (1.0 - grime_strength * _smooth_band(grime, 0.55, 0.8))[..., None]
    joints = _joint_mask(size, cell[0], cell[1], stagger, joint_texels)
    return _lerp(out, joint_colour * (0.8 + 0.4 * noise)[..., None], joints)


def _make_roof(rng: np.random.Generator, size: int) -> F32:
    noise = fractal_noise(rng, size, 16, 8, 0.6)
    moss = fractal_noise(rng, size, 8, 6, 0.55)
    rows = np.arange(size)[:, None].astype(np.float32)
    within = (rows % 16) / 16.0  # 0 at the lower edge of a tile row, 1 at the top
    shading = 0.6 + 0.4 * np.sqrt(within)
    lum = (shading * (0.85 + 0.3 * (noise - 0.5))).astype(np.float32)
    out = np.repeat(lum[..., None], 3, axis=2)
    out = _lerp(out, _rgb(0.35, 0.42, 0.2), _smooth_band(moss, 0.62, 0.7) * 0.8)
    joints = _joint_mask(size, 32, 16, True, 1.2)
    return _lerp(out, _rgb(0.15, 0.12, 0.1), joints)


def _make_wood(rng: np.random.Generator, size: int) -> F32:
    grain = fractal_noise(rng, size, 32, 6, 0.6, stretch=16)
    knots = fractal_noise(rng, size, size // 16, 2, 0.5)
    lum = 0.7 + 0.5 * (grain - 0.5)
    out = _lerp(_rgb(0.45, 0.3, 0.16), _rgb(0.78, 0.6, 0.38), lum.astype(np.float32))
    out = _lerp(out, _rgb(0.25, 0.15, 0.07), (knots > 0.85).astype(np.float32))
    joints = _joint_mask(size, 256, 32, True, 1.5)
    return _lerp(out, _rgb(0.12, 0.08, 0.05), joints)


def _make_plaster(rng: np.random.Generator, size: int) -> F32:
    noise = fractal_noise(rng, size, 8, 9, 0.6)
    stains = fractal_noise(rng, size, 4, 6, 0.6)
    lum = 0.85 + 0.18 * (noise - 0.5)
    out = np.repeat(lum[..., None], 3, axis=2).astype(np.float32)
    out = _lerp(out, _rgb(0.55, 0.5, 0.42), _smooth_band(stains, 0.6, 0.66) * 0.6)
    cracks = np.abs(fractal_noise(rng, size, 8, 7, 0.6) - 0.5) < 0.004
    return _lerp(out, _rgb(0.3, 0.28, 0.25), cracks.astype(np.float32))


def _make_concrete(rng: np.random.Generator, size: int) -> F32:
    noise = fractal_noise(rng, size, 16, 9, 0.62)
    stains = fractal_noise(rng, size, 4, 6, 0.6)
    lum = 0.62 + 0.22 * (noise - 0.5)
    out = np.repeat(lum[..., None], 3, axis=2).astype(np.float32) * _rgb(1.0, 0.98, 0.94)
    out *= (1.0 - 0.3 * _smooth_band(stains, 0.58, 0.7))[..., None]
    rows = np.arange(size)[:, None]
    cols = np.arange(size)[None, :]
    holes = (np.hypot((rows % 32) - 16, (cols % 32) - 16) < 1.6).astype(np.float32)
    out = _lerp(out, _rgb(0.2, 0.2, 0.2), holes)
    joints = _joint_mask(size, 128, 128, False, 1.0)
    return _lerp(out, _rgb(0.3, 0.3, 0.3), joints)


def _make_metal(rng: np.random.Generator, size: int) -> F32:
    noise = fractal_noise(rng, size, 16, 8, 0.55)
    rust = fractal_noise(rng, size, 8, 7, 0.6)
    scratches = fractal_noise(rng, size, 64, 3, 0.6, stretch=32)
    lum = 0.8 + 0.2 * (noise - 0.5) + 0.15 * (scratches - 0.5)
    out = np.repeat(lum[..., None], 3, axis=2).astype(np.float32)
    out = _lerp(out, _rgb(0.45, 0.22, 0.08), _smooth_band(rust, 0.64, 0.7))
    bands = np.broadcast_to(((np.arange(size) % 128) < 6)[:, None], (size, size))
    return _lerp(out, _rgb(0.12, 0.12, 0.12), bands.astype(np.float32) * 0.8)


def _make_rock(rng: np.random.Generator, size: int) -> F32:
    noise = fractal_noise(rng, size, 8, 9, 0.65)
    veins = np.abs(fractal_noise(rng, size, 8, 6, 0.6) - 0.5) < 0.012
    lichen = fractal_noise(rng, size, 16, 5, 0.55)
    out = _lerp(_rgb(0.32, 0.3, 0.27), _rgb(0.7, 0.67, 0.6), noise)
    out = _lerp(out, _rgb(0.15, 0.14, 0.13), veins.astype(np.float32))
    return _lerp(out, _rgb(0.62, 0.62, 0.25), _smooth_band(lichen, 0.7, 0.74) * 0.9)


def _mip_pyramid(atlas: F32) -> list[NDArray[np.uint8]]:
    """Box-filtered halvings of a periodic atlas, down to 4 x 4 texels."""
    level = np.clip(atlas * 255.0 + 0.5, 0, 255).astype(np.uint8)
    levels = [level]
    while levels[-1].shape[0] > 4:
        s = levels[-1].shape[0] // 2
        halved = cv2.resize(levels[-1], (s, s), interpolation=cv2.INTER_AREA)
        levels.append(halved.astype(np.uint8, copy=False))  # OpenCV's stubs type it loosely
    return levels


def _bilinear(image: NDArray[np.uint8], x: Floats, y: Floats) -> F32:
    """Bilinear lookup with wrap-around at texel coordinates (x right, y down; 0 = first centre)."""
    n = x.shape[0]
    size_y, size_x = image.shape[:2]
    cols = 1024
    rows = max(-(-n // cols), 1)
    mx = np.zeros(rows * cols, dtype=np.float32)
    my = np.zeros(rows * cols, dtype=np.float32)
    mx[:n] = np.mod(x, size_x)
    my[:n] = np.mod(y, size_y)
    out = cv2.remap(
        image,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return out.reshape(rows * cols, -1)[:n].astype(np.float32) * np.float32(1.0 / 255.0)


def _hash01(i: NDArray[np.int64], j: NDArray[np.int64], salt: int) -> F32:
    """A uniform number in [0, 1) for each integer pair (i, j): the same everywhere, unbounded."""
    h = i.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    h ^= j.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F) + np.uint64(salt)
    h ^= h >> np.uint64(31)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(29)
    return ((h >> np.uint64(40)).astype(np.float32)) * np.float32(1.0 / (1 << 24))


class TextureBank:
    """The atlases of every material; `albedo` colours surface points."""

    def __init__(self, texture_size: int, ground_extent_m: float, seed: int):
        s = int(texture_size)
        if s < 512 or s & (s - 1):
            raise ValueError(f"{texture_size=} but expected a power of two >= 512")
        ground_size = 2 * s
        palette = {
            "brick": [
                (0.62, 0.25, 0.17),
                (0.7, 0.35, 0.22),
                (0.5, 0.2, 0.15),
                (0.75, 0.5, 0.3),
                (0.45, 0.28, 0.22),
                (0.8, 0.62, 0.45),
            ],
            "paving": [
                (0.62, 0.6, 0.57),
                (0.5, 0.48, 0.46),
                (0.72, 0.66, 0.56),
                (0.4, 0.4, 0.42),
                (0.66, 0.55, 0.48),
            ],
            "roof": [(0.85, 0.85, 0.85), (0.7, 0.7, 0.72), (0.95, 0.9, 0.85)],
            "wood": [(1.0, 1.0, 1.0), (0.85, 0.8, 0.75), (1.1, 1.0, 0.9), (0.7, 0.65, 0.6)],
            "neutral": [(1.0, 1.0, 1.0)],
        }
        pal = {k: np.array(v, dtype=np.float32) for k, v in palette.items()}
        joint_grey = _rgb(0.72, 0.7, 0.66)
        recipes: dict[Material, tuple[Callable[[np.random.Generator], F32], float]] = {
            Material.GRASS: (lambda r: _make_grass(r, ground_size), ground_extent_m / ground_size),
            Material.PAVING: (
                lambda r: _make_cells(r, s, (32, 32), False, 1.5, _rgb(0.3, 0.3, 0.28), 0.35),
                0.01,
            ),
            Material.BRICK: (
                lambda r: _make_cells(r, s, (32, 8), True, 1.4, joint_grey, 0.45),
                0.0075,
            ),
            Material.PLASTER: (lambda r: _make_plaster(r, s), 0.01),
            Material.ROOF: (lambda r: _make_roof(r, s), 0.01),
            Material.METAL: (lambda r: _make_metal(r, s), 0.005),
            Material.WOOD: (lambda r: _make_wood(r, s), 0.005),
            Material.ROCK: (lambda r: _make_rock(r, s), 0.01),
            Material.CONCRETE: (lambda r: _make_concrete(r, s), 0.01),
        }
        cells = {
            Material.PAVING: CellPattern(0.32, 0.32, False, 0.015, pal["paving"], 0.25),
            Material.BRICK: CellPattern(0.24, 0.06, True, 0.0105, pal["brick"], 0.3),
            Material.PLASTER: CellPattern(2.56, 2.56, False, 0.0, pal["neutral"], 0.06),
            Material.ROOF: CellPattern(0.32, 0.16, True, 0.012, pal["roof"], 0.3),
            Material.METAL: CellPattern(1.28, 0.64, False, 0.0, pal["neutral"], 0.25),
            Material.WOOD: CellPattern(1.28, 0.16, True, 0.0075, pal["wood"], 0.35),
            Material.CONCRETE: CellPattern(1.28, 1.28, False, 0.01, pal["neutral"], 0.12),
        }

        def build(material: Material) -> list[NDArray[np.uint8]]:
            recipe, _ = recipes[material]
            return _mip_pyramid(recipe(rng_for(seed, "texture", material.name)))

        # numpy and OpenCV release the GIL: the atlases are built in parallel threads,
        # each from its own random stream (deterministic whatever the order).
        with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as executor:
            pyramids = dict(zip(recipes, executor.map(build, recipes), strict=True))
        self.materials: dict[Material, MaterialTexture] = {
            m: MaterialTexture(recipes[m][1], pyramids[m], cells.get(m), m is Material.PLASTER)
            for m in recipes
        }

    def albedo(
        self,
        material: NDArray[np.uint8],
        u_m: Floats,
        v_m: Floats,
        footprint_m: Floats,
    ) -> F32:
        """Colour (n, 3), 0..1, of surface points with texture coordinates (u, v) in metres.

        `footprint_m` is the size of the pixel (or lidar beam) on the surface; it
        selects the mip level and fades out the cell colours it cannot resolve.
        """
        out = np.empty((material.shape[0], 3), dtype=np.float32)
        for m in np.flatnonzero(np.bincount(material)):
            sel = np.flatnonzero(material == m)
            out[sel] = self._albedo_one(
                self.materials[Material(int(m))], u_m[sel], v_m[sel], footprint_m[sel]
            )
        return out

    def _albedo_one(self, tex: MaterialTexture, u: Floats, v: Floats, footprint: Floats) -> F32:
        lod = np.log2(np.maximum(footprint, 1e-6) / tex.texel_m) - 0.3
        top = len(tex.levels) - 1
        lod = np.clip(lod, 0.0, top)
        level = np.floor(lod).astype(np.int64)
        frac = (lod - level).astype(np.float32)
        colour = np.empty((u.shape[0], 3), dtype=np.float32)
        x = u / tex.texel_m - 0.5
        y = v / tex.texel_m - 0.5
        for lv in np.flatnonzero(np.bincount(level)):
            sel = np.flatnonzero(level == lv)
            lo = int(lv)
            hi = min(lo + 1, top)
            a = _bilinear(
                tex.levels[lo],
                x[sel] / 2**lo - 0.5 * (1 - 0.5**lo),
                y[sel] / 2**lo - 0.5 * (1 - 0.5**lo),
            )
            b = _bilinear(
                tex.levels[hi],
                x[sel] / 2**hi - 0.5 * (1 - 0.5**hi),
                y[sel] / 2**hi - 0.5 * (1 - 0.5**hi),
            )
            f = frac[sel, None]
            colour[sel] = a + (b - a) * f
        if tex.cells is not None:
            colour *= self._cell_colour(tex.cells, u, v, footprint, tex.windows)
        return colour

    @staticmethod
    def _cell_colour(
        cells: CellPattern, u: Floats, v: Floats, footprint: Floats, windows: bool
    ) -> F32:
        row = np.floor(v / cells.height_m).astype(np.int64)
        shift = (row % 2) * (cells.width_m / 2) if cells.stagger else 0.0
        col_f = (u + shift) / cells.width_m
        col = np.floor(col_f).astype(np.int64)
        h1 = _hash01(col, row, 1)
        h2 = _hash01(col, row, 2)
        k = cells.palette.shape[0]
        colour = cells.palette[np.minimum((h1 * k).astype(np.int64), k - 1)]
        colour = colour * (1.0 + cells.variation * (h2 - 0.5))[:, None]
        mean = cells.palette.mean(axis=0)
        if cells.joint_m > 0:  # the joints keep the atlas's own colour
            on_joint = ((col_f - col) * cells.width_m < cells.joint_m) | (
                (v - row * cells.height_m) < cells.joint_m
            )
            colour = np.where(on_joint[:, None], np.float32(1.0), colour)
        if windows:
            fu = (col_f - col).astype(np.float32)
            fv = (v / cells.height_m - row).astype(np.float32)
            present = h2 < 0.75
            in_frame = (np.abs(fu - 0.5) < 0.2) & (np.abs(fv - 0.55) < 0.27) & present
            in_glass = (np.abs(fu - 0.5) < 0.175) & (np.abs(fv - 0.55) < 0.245) & present
            in_glass &= np.abs(fu - 0.5) > 0.012  # mullion
            h3 = _hash01(col, row, 3)
            glass = np.stack([0.18 + 0.1 * h3, 0.24 + 0.1 * h3, 0.3 + 0.12 * h1], axis=1)
            colour = np.where(in_frame[:, None], np.float32(1.15), colour)
            colour = np.where(in_glass[:, None], glass / 0.85, colour)
            mean = mean * 0.9
        # Cells smaller than the footprint fade to their mean colour (no aliasing).
        cell_m = min(cells.height_m, cells.width_m)
        fade = np.clip(footprint / cell_m * 1.5 - 0.5, 0.0, 1.0).astype(np.float32)[:, None]
        return (colour + (mean - colour) * fade).astype(np.float32)


def facing_normals(normals: F32, view_dirs: F32) -> F32:
    """The normals flipped towards the viewer (against the ray directions `view_dirs`).

    The side of a surface that is seen decides the normal, so each side of a
    surface is shaded the same from every viewpoint.
    """
    away = np.einsum("ij,ij->i", normals, view_dirs) > 0
    return np.where(away[:, None], -normals, normals)


def sun_lambert(normals: F32) -> F32:
    """cos of the sun's incidence on surfaces of (facing) `normals`, clipped at 0."""
    s = SUN_DIRECTION.astype(np.float32)
    cos = normals[:, 0] * s[0] + normals[:, 1] * s[1] + normals[:, 2] * s[2]
    return np.clip(cos, 0.0, 1.0)


def shade(albedo: F32, lambert: F32) -> F32:
    """Fixed ambient plus direct sun light (`lambert`: 0 in shadow), no view dependence."""
    return albedo * (AMBIENT + DIFFUSE * lambert)[:, None]


def sky(view_dirs: F32) -> F32:
    """Smooth sky colour (n, 3) from the elevation of the ray directions: no features."""
    d = view_dirs / np.linalg.norm(view_dirs, axis=1, keepdims=True)
    t = np.clip(d[:, 2], 0.0, 1.0)[:, None] ** 0.6
    horizon = np.array([0.82, 0.87, 0.93], dtype=np.float32)
    zenith = np.array([0.32, 0.5, 0.82], dtype=np.float32)
    return (horizon + (zenith - horizon) * t).astype(np.float32)
