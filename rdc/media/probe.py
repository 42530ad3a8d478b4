"""What a video is: size, frame rate, frame count and every frame's timestamp (PyAV).

Frames are counted by demuxing the packets of the first video stream, without
decoding them (discarded and empty packets aside), and their presentation
timestamps sorted: frame `n` (1-based, docs/formats.md) is the `n`-th frame the
decoder returns. The first frame is decoded too, so that a video whose codec
cannot be decoded is refused here, before anything is written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

_PLAY_FIX = "check that the file plays (e.g. `ffprobe FILE`), or remove it from the input folder"


@dataclass(frozen=True)
class VideoInfo:
    """One video file.

    Attributes:
        path: the file.
        width, height: frame size, pixels.
        fps: average frame rate, frames per second.
        time_us: `(n_frames,)` int64 presentation time of each frame, microseconds from the
            stream's start (the first frame at 0 when the stream starts at 0).
        codec: decoder name (e.g. `h264`).
        indexed_frames: frames the container's index lists (0: it lists none).
        truncated: the index lists more frames than the file holds (its end is missing).
    """

    path: Path
    width: int
    height: int
    fps: float
    time_us: npt.NDArray[np.int64]
    codec: str
    indexed_frames: int = 0
    truncated: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.time_us.shape[0])

    @property
    def stem(self) -> str:
        return self.path.stem

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps if self.fps > 0 else 0.0

    @property
    def quality(self) -> float:
        """`width * height / fps`, the original's quality index (pixels x seconds per frame)."""
        return self.width * self.height / self.fps


def probe_video(path: Path | str) -> VideoInfo:
    """Probe `path`. Raises `RdcError` naming the file when it cannot be read or decoded."""
    path = Path(path)
    if not path.is_file():
        raise RdcError("no such video file", path=path, fix=_PLAY_FIX)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise RdcError(
                    "cannot read this video: it has no video stream", path=path, fix=_PLAY_FIX
                )
            stream = container.streams.video[0]
            time_base = stream.time_base or Fraction(1, 1_000_000)
            start = stream.start_time or 0
            packets = [p for p in container.demux(stream) if p.pts is not None and p.size]
            pts = [packet.pts for packet in packets if not packet.is_discard]
            rate = stream.average_rate or stream.guessed_rate or stream.base_rate
            indexed = int(stream.frames or 0)
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            first = next(container.decode(stream), None)
            if first is None:
                raise RdcError("cannot read this video: no frame decodes", path=path, fix=_PLAY_FIX)
            width, height = first.width, first.height
            codec = stream.codec_context.name
    except av.error.FFmpegError as error:
        raise RdcError(f"cannot read this video: {error}", path=path, fix=_PLAY_FIX) from error
    if not pts:
        raise RdcError("cannot read this video: it has no frames", path=path, fix=_PLAY_FIX)
    ticks = np.sort(np.asarray(pts, dtype=np.int64)) - int(start)
    time_us = np.asarray(
        np.round(ticks.astype(np.float64) * float(time_base) * 1e6), dtype=np.int64
    )
    if rate:
        fps = float(rate)
    elif len(time_us) > 1 and time_us[-1] > time_us[0]:
        fps = (len(time_us) - 1) / ((time_us[-1] - time_us[0]) * 1e-6)
    else:
        fps = 30.0
        logger.warning("%s: no frame rate in the file, %g fps assumed", path, fps)
    truncated = indexed > len(packets)
    info = VideoInfo(path, int(width), int(height), fps, time_us, codec, indexed, truncated)
    if truncated:
        logger.warning(
            "%s: the video is truncated: its index lists %d frames, %d are in the file",
            path,
            indexed,
            len(packets),
        )
    logger.debug(
        "%s: %dx%d, %.3f fps, %d frames (%s)", path, width, height, fps, info.n_frames, codec
    )
    return info
