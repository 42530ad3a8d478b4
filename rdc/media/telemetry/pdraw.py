"""Anafi metadata through PDrAW's `vmeta-extract` (`--nw native-wrapper.sh`).

`vmeta-extract VIDEO --csv OUT` writes one space-separated row per frame (and a
last row without a frame, dropped) with, among others, `time` (µs),
`location_latitude/longitude/altitude` (WGS84 degrees, metres),
`location_valid`, `speed_east/north/down` (m/s), `frame_quat_w/x/y/z` (body ->
NED) and `picture_hfov/vfov` (degrees). It is turned into the metadata table of
`rdc.media.metadata` with a PINHOLE camera per field of view
(`fx = W / (2 tan(hfov / 2))`, principal point at the centre) and positions in
`--system`. Where GPS is lost, positions are filled by integrating the speed,
pinned to the valid positions at both ends of the gap; a flight without any GPS
(indoor) gets positions relative to its start, `location_valid` 0.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from rdc.errors import RdcError
from rdc.external import run_program
from rdc.media.gps import gps_to_system
from rdc.media.metadata import QUATERNION_COLUMNS
from rdc.media.probe import VideoInfo

logger = logging.getLogger(__name__)

VMETA_COLUMNS = (
    "time",
    "location_latitude",
    "location_longitude",
    "location_altitude",
    "location_valid",
    "speed_east",
    "speed_north",
    "speed_down",
    *QUATERNION_COLUMNS,
    "picture_hfov",
    "picture_vfov",
)


def vmeta_extract(native_wrapper: Path, video: Path, out_csv: Path) -> None:
    """Run `native-wrapper.sh vmeta-extract VIDEO --csv OUT`."""
    run_program(
        [native_wrapper, "vmeta-extract", video, "--csv", out_csv],
        fix="give --nw the native-wrapper.sh of a PDrAW build (groundsdk/out/pdraw-linux/"
        "staging/native-wrapper.sh), or leave --nw out to read <video>_metadata.csv files",
    )


def _integrate(speed_enu: npt.NDArray[np.float64], time_s: npt.NDArray[np.float64]) -> np.ndarray:
    """Cumulative trapezoid integral of `(N, 3)` speeds over `time_s`, starting at 0."""
    steps = 0.5 * (speed_enu[1:] + speed_enu[:-1]) * np.diff(time_s)[:, None]
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def fill_positions(
    positions: npt.NDArray[np.float64],
    valid: npt.NDArray[np.bool_],
    speed_enu: npt.NDArray[np.float64],
    time_s: npt.NDArray[np.float64],
) -> np.ndarray:
    """Fill the positions of the frames where `valid` is False from the speed.

    A gap between two valid frames is integrated and its drift spread linearly
    so that it meets both ends; a gap at the start (end) ends (starts) at the
    nearest valid position. Without any valid frame, positions start at 0.
    """
    out = positions.copy()
    n = len(out)
    if not valid.any():
        return _integrate(speed_enu, time_s)
    edges = np.flatnonzero(np.diff(np.concatenate([[1], valid.astype(np.int8), [1]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):  # invalid run [start, end)
        lo, hi = max(start - 1, 0), min(end, n - 1)
        track = _integrate(speed_enu[lo : hi + 1], time_s[lo : hi + 1])
        if start > 0 and end < n:
            drift = positions[hi] - (positions[lo] + track[-1])
            ramp = np.linspace(0.0, 1.0, len(track))[:, None]
            filled = positions[lo] + track + ramp * drift
        elif start > 0:
            filled = positions[lo] + track
        else:
            filled = positions[hi] - (track[-1] - track)
        out[lo : hi + 1] = np.where(valid[lo : hi + 1, None], positions[lo : hi + 1], filled)
    return out


def anafi_metadata(vmeta_csv: Path, video: VideoInfo, system: str) -> pd.DataFrame:
    """The metadata table (`rdc.media.metadata.read_metadata_csv` columns plus
    `location_latitude/longitude/altitude`) of a vmeta-extract CSV."""
    try:
        raw = pd.read_csv(vmeta_csv, sep=r"\s+")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise RdcError(
            f"vmeta-extract wrote an unreadable CSV of its metadata: {error}",
            path=video.path,  # the input, not the temporary CSV
            fix="check the video plays and holds Anafi metadata; otherwise give "
            "<video>_metadata.csv",
        ) from error
    missing = [c for c in VMETA_COLUMNS if c not in raw.columns]
    if missing:
        raise RdcError(
            f"vmeta-extract's CSV lacks {', '.join(missing)}: not an Anafi video?",
            path=video.path,
            fix="leave --nw out for videos of other drones and give <video>_metadata.csv",
        )
    if len(raw) == video.n_frames + 1:
        raw = raw.iloc[:-1]
    if len(raw) != video.n_frames:
        raise RdcError(
            f"vmeta-extract gave {len(raw)} rows for {video.n_frames} frames",
            path=video.path,
            fix="check the video plays to its end; otherwise give <video>_metadata.csv",
        )
    raw = raw.reset_index(drop=True)
    columns = list(VMETA_COLUMNS)
    numbers = raw[columns].apply(pd.to_numeric, errors="coerce")
    words = (numbers.isna() & raw[columns].notna()).to_numpy()
    if words.any():
        row, at = (int(i) for i in np.argwhere(words)[0])
        raise RdcError(
            f"vmeta-extract's CSV, column {columns[at]!r}, row {row + 1}: "
            f"{raw[columns[at]].iloc[row]!r} is not a number",
            path=video.path,
            fix="check the video's metadata with vmeta-extract; otherwise give "
            "<video>_metadata.csv",
        )
    raw[columns] = numbers
    n = len(raw)
    valid = raw["location_valid"].to_numpy().astype(bool)
    xyz = gps_to_system(
        raw["location_latitude"], raw["location_longitude"], raw["location_altitude"], system
    )
    xyz[~valid] = np.nan
    speed = raw[["speed_east", "speed_north", "speed_down"]].to_numpy(dtype=np.float64)
    speed = np.nan_to_num(speed * np.array([1.0, 1.0, -1.0]))
    time_us = raw["time"].to_numpy(dtype=np.float64)
    xyz = fill_positions(xyz, valid, speed, time_us * 1e-6)
    w, h = video.width, video.height
    fx = w / (2.0 * np.tan(np.radians(raw["picture_hfov"].to_numpy(dtype=np.float64)) / 2.0))
    fy = h / (2.0 * np.tan(np.radians(raw["picture_vfov"].to_numpy(dtype=np.float64)) / 2.0))
    out = pd.DataFrame(index=pd.RangeIndex(n))
    out["frame"] = np.arange(1, n + 1)
    out["time"] = np.round(time_us).astype(np.int64)
    out["camera_model"] = "PINHOLE"
    out["camera_params"] = [
        (float(a), float(b), w / 2.0, h / 2.0) for a, b in zip(fx, fy, strict=True)
    ]
    out["x"], out["y"], out["z"] = xyz.T
    quaternion = raw[list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64)
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    for i, column in enumerate(QUATERNION_COLUMNS):
        out[column] = quaternion[:, i]
    out["location_valid"] = valid
    out["indoor"] = not bool(valid.any())
    out["video_quality"] = video.quality
    for column in ("location_latitude", "location_longitude", "location_altitude"):
        out[column] = raw[column].to_numpy(dtype=np.float64)
    return out


def read_anafi_metadata(native_wrapper: Path, video: VideoInfo, system: str) -> pd.DataFrame:
    """Run vmeta-extract on `video` and convert its output (`anafi_metadata`)."""
    with tempfile.TemporaryDirectory(prefix="rdc_vmeta_") as folder:
        out_csv = Path(folder) / f"{video.stem}_vmeta.csv"
        vmeta_extract(native_wrapper, video.path, out_csv)
        if not out_csv.is_file():
            raise RdcError("vmeta-extract wrote no CSV", path=video.path, fix="see the --log file")
        return anafi_metadata(out_csv, video, system)
