"""The synthetic site: terrain, buildings, an arch and a carport, poles, a fence, clutter.

Everything is built in the *scene frame*: x east, y north, z up, metres, with the
site centred on the origin and the ground near z = 0. The system coordinates
(EPSG:2154) are the scene frame plus `SCENE_ORIGIN_SYSTEM`; the world frame of
the truth is the system minus the lidar centroid, so it differs from the scene
frame by a small translation only (`rdc.synthetic.generate`).

Surfaces that an airborne scanner never sees: the underside of the arch's lintel
and of the carport roof, the ground and the car under them, and the top of the
walls under the roofs' eaves.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rdc.synthetic.mesh import LasClass, Material, Mesh, MeshBuilder, icosphere, rectangle
from rdc.synthetic.presets import Preset
from rdc.synthetic.seeding import rng_for

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: System (EPSG:2154) coordinates of the scene frame's origin, metres.
SCENE_ORIGIN_SYSTEM: tuple[float, float, float] = (650_120.0, 6_860_340.0, 30.0)
#: How far the terrain mesh reaches (so that every ray below the horizon hits it), metres.
TERRAIN_EXTENT_M = 3000.0


@dataclass(frozen=True)
class Terrain:
    """Height field `z = height(x, y)` of the ground, scene frame, metres."""

    waves: F64  # (k, 4): kx, ky (rad/m), amplitude (m), phase (rad)
    mounds: F64  # (m, 4): x, y, sigma (m), height (m)
    tilt: F64  # (2,) slope dz/dx, dz/dy
    fade_radius_m: float
    far_hills: F64  # (h, 3): azimuth frequency, phase, amplitude (m)

    def height(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> F64:
        """Ground height at (x, y), metres; flattens out far from the site, hills at the horizon."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        local = self.tilt[0] * x + self.tilt[1] * y
        for kx, ky, amp, phase in self.waves:
            local = local + amp * np.sin(kx * x + ky * y + phase)
        for mx, my, sigma, h in self.mounds:
            local = local + h * np.exp(-((x - mx) ** 2 + (y - my) ** 2) / (2 * sigma**2))
        r = np.hypot(x, y)
        fade = _smooth_step(3.0 * self.fade_radius_m, self.fade_radius_m, r)
        azimuth = np.arctan2(y, x)
        hills = np.zeros_like(r)
        for freq, phase, amp in self.far_hills:
            hills = hills + amp * (0.5 + 0.5 * np.sin(freq * azimuth + phase))
        far = _smooth_step(600.0, 1800.0, r)
        return local * fade + hills * far


def _smooth_step(edge0: float, edge1: float, x: F64) -> F64:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@dataclass(frozen=True)
class Building:
    """A building's footprint and heights, scene frame."""

    centre: tuple[float, float]
    size: tuple[float, float]
    yaw_rad: float
    ground_z: float
    wall_height_m: float
    roof_top_z: float

    @property
    def radius(self) -> float:
        """Half of the footprint's diagonal, metres."""
        return float(np.hypot(*self.size) / 2)


