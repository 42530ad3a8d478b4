"""Camera paths: smooth low-altitude drone flights for the videos, grid and orbit for the pictures.

Poses are in the scene frame (`rdc.synthetic.scene`) as `cam_from_world`
rotations (COLMAP axes: x right, y down, z forward) and camera centres.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rdc.synthetic.presets import FlightStyle, Preset, VideoSpec
from rdc.synthetic.scene import Scene, Terrain

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]
#: (origins (3,) or (N, 3), unit directions (N, 3)) -> hit distances (N,), inf when missed.
CastFunction = Callable[[F64, F64], NDArray[np.float32]]

MIN_CLEARANCE_M = 2.0


@dataclass
class Flight:
    """Camera poses over time, scene frame."""

    cam_from_world: F64
    """(N, 3, 3) rotations."""
    centres: F64
    """(N, 3) camera centres, metres."""
    path: VideoPath | None = None
    """A video's flight at any time (`VideoPath.at`); None for other poses."""


def look_at(centres: F64, targets: F64, roll_rad: F64 | float = 0.0) -> F64:
    """`cam_from_world` rotations (N, 3, 3) of cameras at `centres` looking at `targets`.

    The image x axis stays horizontal (world z up) before the roll about the optical axis.
    """
    forward = targets - centres
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    down = np.cross(forward, right)
    roll = np.broadcast_to(np.asarray(roll_rad, dtype=np.float64), (len(centres),))
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    x = c * right + s * down
    y = -s * right + c * down
    return np.stack([x, y, forward], axis=1)


@dataclass(frozen=True)
class SmoothSignal:
    """A smooth random signal of time: a sum of `k` sinusoids per dimension."""

    periods: F64
    """(k, dims) seconds."""
    phases: F64
    """(k, dims) radians."""
    amps: F64
    """(k, dims)."""

    @classmethod
    def draw(
        cls, rng: np.random.Generator, sigma: float, period_s: tuple[float, float], dims: int
    ) -> SmoothSignal:
        """Random periods in `period_s`, phases and amplitudes: std about `sigma`."""
        k = 4
        periods = rng.uniform(*period_s, size=(k, dims))
        phases = rng.uniform(0, 2 * np.pi, size=(k, dims))
        amps = rng.uniform(0.5, 1.0, size=(k, dims))
        amps *= sigma * np.sqrt(2.0) / np.sqrt((amps**2).sum(axis=0, keepdims=True))
        return cls(periods, phases, amps)

    def __call__(self, times_s: F64) -> F64:
        """(N, dims) values at `times_s` (N,)."""
        arg = 2 * np.pi * times_s[:, None, None] / self.periods[None] + self.phases[None]
        return np.asarray((self.amps[None] * np.sin(arg)).sum(axis=1))


def smooth_signal(
    rng: np.random.Generator, times_s: F64, sigma: float, period_s: tuple[float, float], dims: int
) -> F64:
    """A smooth random signal (N, dims): a sum of sinusoids of random periods, std about `sigma`."""
    return SmoothSignal.draw(rng, sigma, period_s, dims)(times_s)


def _poi(scene: Scene, rng: np.random.Generator) -> F64:
    pois = scene.layout.points_of_interest
    return np.array(pois[int(rng.integers(len(pois)))], dtype=np.float64)


SMOOTHING_FRAMES = 15
"""A pass's altitude follows the ground averaged over +-15 frames (+-0.5 s at 30 fps)."""


@dataclass(frozen=True)
class _Orbit:
    """An arc around `poi` at a constant angular rate, looking at it."""

    poi: F64
    radius: float
    altitude: float
    rate: float
    """rad/s, signed."""
    start_angle: float
    duration_s: float
    target_noise: SmoothSignal

    def centres_targets(self, times: F64, frames: bool) -> tuple[F64, F64]:
        angle = self.start_angle + self.rate * times
        xy = self.poi[:2] + self.radius * np.column_stack([np.cos(angle), np.sin(angle)])
        z = self.poi[2] + self.altitude + 1.5 * np.sin(times / self.duration_s * np.pi)
        targets = np.tile(self.poi, (len(times), 1)) + self.target_noise(times)
        return np.column_stack([xy, z]), targets


