"""What a real camera and a drone's log do to a video (`python -m rdc.cli.synthetic --capture`).

A `Capture` says how far a synthetic video is from the ideal one (every row exposed at
the frame's time for no time at all, a constant exposure, telemetry on the frames' clock
with the true altitude):

- a rolling shutter: row `r` of `H` is exposed at `t + (r / (H - 1) - 0.5) * readout_s`,
  `t` the frame's time, so that the centre of the image is exposed at `t`;
- motion blur: each row integrates the light over `exposure_s` centred on its time, as
  the mean of `K` sub-samples (odd, so that the middle one is mid-exposure; `K` from the
  frame's motion, `samples_for`);
- exposure and white-balance drift: a slow gain `1 + exposure_drift * sin(...)` on every
  channel and `1 + white_balance_drift * sin(...)` on red and on blue (other periods and
  phases), per video, applied to the light before it is written in 8 bits;
- a telemetry clock off the video's: the telemetry of frame `i` (stamped at its time
  `t_i`) holds the drone's state at `t_i + offset`, the offset drawn per video in
  `telemetry_offset_s` (a positive offset: the telemetry's clock is that late);
- an altitude bias: `altitude_bias_m` added to the altitude of the telemetry of one video
  (`altitude_bias_video`, by default the first with telemetry), as a barometer's is.

The truth keeps its meaning: a frame's pose is the camera's at the frame's time, that of
the centre row at mid-exposure; its depth is per row, from that row's own pose at the
middle of its exposure (see docs/synthetic.md, "Real captures").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from rdc.synthetic.cameras import SyntheticCamera
    from rdc.synthetic.render import Renderer
    from rdc.synthetic.trajectories import VideoPath

F64 = NDArray[np.float64]

BLUR_STEP_PX = 1.0
"""Motion blur's sub-samples are at most this far apart in the image (pixels)..."""
MAX_BLUR_SAMPLES = 15
"""...but no more than this many a frame."""
GAIN_PERIOD_S = (6.0, 20.0)
"""The exposure and white-balance gains' periods are drawn in this range (seconds)."""

_BOUNDS = {
    "readout_s": (0.0, 0.1),
    "exposure_s": (0.0, 0.1),
    "exposure_drift": (0.0, 0.5),
    "white_balance_drift": (0.0, 0.5),
    "altitude_bias_m": (-100.0, 100.0),
}


@dataclass(frozen=True)
class Capture:
    """How a synthetic video is captured; `Capture.ideal()` (all zero) is the default."""

    readout_s: float = 0.0
    """Rolling-shutter readout, top row to bottom row, seconds (0: a global shutter)."""
    exposure_s: float = 0.0
    """Exposure time, seconds (0: no motion blur)."""
    exposure_drift: float = 0.0
    """Amplitude of the slow exposure gain's variation (0.18: within +-18 %)."""
    white_balance_drift: float = 0.0
    """Amplitude of the red and blue gains' variation against green."""
    telemetry_offset_s: tuple[float, float] = (0.0, 0.0)
    """Range of the telemetry clock's offset, drawn per video (seconds, signed)."""
    altitude_bias_m: float = 0.0
    """Added to the telemetry altitude of `altitude_bias_video` (metres, signed)."""
    altitude_bias_video: str | None = None
    """The stem of the biased video (None: the first video with telemetry)."""

    def __post_init__(self) -> None:
        for name, (low, high) in _BOUNDS.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name}={value!r} but expected a value in [{low}, {high}]")
        low, high = self.telemetry_offset_s
        if not (math.isfinite(low) and math.isfinite(high) and -5.0 <= low <= high <= 5.0):
            raise ValueError(
                f"telemetry_offset_s={self.telemetry_offset_s!r} but expected (low, high) "
                "with -5 <= low <= high <= 5 seconds"
            )

    @classmethod
    def ideal(cls) -> Capture:
        """No effect at all: the generator's output without a capture, bit for bit."""
        return cls()

    @classmethod
    def real(cls) -> Capture:
        """A DJI-class 4K drone's: 30 ms readout, 1/100 s exposure, +-18 % exposure and
        +-3 % white-balance drift, telemetry 0.12 to 0.20 s late, 4 m of altitude bias on
        one video (docs/synthetic.md, "Real captures", says why)."""
        return cls(
            readout_s=0.030,
            exposure_s=0.010,
            exposure_drift=0.18,
            white_balance_drift=0.03,
            telemetry_offset_s=(0.12, 0.20),
            altitude_bias_m=4.0,
        )

    @property
    def is_ideal(self) -> bool:
        """Whether nothing differs from the ideal capture."""
        return self == Capture.ideal()

    @property
    def renders_ideal(self) -> bool:
        """Whether the images are the ideal capture's (only the telemetry may differ)."""
        return (self.readout_s, self.exposure_s, self.exposure_drift) == (0.0, 0.0, 0.0) and (
            self.white_balance_drift == 0.0
        )

    def with_overrides(self, **values: Any) -> Capture:
        """This capture with the fields given (None: kept); a single telemetry offset (a
        number) stands for the range (offset, offset)."""
        given = {name: value for name, value in values.items() if value is not None}
        offset = given.get("telemetry_offset_s")
        if isinstance(offset, int | float):
            given["telemetry_offset_s"] = (float(offset), float(offset))
        return replace(self, **given)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["telemetry_offset_s"] = list(self.telemetry_offset_s)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Capture:
        values = dict(data)
        values["telemetry_offset_s"] = tuple(values.get("telemetry_offset_s", (0.0, 0.0)))
        return cls(**values)


