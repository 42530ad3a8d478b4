"""`add_video_to_db.py`: add a list of frames to a copy of the database with their reserved ids."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, output_file

RULES: dict[str, Rule] = {
    "frame_list": ExistingFile(),
    "metadata": ExistingFile(),
    "database": output_file(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Add video frames to a COLMAP database with the image ids and camera ids reserved for "
        "them by videos_to_colmap.py.",
        RULES,
    )
    p.add_argument(
        "--frame_list",
        type=Path,
        required=True,
        metavar="FILE",
        help="frames to add, one image path (relative to the image root) a line",
    )
    p.add_argument(
        "--metadata", type=Path, required=True, metavar="FILE", help="the video's metadata.csv"
    )
    p.add_argument(
        "--database", type=Path, required=True, metavar="FILE", help="database to add the frames to"
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.media.add_frames import add_frames_to_database

    ids = add_frames_to_database(args.database, args.metadata, args.frame_list)
    print(f"{len(ids)} frames in {args.database}")
    return 0
