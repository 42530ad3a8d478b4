"""`python -m rdc.cli.telemetry SOURCE --out OUT.csv`: a video's (its Parrot or GoPro
track, else its SRT), an SRT file's or a Parrot record's telemetry as a CSV, one row per
record or cue (`TELEMETRY_COLUMNS`), read by `rdc.media.telemetry`."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rdc.cli import entry_point, run
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.logs import setup_logging
from rdc.media.metadata import QUATERNION_COLUMNS
from rdc.option_rules import ExistingFile, Rule, output_file

if TYPE_CHECKING:
    import pandas as pd

    from rdc.media.telemetry.sources import Telemetry

RULES: dict[str, Rule] = {"source": ExistingFile(), "out": output_file()}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


TELEMETRY_COLUMNS = (
    "record",
    "time_s",
    "latitude",
    "longitude",
    "altitude_m",
    "location_valid",
    *QUATERNION_COLUMNS,
    "gimbal_yaw_deg",
    "gimbal_pitch_deg",
    "gimbal_roll_deg",
    "hfov_deg",
    "vfov_deg",
    "focal_length_35mm",
    "drone_yaw_deg",
    "drone_pitch_deg",
    "drone_roll_deg",
)
"""The columns of `python -m rdc.cli.telemetry`'s CSV (`telemetry_table`)."""


def telemetry_table(telemetry: Telemetry, size: tuple[int, int] | None = None) -> pd.DataFrame:
    """One row per record (`TELEMETRY_COLUMNS`; NaN where unknown). With the video's `size`
    (width, height), the fields of view of a 35 mm equivalent focal length are given too."""
    import numpy as np
    import pandas as pd

    from rdc.media.telemetry.sources import FULL_FRAME_DIAGONAL_MM

    hfov, vfov = telemetry.hfov_deg.copy(), telemetry.vfov_deg.copy()
    if size is not None:
        w, h = size
        f_px = telemetry.focal_35mm * math.hypot(w, h) / FULL_FRAME_DIAGONAL_MM
        from_focal = ~np.isfinite(hfov) & np.isfinite(f_px)
        hfov[from_focal] = np.degrees(2 * np.arctan(w / (2 * f_px[from_focal])))
        vfov[from_focal] = np.degrees(2 * np.arctan(h / (2 * f_px[from_focal])))
    table = pd.DataFrame(
        {
            "record": telemetry.number,
            "time_s": telemetry.time_s,
            "latitude": telemetry.latitude,
            "longitude": telemetry.longitude,
            "altitude_m": telemetry.altitude_m,
            "location_valid": telemetry.location_valid.astype(int),
        }
    )
    for i, column in enumerate(QUATERNION_COLUMNS):
        table[column] = telemetry.quat[:, i]
    for i, column in enumerate(("gimbal_yaw_deg", "gimbal_pitch_deg", "gimbal_roll_deg")):
        table[column] = telemetry.gimbal_deg[:, i]
    table["hfov_deg"], table["vfov_deg"] = hfov, vfov
    table["focal_length_35mm"] = telemetry.focal_35mm
    drone = (
        telemetry.drone_deg if telemetry.drone_deg is not None else np.full((len(table), 3), np.nan)
    )
    for i, column in enumerate(("drone_yaw_deg", "drone_pitch_deg", "drone_roll_deg")):
        table[column] = drone[:, i]
    return table[list(TELEMETRY_COLUMNS)]


FORMATS = ("auto", "parrot-mp4", "gopro-mp4", "parrot-record", "srt")
"""The values of the telemetry command's `--format`."""


def read_source(path: Path | str, fmt: str = "auto") -> tuple[Telemetry, tuple[int, int] | None]:
    """The telemetry of a video (its Parrot track, else its GoPro GPMF track, else its SRT
    sidecar; `parrot-mp4`: Parrot's or the SRT; `gopro-mp4`: the GPMF track only), an SRT
    file or a raw Parrot record file, and the video's size when `path` is a video."""
    from rdc.media.telemetry.dji_srt import srt_for
    from rdc.media.telemetry.mp4 import read_movie
    from rdc.media.telemetry.sources import (
        read_gopro_track,
        read_parrot_record_file,
        read_parrot_track,
        read_srt_telemetry,
    )

    path = Path(path)
    if not path.is_file():
        raise RdcError("no such file", path=path, fix="give a video, an SRT file or a record")
    video = fmt == "auto"
    if fmt == "auto":
        suffix = path.suffix.lower()
        fmt = "srt" if suffix == ".srt" else "parrot-mp4" if suffix in (".mp4", ".mov") else ""
        if not fmt:
            fmt = "parrot-record" if path.stat().st_size < 4096 else "parrot-mp4"
        video = fmt == "parrot-mp4"
    if fmt == "srt":
        return read_srt_telemetry(path), None
    if fmt == "parrot-record":
        return read_parrot_record_file(path), None
    if fmt not in ("parrot-mp4", "gopro-mp4"):
        raise RdcError(f"unknown format {fmt!r}", fix=f"use one of {', '.join(FORMATS)}")
    movie = read_movie(path)
    size = _video_size(path)
    telemetry = read_parrot_track(path, movie) if fmt == "parrot-mp4" else None
    if telemetry is None and (video or fmt == "gopro-mp4"):
        telemetry = read_gopro_track(path, movie)
    if telemetry is not None:
        return telemetry, size
    if fmt == "gopro-mp4":
        raise RdcError(
            "no GoPro GPMF track with positions in this video",
            path=path,
            fix="give a GoPro video recorded with its GPS on (or a Karma drone's)",
        )
    srt = srt_for(path)
    if srt is not None:
        return read_srt_telemetry(srt), size
    raise RdcError(
        "no Parrot metadata track"
        + (" nor GoPro GPMF track with positions" if video else "")
        + " in this video, and no SRT file beside it",
        path=path,
        fix="give a Parrot or GoPro video, a DJI .SRT file, or --format parrot-record with a "
        "record",
    )


def _video_size(path: Path) -> tuple[int, int] | None:
    from rdc.media.probe import probe_video

    try:
        info = probe_video(path)
    except RdcError:
        return None
    return info.width, info.height


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write the telemetry of a drone video (its Parrot metadata track, else its GoPro GPMF "
        "track, else the DJI SRT file beside it), of an SRT file, or of one raw Parrot "
        "metadata record, as a CSV with one row per record or cue: "
        + ", ".join(TELEMETRY_COLUMNS)
        + " (empty where "
        "the source does not say).",
        RULES,
    )
    p.prog = "python -m rdc.cli.telemetry"
    p.add_argument("source", type=Path, metavar="SOURCE", help="a video, an SRT file or a record")
    p.add_argument("--out", type=Path, required=True, metavar="OUT.csv", help="the CSV to write")
    p.add_argument(
        "--format",
        choices=FORMATS,
        default="auto",
        help="what SOURCE is: auto (from its extension), parrot-mp4 (a video: its Parrot "
        "track, else its SRT), gopro-mp4 (a video's GPMF track), parrot-record (the raw bytes "
        "of one metadata sample) or srt",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.fsutil import atomic_path

    telemetry, size = read_source(args.source, args.format)
    table = telemetry_table(telemetry, size)
    with atomic_path(args.out) as tmp:
        table.to_csv(tmp, index=False, float_format="%.10g", na_rep="")
    valid = int(table["location_valid"].sum())
    oriented = int(table["frame_quat_w"].notna().sum())
    print(
        f"{telemetry.label}: {len(table)} rows, {valid} with a position, "
        f"{oriented} with an orientation -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    run(main)
