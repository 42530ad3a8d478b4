"""`extract_video_from_model.py`: keep only one video's frames and cameras in a model."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write a COLMAP model with only the frames of one video (its cameras and poses, no "
        "points), ordered like its metadata."
    )
    p.add_argument(
        "--input_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="model with the video's localized frames",
    )
    p.add_argument("--output_model", type=Path, required=True, metavar="DIR", help="model to write")
    p.add_argument(
        "--metadata_path", type=Path, required=True, metavar="FILE", help="the video's metadata.csv"
    )
    p.add_argument(
        "--output_format", choices=["bin", "txt"], default="txt", help="format of the written model"
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("extract_video_from_model.py", "video model extraction (issue 6)")