CAPTURES = {"ideal": Capture.ideal(), "real": Capture.real()}
"""The named captures of `--capture`."""


@dataclass(frozen=True)
class VideoCapture:
    """What a `Capture` draws for one video (from its own random stream)."""

    telemetry_offset_s: float
    exposure: tuple[float, float]
    """Period (s) and phase (rad) of the exposure gain."""
    red: tuple[float, float]
    blue: tuple[float, float]

    @classmethod
    def draw(cls, capture: Capture, rng: np.random.Generator) -> VideoCapture:
        """The same draws whatever the capture (its values only scale them)."""
        u = float(rng.uniform())
        low, high = capture.telemetry_offset_s
        waves = [(float(rng.uniform(*GAIN_PERIOD_S)), float(rng.uniform(0, 2 * np.pi)))
                 for _ in range(3)]  # fmt: skip
        return cls(low + (high - low) * u, waves[0], waves[1], waves[2])

    def gains(self, capture: Capture, times_s: F64) -> F64:
        """(N, 3) red, green and blue gains at `times_s` (N,)."""

        def wave(amplitude: float, period_phase: tuple[float, float]) -> F64:
            period, phase = period_phase
            return 1.0 + amplitude * np.sin(2 * np.pi * times_s / period + phase)

        exposure = wave(capture.exposure_drift, self.exposure)
        red = wave(capture.white_balance_drift, self.red)
        blue = wave(capture.white_balance_drift, self.blue)
        return np.column_stack([exposure * red, exposure, exposure * blue])


def row_times(time_s: float, readout_s: float, height: int) -> F64:
    """(H,) exposure times of the rows of a frame at `time_s`: the centre at `time_s`."""
    if height < 2:
        return np.full(height, float(time_s))
    return time_s + (np.arange(height) / (height - 1) - 0.5) * readout_s


def sample_offsets(samples: int) -> F64:
    """(K,) times of `samples` sub-samples in units of the exposure, centred on 0: the
    midpoints of K equal parts (K odd: the middle one is 0)."""
    return (np.arange(samples) + 0.5) / samples - 0.5


def samples_for(blur_px: float) -> int:
    """How many sub-samples a blur of `blur_px` (the image motion over the exposure)
    takes: the smallest odd number with sub-samples at most `BLUR_STEP_PX` apart, one
    under a pixel, at most `MAX_BLUR_SAMPLES`."""
    if not math.isfinite(blur_px) or blur_px <= BLUR_STEP_PX:
        return 1
    k = math.ceil(blur_px / BLUR_STEP_PX)
    k += 1 - k % 2
    return min(k, MAX_BLUR_SAMPLES)


@dataclass(frozen=True)
class FrameExposure:
    """How one frame of a video is exposed: its rows along `path` (`VideoPath`) around
    `time_s`, over `exposure_s`, times `gains`."""

    path: VideoPath
    time_s: float
    readout_s: float
    exposure_s: float
    gains: tuple[float, float, float]


def render_exposed(
    renderer: Renderer, camera: SyntheticCamera, frame: FrameExposure
) -> tuple[NDArray[np.uint8], NDArray[np.float32], int]:
    """The frame's image (H, W, 3), its truth depth (H, W: each row from its own pose at
    mid-exposure) and the number of sub-samples its motion blur took.

    Every row has its own pose (a ray origin per pixel costs the ray caster nothing), so
    the rolling shutter is exact, not in bands. The middle sub-sample is rendered first;
    its points, projected with the poses at the start and the end of each row's exposure,
    give the blur's extent (the 99th percentile over the image) and so `K`
    (`samples_for`). The image is the mean of the `K` colours (the renderer's colour is
    albedo times light, linear), times the gains, rounded to 8 bits.
    """
    h, w = camera.height, camera.width
    times = row_times(frame.time_s, frame.readout_s, h)
    rotations, centres = frame.path.at(times)
    colour, depth, directions = renderer.render_rows(camera, rotations, centres)
    samples = 1
    if frame.exposure_s > 0:
        samples = samples_for(_blur_px(camera, frame, times, centres, depth, directions))
    if samples > 1:
        total = colour.astype(np.float64)
        for offset in sample_offsets(samples):
            if offset != 0.0:
                r, c = frame.path.at(times + offset * frame.exposure_s)
                total += renderer.render_rows(camera, r, c)[0]
        colour = (total / samples).astype(np.float32)
    colour = colour * np.asarray(frame.gains, dtype=np.float32)
    rgb = np.clip(colour * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return rgb.reshape(h, w, 3), depth.reshape(h, w), samples


def _blur_px(
    camera: SyntheticCamera,
    frame: FrameExposure,
    times: F64,
    centres: F64,
    depth: NDArray[np.float32],
    directions: NDArray[np.float32],
) -> float:
    """The image motion over the exposure: the 99th percentile over the frame's points."""
    hit = np.flatnonzero(np.isfinite(depth))
    if len(hit) == 0:
        return 0.0
    row = hit // camera.width
    points = centres[row] + depth[hit, None].astype(np.float64) * directions[hit]
    ends = []
    for sign in (-0.5, 0.5):
        r, c = frame.path.at(times + sign * frame.exposure_s)
        cam = np.einsum("nij,nj->ni", r[row], points - c[row])
        ends.append(cam)
    ahead = (ends[0][:, 2] > 1e-3) & (ends[1][:, 2] > 1e-3)
    if not ahead.any():
        return 0.0
    uv = [camera.project(cam[ahead]) for cam in ends]
    return float(np.percentile(np.linalg.norm(uv[1] - uv[0], axis=1), 99))
