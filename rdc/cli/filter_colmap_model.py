"""`filter_colmap_model.py`: smooth a video's trajectory and interpolate rejected frames."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Exclude frames with an absurd acceleration from a video's localization, interpolate "
        "them and the unlocalized frames, and list the interpolated frames."
    )
    p.add_argument(
        "--input_images_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="images.txt (or .bin) of the video's final model",
    )
    p.add_argument(
        "--output_images_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="filtered images file to write",
    )
    p.add_argument(
        "--metadata",
        type=Path,
        required=True,
        metavar="FILE",
        help="the video's metadata.csv (frame times)",
    )
    p.add_argument(
        "--interpolated_frames_list",
        type=Path,
        required=True,
        metavar="FILE",
        help="where to list the interpolated frames",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("filter_colmap_model.py", "trajectory filtering (issue 6)")
