"""Scene sizes: `tiny` (CI), `small` (demo and accuracy benchmark), `medium` (performance)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from rdc.errors import RdcError


class FlightStyle(StrEnum):
    """How a video's drone moves (see `rdc.synthetic.trajectories`)."""

    ORBIT = "orbit"  # arc around a point of interest, looking at it
    FLYOVER = "flyover"  # straight pass across the site, looking forward and down
    LOW_PASS = "low_pass"  # low and slow along the central square, looking forward


@dataclass(frozen=True, kw_only=True)
class VideoSpec:
    """One video of a preset."""

    stem: str
    """File stem: `Input/Videos/[no_groundtruth/]<stem>.mp4`; unique in the scene."""
    duration_s: float
    style: FlightStyle
    metadata: bool = True
    """Write `<stem>_metadata.csv` beside it (False: a generic video, intrinsics unknown)."""
    no_groundtruth: bool = False
    """File it under `Videos/no_groundtruth/` (mapping only; no truth depth written)."""
    focal_scale: float = 1.0
    """Focal length relative to the preset's video camera (a different camera or zoom)."""


@dataclass(frozen=True, kw_only=True)
class Preset:
    """Everything that sets the size of a synthetic scene."""

    name: str
    site_m: float
    """Side of the square site (buildings, clutter, lidar tile), metres."""
    terrain_spacing_m: float
    n_buildings: int
    n_poles: int
    n_crates: int
    n_rocks: int
    n_cars: int
    texture_size: int
    """Side of each material's texture atlas, texels (a power of two)."""
    video_size: tuple[int, int]
    """(width, height) of the video frames, pixels."""
    video_hfov_deg: float
    videos: tuple[VideoSpec, ...]
    fps: int = 30
    crf: int = 18
    picture_size: tuple[int, int]
    picture_hfov_deg: float
    grid_shape: tuple[int, int]
    """Photogrammetry grid flight: pictures along x, along y."""
    grid_altitude_m: float
    orbit_pictures: int
    orbit_altitude_m: float
    lidar_points: int
    """Approximate number of points of the first scan."""
    second_scan_points: int = 0
    """Approximate number of points of an overlapping second scan (0: none)."""
    lidar_altitude_m: float = 70.0
    range_noise_m: float = 0.015
    outlier_rate: float = 0.003
    gps_noise_m: float = 1.0
    orientation_noise_deg: float = 1.0
    jpeg_quality: int = 93


_TINY = Preset(
    name="tiny",
    site_m=80.0,
    terrain_spacing_m=1.0,
    n_buildings=4,
    n_poles=5,
    n_crates=10,
    n_rocks=6,
    n_cars=2,
    texture_size=1024,
    video_size=(320, 240),
    video_hfov_deg=70.0,
    videos=(
        VideoSpec(stem="flight_01", duration_s=3.0, style=FlightStyle.ORBIT),
        VideoSpec(stem="flight_02", duration_s=3.0, style=FlightStyle.FLYOVER),
    ),
    picture_size=(640, 480),
    picture_hfov_deg=66.0,
    grid_shape=(4, 4),
    grid_altitude_m=38.0,
    orbit_pictures=9,
    orbit_altitude_m=24.0,
    lidar_points=200_000,
    lidar_altitude_m=60.0,
)

_SMALL = Preset(
    name="small",
    site_m=110.0,
    terrain_spacing_m=0.7,
    n_buildings=6,
    n_poles=8,
    n_crates=18,
    n_rocks=10,
    n_cars=4,
    texture_size=2048,
    video_size=(640, 360),
    video_hfov_deg=70.0,
    videos=(
        VideoSpec(stem="flight_01", duration_s=10.0, style=FlightStyle.ORBIT),
        VideoSpec(stem="flight_02", duration_s=10.0, style=FlightStyle.FLYOVER),
        VideoSpec(stem="flight_03", duration_s=10.0, style=FlightStyle.LOW_PASS),
        VideoSpec(
            stem="generic_01",
            duration_s=5.0,
            style=FlightStyle.LOW_PASS,
            metadata=False,
            focal_scale=1.2,
        ),
        VideoSpec(stem="mapping_01", duration_s=5.0, style=FlightStyle.ORBIT, no_groundtruth=True),
    ),
    picture_size=(1024, 768),
    picture_hfov_deg=66.0,
    grid_shape=(6, 6),
    grid_altitude_m=45.0,
    orbit_pictures=24,
    orbit_altitude_m=28.0,
    lidar_points=1_200_000,
    second_scan_points=800_000,
    lidar_altitude_m=70.0,
)

_MEDIUM = Preset(
    name="medium",
    site_m=140.0,
    terrain_spacing_m=0.5,
    n_buildings=9,
    n_poles=12,
    n_crates=30,
    n_rocks=16,
    n_cars=6,
    texture_size=2048,
    video_size=(1920, 1080),
    video_hfov_deg=70.0,
    videos=(
        VideoSpec(stem="flight_01", duration_s=10.0, style=FlightStyle.ORBIT),
        VideoSpec(stem="flight_02", duration_s=10.0, style=FlightStyle.FLYOVER),
        VideoSpec(stem="flight_03", duration_s=10.0, style=FlightStyle.LOW_PASS),
        VideoSpec(
            stem="generic_01",
            duration_s=5.0,
            style=FlightStyle.LOW_PASS,
            metadata=False,
            focal_scale=1.2,
        ),
        VideoSpec(stem="mapping_01", duration_s=5.0, style=FlightStyle.ORBIT, no_groundtruth=True),
    ),
    picture_size=(2000, 1500),
    picture_hfov_deg=66.0,
    grid_shape=(8, 8),
    grid_altitude_m=55.0,
    orbit_pictures=36,
    orbit_altitude_m=32.0,
    lidar_points=5_000_000,
    second_scan_points=3_000_000,
    lidar_altitude_m=80.0,
)

PRESETS: dict[str, Preset] = {p.name: p for p in (_TINY, _SMALL, _MEDIUM)}


def get_preset(name: str) -> Preset:
    """The preset called `name`; `RdcError` if there is none."""
    try:
        return PRESETS[name]
    except KeyError:
        raise RdcError(
            f"unknown synthetic preset {name!r}", fix=f"use one of {', '.join(PRESETS)}"
        ) from None
