"""`convert_euroc.py`: the EuRoC MAV dataset's Vicon room sequences as the pipeline's input.

Per room (`V1`, `V2`), `<output_dir>/<room>/` gets `Lidar/data.ply` (the Leica scan placed
in the ground truth's world), `Videos/<sequence>_<cam>.mp4` with their metadata CSVs (the
ground-truth poses of every frame), an empty `Pictures/` and `colmap_from_GT/`, a COLMAP
model of the true poses (`rdc.media.euroc`, where the pose chain is written out).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.formats.colmap_model import ModelFormat
from rdc.logs import setup_logging
from rdc.media.euroc import convert_euroc
from rdc.option_rules import ExistingFolder, Program, Rule, output_folder

RULES: dict[str, Rule] = {
    "root": ExistingFolder(),
    "output_dir": output_folder(outside="root"),
    "ffmpeg": Program(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Convert the EuRoC MAV dataset's Vicon room sequences (V1_*, V2_*, ASL format) into "
        "input folders of the pipeline: per room, the lidar scan, one video per camera and "
        "sequence with its ground-truth poses as metadata, and a COLMAP model of those poses.",
        RULES,
    )
    p.add_argument(
        "--root",
        type=Path,
        required=True,
        metavar="DIR",
        help="the folder holding the unpacked sequences (V1_01_easy/mav0, ...); never written",
    )
    p.add_argument(
        "--output_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="where the rooms' input folders (V1/, V2/) are written, outside --root",
    )
    p.add_argument(
        "--pointcloud_to_colmap",
        action="store_true",
        help="also put the scan's points into the colmap_from_GT model",
    )
    p.add_argument(
        "--colmap_format",
        choices=[".txt", ".bin"],
        default=".txt",
        help="format of the colmap_from_GT model",
    )
    p.add_argument(
        "--ffmpeg",
        type=Path,
        default=None,
        metavar="PROGRAM",
        help="encode the videos with this ffmpeg executable (libx264) instead of PyAV",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    fmt: ModelFormat = "bin" if args.colmap_format == ".bin" else "txt"
    rooms = convert_euroc(
        args.root,
        args.output_dir,
        colmap_format=fmt,
        pointcloud_to_colmap=args.pointcloud_to_colmap,
        ffmpeg=args.ffmpeg,
    )
    for room in rooms:
        frames = sum(v.frames for v in room.videos)
        print(
            f"{room.name}: {len(room.videos)} videos, {frames} frames, "
            f"{'a lidar scan' if room.cloud else 'no lidar scan'} -> {room.folder}"
        )
    return 0