@dataclass(frozen=True)
class _Pass:
    """A straight pass (with a smooth curve) at a height above the ground averaged over
    +-`SMOOTHING_FRAMES`, looking ahead along the track."""

    terrain: Terrain
    fps: float
    last_s: float
    """The last frame's time: the ground average and the heading look no further."""
    start: F64
    direction: F64
    speed: float
    curve: SmoothSignal
    altitude: float
    ahead: float
    target_noise: SmoothSignal

    def _xy(self, times: F64) -> F64:
        s = self.speed * times
        return self.start + s[:, None] * self.direction + self.curve(times)

    def _ground(self, xy: F64) -> F64:
        return self.terrain.height(xy[..., 0], xy[..., 1])

    def centres_targets(self, times: F64, frames: bool) -> tuple[F64, F64]:
        xy = self._xy(times)
        step = 1.0 / self.fps
        if frames:  # every frame: a moving average and central differences over the frames
            ground = self._ground(xy)
            width = 2 * SMOOTHING_FRAMES + 1
            z = np.convolve(
                np.pad(ground, SMOOTHING_FRAMES, mode="edge"), np.ones(width) / width, "valid"
            )
            heading = np.gradient(xy, axis=0)
        else:  # any time: the same over the times one frame step apart, clipped to the video
            offsets = np.arange(-SMOOTHING_FRAMES, SMOOTHING_FRAMES + 1) * step
            around = np.clip(times[:, None] + offsets, 0.0, self.last_s)
            z = self._ground(self._xy(around.ravel())).reshape(around.shape).mean(axis=1)
            inside = np.clip(times, 0.0, self.last_s)
            after = self._xy(np.minimum(inside + step, self.last_s))
            heading = after - self._xy(np.maximum(inside - step, 0.0))
        centres = np.column_stack([xy, z + self.altitude])
        heading /= np.linalg.norm(heading, axis=1, keepdims=True)
        target_xy = xy + self.ahead * heading
        targets = np.column_stack([target_xy, self._ground(target_xy)])
        return centres, targets + self.target_noise(times)


@dataclass(frozen=True)
class VideoPath:
    """A video's flight as a function of time (seconds from its first frame), scene frame.

    `frames()` gives the poses at the frame times (`Flight`, the truth); `at(times)` the
    same analytic flight at any time (a rolling shutter's rows, an exposure, a telemetry
    clock off the video's), its ground average and heading taken over the same one frame
    steps, so that the two agree at the frame times to rounding.
    """

    n: int
    fps: float
    wobble: SmoothSignal
    roll: SmoothSignal
    shape: _Orbit | _Pass

    def frame_times(self) -> F64:
        """(n,) seconds."""
        return np.arange(self.n) / self.fps

    def _poses(self, times: F64, frames: bool) -> tuple[F64, F64]:
        centres, targets = self.shape.centres_targets(times, frames)
        centres = centres + self.wobble(times)
        roll = np.radians(self.roll(times)[:, 0])
        return look_at(centres, targets, roll), centres

    def frames(self) -> Flight:
        """The poses of the `n` frames."""
        rotations, centres = self._poses(self.frame_times(), frames=True)
        return Flight(rotations, centres, self)

    def at(self, times_s: F64) -> tuple[F64, F64]:
        """`cam_from_world` (N, 3, 3) and centres (N, 3) at `times_s` (N,), any time."""
        return self._poses(np.asarray(times_s, dtype=np.float64).reshape(-1), frames=False)


def _draw_video_path(
    spec: VideoSpec, preset: Preset, scene: Scene, rng: np.random.Generator
) -> Flight:
    n = round(spec.duration_s * preset.fps)
    half = preset.site_m / 2
    wobble = SmoothSignal.draw(rng, 0.4, (3.0, 9.0), 3)
    shape: _Orbit | _Pass
    if spec.style is FlightStyle.ORBIT:
        poi = _poi(scene, rng)
        radius = float(rng.uniform(0.18, 0.3) * preset.site_m)
        altitude = float(rng.uniform(10.0, 18.0))
        speed = float(rng.uniform(3.0, 5.0))
        start_angle = float(rng.uniform(0, 2 * np.pi))
        rate = rng.choice([-1.0, 1.0]) * speed / radius
        target_noise = SmoothSignal.draw(rng, 1.0, (4.0, 12.0), 3)
        duration = max(spec.duration_s, 1.0)
        shape = _Orbit(poi, radius, altitude, rate, start_angle, duration, target_noise)
    else:
        low = spec.style is FlightStyle.LOW_PASS
        heading = float(rng.uniform(0, 2 * np.pi))
        direction = np.array([np.cos(heading), np.sin(heading)])
        speed = float(rng.uniform(2.0, 3.5) if low else rng.uniform(4.0, 6.0))
        length = speed * spec.duration_s
        lateral = np.array([-direction[1], direction[0]]) * rng.uniform(-0.15, 0.15) * half
        start = -direction * length / 2 + lateral
        curve = SmoothSignal.draw(rng, 1.5, (8.0, 20.0), 2)
        altitude = float(rng.uniform(5.5, 8.5) if low else rng.uniform(18.0, 26.0))
        pitch = np.radians(rng.uniform(18.0, 30.0) if low else rng.uniform(38.0, 52.0))
        ahead = altitude / np.tan(pitch)
        target_noise = SmoothSignal.draw(rng, 0.8, (4.0, 10.0), 3)
        last_s = (n - 1) / preset.fps
        shape = _Pass(
            scene.terrain, preset.fps, last_s, start, direction, speed, curve, altitude, ahead,
            target_noise,
        )  # fmt: skip
    roll = SmoothSignal.draw(rng, 1.5, (3.0, 8.0), 1)
    return VideoPath(n, preset.fps, wobble, roll, shape).frames()