@dataclass
class SceneLayout:
    """Where things stand: used to plan flights that look at them and avoid them."""

    site_m: float
    plaza_size: tuple[float, float]
    buildings: list[Building] = field(default_factory=list)
    points_of_interest: list[tuple[float, float, float]] = field(default_factory=list)
    obstacles: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(x, y, radius, top_z) of every object, for clearance checks."""


@dataclass
class Scene:
    """The mesh, its ground and its layout."""

    mesh: Mesh
    terrain: Terrain
    layout: SceneLayout

    def shadow_region(
        self, margin_m: float = 5.0
    ) -> tuple[float, float, float, float, float, float]:
        """(xmin, xmax, ymin, ymax, zmin, zmax) of the site and all it holds, plus a margin."""
        half = self.layout.site_m / 2 + margin_m
        v = self.mesh.triangles.reshape(-1, 3)
        inside = (np.abs(v[:, 0]) <= half) & (np.abs(v[:, 1]) <= half)
        z = v[inside, 2]
        return (-half, half, -half, half, float(z.min()) - 1.0, float(z.max()) + 1.0)


def make_terrain(preset: Preset, seed: int) -> Terrain:
    """A random but smooth ground with a few metres of relief over the site."""
    rng = rng_for(seed, "terrain")
    k = 6
    wavelengths = rng.uniform(25.0, 110.0, size=k)
    directions = rng.uniform(0.0, 2 * np.pi, size=k)
    amplitudes = rng.uniform(0.2, 1.0, size=k) * (wavelengths / 110.0)
    waves = np.column_stack(
        [
            2 * np.pi / wavelengths * np.cos(directions),
            2 * np.pi / wavelengths * np.sin(directions),
            amplitudes,
            rng.uniform(0.0, 2 * np.pi, size=k),
        ]
    )
    half = preset.site_m / 2
    mounds = np.column_stack(
        [
            rng.uniform(-half, half, size=2),
            rng.uniform(-half, half, size=2),
            rng.uniform(8.0, 18.0, size=2),
            rng.uniform(1.0, 2.5, size=2),
        ]
    )
    tilt = rng.uniform(-0.02, 0.02, size=2)
    far_hills = np.column_stack(
        [rng.integers(2, 7, size=3), rng.uniform(0, 2 * np.pi, size=3), rng.uniform(10, 40, size=3)]
    ).astype(np.float64)
    return Terrain(waves, mounds, tilt, preset.site_m, far_hills)


def _axis_coordinates(inner_half: float, spacing: float) -> F64:
    """1-D grid: uniform over the site, then geometric out to `TERRAIN_EXTENT_M`."""
    n = int(np.ceil(inner_half / spacing))
    inner = np.linspace(-n * spacing, n * spacing, 2 * n + 1)
    outer = []
    x, step = n * spacing, 2 * spacing
    while x < TERRAIN_EXTENT_M:
        step *= 1.4
        x = min(x + step, TERRAIN_EXTENT_M)
        outer.append(x)
    out = np.array(outer)
    return np.concatenate([-out[::-1], inner, out])


class _Placer:
    """Rejection sampling of non-overlapping discs inside the site."""

    def __init__(self, rng: np.random.Generator, half: float):
        self.rng = rng
        self.half = half
        self.discs: list[tuple[float, float, float]] = []

    def free(self, x: float, y: float, r: float, margin: float) -> bool:
        if abs(x) + r > self.half or abs(y) + r > self.half:
            return False
        return all(np.hypot(x - a, y - b) > r + c + margin for a, b, c in self.discs)

    def reserve(self, x: float, y: float, r: float) -> None:
        self.discs.append((x, y, r))

    def place(
        self, r: float, margin: float, region: tuple[float, float, float, float] | None = None
    ) -> tuple[float, float] | None:
        lo_x, hi_x, lo_y, hi_y = region or (-self.half, self.half, -self.half, self.half)
        for _ in range(400):
            x = float(self.rng.uniform(lo_x, hi_x))
            y = float(self.rng.uniform(lo_y, hi_y))
            if self.free(x, y, r, margin):
                self.reserve(x, y, r)
                return x, y
        return None


_ROOF_TINTS = [(1.0, 0.55, 0.4), (0.55, 0.55, 0.6), (0.45, 0.6, 0.5), (0.8, 0.45, 0.35)]
_PLASTER_TINTS = [(1.0, 0.95, 0.85), (0.95, 0.85, 0.7), (0.85, 0.9, 0.95), (1.0, 0.85, 0.8)]
_CAR_TINTS = [
    (0.8, 0.1, 0.1),
    (0.1, 0.25, 0.7),
    (0.9, 0.9, 0.9),
    (0.15, 0.15, 0.15),
    (0.9, 0.7, 0.1),
]


def build_scene(preset: Preset, seed: int) -> Scene:
    """The whole site for `preset` and `seed`, deterministic."""
    rng = rng_for(seed, "layout")
    terrain = make_terrain(preset, seed)
    builder = MeshBuilder(rng_for(seed, "texture offsets"))
    half = preset.site_m / 2
    plaza = (0.28 * preset.site_m, 0.2 * preset.site_m)
    road_y = -0.33 * preset.site_m
    layout = SceneLayout(site_m=preset.site_m, plaza_size=plaza)
    placer = _Placer(rng, half - 2.0)
    placer.reserve(0.0, 0.0, float(np.hypot(*plaza) / 2) - 2.0)

    def ground(x: float, y: float, r: float = 0.0) -> tuple[float, float]:
        """(min, max) terrain height in a disc of radius r around (x, y)."""
        a = np.linspace(0, 2 * np.pi, 9)[:-1]
        xs = np.concatenate([[x], x + r * np.cos(a)])
        ys = np.concatenate([[y], y + r * np.sin(a)])
        h = terrain.height(xs, ys)
        return float(h.min()), float(h.max())

    _add_terrain(builder, terrain, preset, plaza, road_y)

    # Gate arch on the east side of the plaza: pillars and a lintel (its underside is hidden).
    gate_x, gate_y = plaza[0] / 2 + 1.5, 0.0
    placer.reserve(gate_x, gate_y, 4.0)
    g0, _ = ground(gate_x, gate_y, 4.0)
    for side in (-1, 1):
        builder.box(
            (gate_x, gate_y + side * 3.0),
            g0 - 0.5,
            g0 + 4.6,
            (0.9, 0.9),
            0.0,
            Material.CONCRETE,
            Material.CONCRETE,
            LasClass.BUILDING,
        )
    builder.box(
        (gate_x, gate_y),
        g0 + 4.6,
        g0 + 5.5,
        (1.2, 7.4),
        0.0,
        Material.CONCRETE,
        Material.CONCRETE,
        LasClass.BUILDING,
        bottom_cap=True,
    )
    layout.obstacles.append((gate_x, gate_y, 4.0, g0 + 5.5))
    layout.points_of_interest.append((gate_x, gate_y, g0 + 2.0))

    # Buildings around the plaza.
    for i in range(preset.n_buildings):
        sx = float(rng.uniform(9.0, 17.0))
        sy = float(rng.uniform(7.0, 11.0))
        r = float(np.hypot(sx, sy) / 2)
        spot = placer.place(r, 4.0, (-half + r, half - r, road_y + 4.0 + r, half - r))
        if spot is None:
            logger.debug("no room for building %d", i)
            continue
        yaw = float(rng.uniform(-0.4, 0.4) + rng.integers(0, 2) * np.pi / 2)
        building = _add_building(builder, rng, spot, (sx, sy), yaw, ground(*spot, r))
        layout.buildings.append(building)
        layout.obstacles.append((spot[0], spot[1], r + 1.0, building.roof_top_z))
        layout.points_of_interest.append((spot[0], spot[1], building.ground_z + 3.0))

    # Carport: a thin roof on four slender posts, with a car under it.
    spot = placer.place(4.5, 2.0)
    if spot is not None:
        yaw = float(rng.uniform(0, np.pi))
        g0, g1 = ground(*spot, 4.5)
        roof_z = g1 + 3.2
        corners = rectangle(spot, (6.4, 4.6), yaw, 0.0)
        for cx, cy, _ in corners * [0.92, 0.92, 1] + [spot[0] * 0.08, spot[1] * 0.08, 0]:
            builder.box(
                (cx, cy),
                g0 - 0.3,
                roof_z,
                (0.12, 0.12),
                yaw,
                Material.METAL,
                Material.METAL,
                LasClass.UNCLASSIFIED,
            )
        builder.box(
            spot,
            roof_z,
            roof_z + 0.18,
            (7.0, 5.0),
            yaw,
            Material.METAL,
            Material.ROOF,
            LasClass.BUILDING,
            bottom_cap=True,
            tint=(0.7, 0.75, 0.8),
        )
        _add_car(builder, rng, spot, yaw, ground(*spot, 2.5)[0])
        layout.obstacles.append((spot[0], spot[1], 4.5, roof_z + 0.2))
        layout.points_of_interest.append((spot[0], spot[1], g0 + 1.0))

    # Lamp poles around the plaza and along the road: thinner than a pixel from afar.
    for i in range(preset.n_poles):
        if i < 4:
            sx, sy = (1 if i % 2 else -1), (1 if i // 2 else -1)
            x, y = sx * (plaza[0] / 2 - 1.0), sy * (plaza[1] / 2 - 1.0)
        else:
            x = float(-half + 6 + (i - 4) * (preset.site_m - 12) / max(preset.n_poles - 4, 1))
            y = road_y + 3.5
        placer.reserve(x, y, 0.6)
        _add_pole(builder, x, y, ground(x, y, 0.2)[0], float(rng.uniform(5.5, 7.5)))
        layout.obstacles.append((x, y, 1.5, ground(x, y)[1] + 7.5))

    # A fence: posts and two rails following the ground.
    _add_fence(builder, terrain, placer, rng, preset)

    # Clutter: crates, rocks, cars.
    for _ in range(preset.n_crates):
        size = float(rng.uniform(0.5, 1.6))
        spot = placer.place(size * 0.75, 0.5)
        if spot is None:
            continue
        g0, g1 = ground(*spot, size * 0.7)
        yaw = float(rng.uniform(0, np.pi))
        height = size * float(rng.uniform(0.6, 1.2))
        builder.box(
            spot,
            g0 - 0.1,
            g1 + height,
            (size, size * float(rng.uniform(0.7, 1.3))),
            yaw,
            Material.WOOD,
            Material.WOOD,
            LasClass.UNCLASSIFIED,
            tint=tuple(rng.uniform(0.75, 1.1, size=3)),
        )
        if rng.random() < 0.35:
            builder.box(
                spot,
                g1 + height,
                g1 + height + size * 0.5,
                (size * 0.6, size * 0.6),
                yaw + 0.3,
                Material.WOOD,
                Material.WOOD,
                LasClass.UNCLASSIFIED,
            )
    for _ in range(preset.n_rocks):
        radius = float(rng.uniform(0.4, 1.3))
        spot = placer.place(radius * 1.3, 0.5)
        if spot is not None:
            _add_rock(builder, rng, spot, ground(*spot, radius)[0], radius)
    for _ in range(preset.n_cars):
        region = (-half + 4, half - 4, road_y - 2.0, road_y + 2.0)
        spot = placer.place(2.4, 1.0, region if rng.random() < 0.6 else None)
        if spot is not None:
            yaw = float(rng.uniform(-0.2, 0.2)) if abs(spot[1] - road_y) < 3 else rng.uniform(0, 3)
            _add_car(builder, rng, spot, float(yaw), ground(*spot, 2.2)[0])
    layout.points_of_interest.append((0.0, 0.0, ground(0.0, 0.0)[0]))
    mesh = builder.build()
    logger.info("scene: %d triangles, %d buildings", len(mesh), len(layout.buildings))
    return Scene(mesh=mesh, terrain=terrain, layout=layout)


def _add_terrain(
    builder: MeshBuilder,
    terrain: Terrain,
    preset: Preset,
    plaza: tuple[float, float],
    road_y: float,
) -> None:
    coords = _axis_coordinates(preset.site_m / 2 + 20.0, preset.terrain_spacing_m)
    gx, gy = np.meshgrid(coords, coords, indexing="xy")
    gz = terrain.height(gx, gy)
    grid = np.stack([gx, gy, gz], axis=-1)
    a, b = grid[:-1, :-1], grid[:-1, 1:]
    c, d = grid[1:, 1:], grid[1:, :-1]
    tris = np.concatenate(
        [np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)]
    )
    centre = tris.mean(axis=1)
    half = preset.site_m / 2
    paved = (np.abs(centre[:, 0]) < plaza[0] / 2) & (np.abs(centre[:, 1]) < plaza[1] / 2)
    paved |= (np.abs(centre[:, 1] - road_y) < 2.8) & (np.abs(centre[:, 0]) < half + 20)
    paved |= (np.abs(centre[:, 0]) < 1.6) & (centre[:, 1] < 0) & (centre[:, 1] > road_y)
    for material, mask in ((Material.GRASS, ~paved), (Material.PAVING, paved)):
        builder.add(tris[mask], material, LasClass.GROUND, (1, 0, 0), (0, 1, 0), (0.0, 0.0))


def _add_building(
    builder: MeshBuilder,
    rng: np.random.Generator,
    centre: tuple[float, float],
    size: tuple[float, float],
    yaw: float,
    ground_range: tuple[float, float],
) -> Building:
    g0, g1 = ground_range
    base = g0 - 0.8
    wall_top = g1 + float(rng.uniform(3.5, 9.0))
    brick = rng.random() < 0.5
    wall_material = Material.BRICK if brick else Material.PLASTER
    wall_tint = (1.0, 1.0, 1.0) if brick else _PLASTER_TINTS[int(rng.integers(len(_PLASTER_TINTS)))]
    roof_tint = _ROOF_TINTS[int(rng.integers(len(_ROOF_TINTS)))]
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.array([centre[0], centre[1], 0.0])

    def world(points: list[list[float]]) -> NDArray[np.float64]:
        return np.asarray(points, dtype=np.float64) @ rot.T + shift

    hx, hy = size[0] / 2, size[1] / 2
    offset = builder.random_offset()
    footprint = world([[-hx, -hy, base], [hx, -hy, base], [hx, hy, base], [-hx, hy, base]])
    gable = rng.random() < 0.65
    if gable:
        pitch = float(rng.uniform(np.radians(22), np.radians(38)))
        eave = float(rng.uniform(0.5, 0.9))
        ridge = wall_top + hy * np.tan(pitch)
        for i in range(4):
            j = (i + 1) % 4
            top_i, top_j = footprint[i].copy(), footprint[j].copy()
            top_i[2] = top_j[2] = wall_top
            builder.quad(
                [footprint[i], footprint[j], top_j, top_i],
                wall_material,
                LasClass.BUILDING,
                offset,
                wall_tint,
            )
        for sx in (-hx, hx):  # gable triangles
            tri = world([[sx, -hy, wall_top], [sx, hy, wall_top], [sx, 0.0, ridge]])
            builder.add(
                tri[None],
                wall_material,
                LasClass.BUILDING,
                world([[0, 1, 0]])[0] - shift,
                (0, 0, 1),
                offset,
                wall_tint,
            )
        ex, ey = hx + eave, hy + eave
        low = wall_top - eave * np.tan(pitch)
        for sy in (-1, 1):
            slope = world(
                [[-ex, sy * ey, low], [ex, sy * ey, low], [ex, 0.0, ridge], [-ex, 0.0, ridge]]
            )
            builder.quad(slope, Material.ROOF, LasClass.BUILDING, tint=roof_tint)
        top = float(ridge)
        if rng.random() < 0.6:  # chimney through the roof
            px = float(rng.uniform(-hx * 0.6, hx * 0.6))
            cx, cy, _ = world([[px, hy * 0.4, 0.0]])[0]
            builder.box(
                (cx, cy),
                wall_top,
                ridge + 1.0,
                (0.7, 0.7),
                yaw,
                Material.BRICK,
                Material.CONCRETE,
                LasClass.BUILDING,
            )
            top = float(ridge + 1.0)
    else:
        parapet = wall_top + 0.8
        builder.prism(
            footprint, parapet, wall_material, Material.CONCRETE, LasClass.BUILDING, tint=wall_tint
        )
        # The flat roof sits inside the parapet: a lowered inner box top.
        inner = world(
            [
                [-hx + 0.3, -hy + 0.3, wall_top],
                [hx - 0.3, -hy + 0.3, wall_top],
                [hx - 0.3, hy - 0.3, wall_top],
                [-hx + 0.3, hy - 0.3, wall_top],
            ]
        )
        for i in range(4):
            j = (i + 1) % 4
            up_i, up_j = inner[i].copy(), inner[j].copy()
            up_i[2] = up_j[2] = parapet + 0.001
            builder.quad([inner[i], inner[j], up_j, up_i], Material.CONCRETE, LasClass.BUILDING)
        builder.polygon_fan(inner, Material.ROOF, LasClass.BUILDING, tint=(0.5, 0.5, 0.5))
        ux, uy, _ = world([[float(rng.uniform(-hx / 2, hx / 2)), 0.0, 0.0]])[0]
        builder.box(
            (ux, uy),
            wall_top,
            wall_top + 1.4,
            (2.0, 1.4),
            yaw,
            Material.METAL,
            Material.METAL,
            LasClass.BUILDING,
            tint=(0.8, 0.8, 0.85),
        )
        top = float(wall_top + 1.4)
    return Building(
        centre=centre,
        size=size,
        yaw_rad=yaw,
        ground_z=g0,
        wall_height_m=float(wall_top - g0),
        roof_top_z=top,
    )


def _add_pole(builder: MeshBuilder, x: float, y: float, z0: float, height: float) -> None:
    angles = np.linspace(0, 2 * np.pi, 9)[:-1]
    radius = 0.09
    base = np.column_stack(
        [x + radius * np.cos(angles), y + radius * np.sin(angles), np.full(8, z0 - 0.3)]
    )
    top = z0 + height
    builder.prism(
        base, top, Material.METAL, Material.METAL, LasClass.UNCLASSIFIED, tint=(0.55, 0.6, 0.55)
    )
    builder.beam(
        (x, y, top - 0.15),
        (x + 1.3, y, top - 0.15),
        0.08,
        0.08,
        Material.METAL,
        LasClass.UNCLASSIFIED,
    )
    builder.box(
        (x + 1.3, y),
        top - 0.45,
        top - 0.1,
        (0.5, 0.3),
        0.0,
        Material.METAL,
        Material.METAL,
        LasClass.UNCLASSIFIED,
        bottom_cap=True,
        tint=(1.2, 1.2, 1.1),
    )


def _add_fence(
    builder: MeshBuilder,
    terrain: Terrain,
    placer: _Placer,
    rng: np.random.Generator,
    preset: Preset,
) -> None:
    half = preset.site_m / 2
    x = half - 5.0
    y0, y1 = -0.25 * preset.site_m, 0.4 * preset.site_m
    n = int((y1 - y0) / 2.5) + 1
    ys = np.linspace(y0, y1, n)
    xs = x + 0.8 * np.sin(ys / 9.0 + rng.uniform(0, 6))
    zs = terrain.height(xs, ys)
    for xi, yi, zi in zip(xs, ys, zs, strict=True):
        builder.box(
            (xi, yi),
            zi - 0.3,
            zi + 1.6,
            (0.08, 0.08),
            0.0,
            Material.METAL,
            Material.METAL,
            LasClass.UNCLASSIFIED,
            tint=(0.35, 0.45, 0.35),
        )
        placer.reserve(float(xi), float(yi), 0.5)
    for height in (0.5, 1.4):
        for i in range(n - 1):
            builder.beam(
                (xs[i], ys[i], zs[i] + height),
                (xs[i + 1], ys[i + 1], zs[i + 1] + height),
                0.04,
                0.07,
                Material.METAL,
                LasClass.UNCLASSIFIED,
                tint=(0.35, 0.45, 0.35),
            )


def _add_rock(
    builder: MeshBuilder,
    rng: np.random.Generator,
    centre: tuple[float, float],
    z0: float,
    radius: float,
) -> None:
    verts, faces = icosphere(2)
    waves = rng.normal(size=(4, 3))
    bump = np.zeros(len(verts))
    for w in waves:
        bump += 0.12 * np.sin(verts @ w * 2.5 + rng.uniform(0, 6))
    scale = np.array([1.0, float(rng.uniform(0.7, 1.2)), float(rng.uniform(0.5, 0.8))]) * radius
    pts = verts * (1.0 + bump)[:, None] * scale
    pts[:, 2] += scale[2] * 0.5 + z0 - 0.15 * radius
    pts[:, :2] += centre
    builder.add(
        pts[faces], Material.ROCK, LasClass.UNCLASSIFIED, tint=tuple(rng.uniform(0.8, 1.1, size=3))
    )


def _add_car(
    builder: MeshBuilder,
    rng: np.random.Generator,
    centre: tuple[float, float],
    yaw: float,
    z0: float,
) -> None:
    tint = _CAR_TINTS[int(rng.integers(len(_CAR_TINTS)))]
    builder.box(
        centre,
        z0 + 0.3,
        z0 + 1.05,
        (4.2, 1.8),
        yaw,
        Material.METAL,
        Material.METAL,
        LasClass.UNCLASSIFIED,
        bottom_cap=True,
        tint=tint,
    )
    c, s = np.cos(yaw), np.sin(yaw)
    cabin = (centre[0] - 0.3 * c, centre[1] - 0.3 * s)
    builder.box(
        cabin,
        z0 + 1.05,
        z0 + 1.55,
        (2.2, 1.6),
        yaw,
        Material.METAL,
        Material.METAL,
        LasClass.UNCLASSIFIED,
        tint=(0.25, 0.28, 0.32),
    )
    for fx in (-1.35, 1.35):
        for fy in (-0.8, 0.8):
            wx = centre[0] + fx * c - fy * s
            wy = centre[1] + fx * s + fy * c
            builder.box(
                (wx, wy),
                z0 - 0.1,
                z0 + 0.62,
                (0.62, 0.24),
                yaw,
                Material.ROCK,
                Material.ROCK,
                LasClass.UNCLASSIFIED,
                tint=(0.25, 0.25, 0.25),
            )
