"""A video's frames as JPEG files with the telemetry's GPS position in each one's EXIF, for
the photogrammetry tools that take a picture's position from its EXIF.

The video's telemetry is read as step 3 reads it (`rdc.media.telemetry.sources.
read_telemetry`: a metadata CSV beside it, its Parrot track, a DJI SRT sidecar or PDrAW's
vmeta-extract, placed on the frames by time); the frames are extracted as step 3 extracts
them (`rdc.media.extraction.extract_frames`: `<stem>_<frame:05d>.jpg`, the frame's number
in the video), all of them or, with `fps`, the first of every `1 / fps` seconds
(`rdc.media.sampling.lowfps_mask`). Each frame with a valid location gets its WGS84
latitude, longitude and altitude in its EXIF (`rdc.media.exif.write_gps`: the image data
is not re-encoded); the others get no GPS. The positions are the telemetry's own
latitudes and longitudes (a metadata CSV's `x y z` converted back from `--system`), and
the altitude as the telemetry gives it. The video's folder, with its `images.txt`, is
written whole or not at all.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from rdc.formats.lists import list_text
from rdc.fsutil import atomic_path
from rdc.media.exif import write_gps
from rdc.media.extraction import extract_frames
from rdc.media.gps import system_to_gps
from rdc.media.probe import probe_video
from rdc.media.sampling import lowfps_mask
from rdc.media.telemetry.sources import SOURCE_NAMES, read_telemetry

logger = logging.getLogger(__name__)

IMAGE_LIST = "images.txt"
"""The list of a video's frames written in its folder (paths relative to the origin)."""

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FramesWithGps:
    """What one video gave."""

    video: Path
    folder: Path
    images: list[Path]
    """The frames written, in the video's order (their final paths)."""
    with_gps: int
    """How many of them have a GPS position."""
    source: str
    """The telemetry's source (`rdc.media.telemetry.sources.SOURCES`), `none` without."""


def frame_positions(table: pd.DataFrame, system: str) -> tuple[F64, npt.NDArray[np.bool_]]:
    """`(N, 3)` latitude, longitude (degrees) and altitude (metres, NaN where unknown) of a
    metadata table's frames (`read_telemetry`'s), and which of them have a valid location.
    A table without the telemetry's latitudes (a metadata CSV's) has its `x y z` converted
    back from `system`."""
    columns = ("location_latitude", "location_longitude", "location_altitude")
    if all(c in table.columns for c in columns):
        lla = table[list(columns)].to_numpy(dtype=np.float64)
    else:
        lla = system_to_gps(table[["x", "y", "z"]].to_numpy(dtype=np.float64), system)
    lat, lon = lla[:, 0], lla[:, 1]
    valid = (
        table["location_valid"].to_numpy(dtype=bool)
        & np.isfinite(lla[:, :2]).all(axis=1)
        & (np.abs(lat) <= 90.0)
        & (np.abs(lon) <= 180.0)
    )
    return lla, valid


def extract_video_with_gps(
    video: Path,
    folder: Path,
    *,
    origin: Path,
    fps: float | None,
    metadata_source: str,
    system: str,
    nw: Path | None,
    ffmpeg: Path | None,
) -> FramesWithGps:
    """Write the frames of `video` into `folder` (replaced whole, atomically) with their GPS
    positions (module docstring), and `folder/images.txt`: each frame's path relative to
    `origin`, one a line. `fps` None keeps every frame."""
    video, folder = Path(video), Path(folder)
    info = probe_video(video)
    found = read_telemetry(info, source=metadata_source, system=system, nw=nw)
    if found.kind == "none":
        logger.warning("%s: no telemetry: its frames get no GPS position", video)
    else:
        logger.info("%s", found.summary(video))
    lla, valid = frame_positions(found.table, system)
    numbers = np.arange(1, info.n_frames + 1)
    if fps is not None:
        numbers = numbers[lowfps_mask(info.time_us, fps)]
    with_gps = 0
    with atomic_path(folder) as tmp:
        tmp.mkdir()
        written = extract_frames(video, tmp, frames=numbers.tolist(), ffmpeg=ffmpeg)
        for path, number in zip(written, numbers.tolist(), strict=True):
            if not valid[number - 1]:
                continue
            latitude, longitude, altitude = (float(v) for v in lla[number - 1])
            write_gps(path, latitude, longitude, altitude if np.isfinite(altitude) else None)
            with_gps += 1
        images = [folder / path.name for path in written]
        relative = [Path(os.path.relpath(image, origin)).as_posix() for image in images]
        (tmp / IMAGE_LIST).write_text(list_text(relative))
    source = SOURCE_NAMES[found.kind] if found.kind != "none" else "no telemetry"
    logger.info(
        "%s: %d frames written to %s, %d with a GPS position (%s)",
        video,
        len(images),
        folder,
        with_gps,
        source,
    )
    return FramesWithGps(video, folder, images, with_gps, found.kind)
