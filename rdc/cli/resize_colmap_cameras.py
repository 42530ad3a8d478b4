"""`resize_colmap_cameras.py`: rescale the cameras of a model (e.g. for smaller depth maps)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Rescale every camera of a cameras.txt/.bin so that its width is --width (same aspect "
        "ratio) or its size is multiplied by --rescale, with its parameters adapted."
    )
    p.add_argument(
        "--input_cameras_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="cameras.txt or cameras.bin to read",
    )
    p.add_argument(
        "--output_cameras_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="cameras file to write (may be the input)",
    )
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--width", type=int, help="new width in pixels")
    size.add_argument("--rescale", type=float, help="scale factor of width and height")
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("resize_colmap_cameras.py", "camera resizing (issue 6)")
