"""`extract_video_from_model.py`: keep only one video's frames and cameras in a model.

`--metadata_path` keeps a video's frames (its `metadata.csv`); `--picture_list_path`, as
the original's `extract_pictures_from_model.py`, keeps the pictures of a list (one image
path a line, relative to the image root like the model's image names).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.formats.colmap_model import FORMAT_NAMES, read_model, write_model
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, output_folder
from rdc.sfm.video_model import (
    extract_pictures,
    extract_video,
    read_frames_in_time_order,
    read_picture_list,
)

RULES: dict[str, Rule] = {
    "input_model": ExistingFolder(),
    "output_model": output_folder(),
    "metadata_path": ExistingFile(),
    "picture_list_path": ExistingFile(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write a COLMAP model with only the localized frames of one video (their cameras and "
        "poses, no points).",
        RULES,
    )
    p.add_argument(
        "--input_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="model with the video's localized frames",
    )
    p.add_argument("--output_model", type=Path, required=True, metavar="DIR", help="model to write")
    frames = p.add_mutually_exclusive_group(required=True)
    frames.add_argument(
        "--metadata_path", type=Path, metavar="FILE", help="the video's metadata.csv"
    )
    frames.add_argument(
        "--picture_list_path",
        type=Path,
        metavar="FILE",
        help="instead of a video: the pictures to keep, one image path a line, relative to "
        "the image root (as the model's image names)",
    )
    p.add_argument(
        "--output_format",
        choices=list(FORMAT_NAMES),
        default="txt",
        help="format of the written model (the original's .txt and .bin too)",
    )
    add_verbosity(p)
    return p  # fmt: skip


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    rec = read_model(args.input_model)
    if args.picture_list_path is not None:
        names = read_picture_list(args.picture_list_path)
        video = extract_pictures(rec, names, args.picture_list_path)
    else:
        video = extract_video(rec, read_frames_in_time_order(args.metadata_path))
    write_model(video, args.output_model, FORMAT_NAMES[args.output_format])
    print(f"{video.num_images()} frames written to {args.output_model}")
    return 0