def _clearance_ok(path: Flight, cast: CastFunction) -> bool:
    """No surface within `MIN_CLEARANCE_M`, ground below, open sky above, most rays hitting."""
    dirs = np.array(
        [
            [i, j, k]
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
            if (i, j, k) != (0, 0, 0)
        ],
        dtype=np.float64,
    )
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for c in path.centres[::5]:
        t = cast(c, dirs)
        if np.min(t) < MIN_CLEARANCE_M:
            return False
        if not np.isfinite(t[np.argmin(dirs[:, 2])]) or np.isfinite(t[np.argmax(dirs[:, 2])]):
            return False
    # The camera looks at the scene: its central rays hit something.
    for i in (0, len(path.centres) // 2, len(path.centres) - 1):
        u, v = np.meshgrid(np.linspace(-0.5, 0.5, 8), np.linspace(-0.2, 0.4, 6))
        rays_cam = np.column_stack([u.ravel(), v.ravel(), np.ones(u.size)])
        rays = rays_cam @ path.cam_from_world[i]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        t = cast(path.centres[i], rays)
        if np.mean(np.isfinite(t) & (t < 150.0)) < 0.8:
            return False
    return True


def video_path(
    spec: VideoSpec, preset: Preset, scene: Scene, rng: np.random.Generator, cast: CastFunction
) -> Flight:
    """A smooth flight for `spec` that keeps clear of every surface."""
    for attempt in range(60):
        path = _draw_video_path(spec, preset, scene, rng)
        if _clearance_ok(path, cast):
            logger.debug("video %s: flight found at attempt %d", spec.stem, attempt)
            return path
    raise RuntimeError(f"no collision-free flight found for video {spec.stem}")


@dataclass(frozen=True)
class PicturePose:
    """One photogrammetry picture: its file under `Input/Pictures`, camera variant and pose."""

    relative_path: str
    camera_variant: int
    cam_from_world: F64
    centre: F64


def picture_poses(preset: Preset, scene: Scene, rng: np.random.Generator) -> list[PicturePose]:
    """A lawnmower grid (nearly nadir, `survey/grid`) and an orbit (oblique, `survey/orbit`)."""
    poses: list[PicturePose] = []
    nx, ny = preset.grid_shape
    extent = 0.32 * preset.site_m
    ground0 = float(scene.terrain.height(np.array(0.0), np.array(0.0)))
    z = ground0 + preset.grid_altitude_m
    k = 0
    for j, y in enumerate(np.linspace(-extent, extent, ny)):
        xs = np.linspace(-extent, extent, nx)
        sign = 1.0 if j % 2 == 0 else -1.0
        for x in xs[:: int(sign)]:
            centre = np.array([x, y, z]) + rng.normal(0, 0.3, size=3)
            heading = np.array([sign, 0.0])
            ahead = preset.grid_altitude_m * np.tan(np.radians(12.0))
            target = np.array([x + heading[0] * ahead, y + rng.normal(0, 0.5), ground0])
            rotation = look_at(centre[None], target[None], float(rng.normal(0, 0.02)))[0]
            k += 1
            poses.append(PicturePose(f"survey/grid/grid_{k:04d}.jpg", 0, rotation, centre))
    radius = 0.36 * preset.site_m
    for i in range(preset.orbit_pictures):
        angle = 2 * np.pi * i / preset.orbit_pictures + 0.3
        centre = np.array(
            [radius * np.cos(angle), radius * np.sin(angle), ground0 + preset.orbit_altitude_m]
        ) + rng.normal(0, 0.3, size=3)
        target = np.array([0.0, 0.0, ground0]) + rng.normal(0, 1.0, size=3)
        rotation = look_at(centre[None], target[None], float(rng.normal(0, 0.02)))[0]
        poses.append(PicturePose(f"survey/orbit/orbit_{i + 1:04d}.jpg", 1, rotation, centre))
    return poses
