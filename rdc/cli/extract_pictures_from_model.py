"""`extract_pictures_from_model.py`: a model with only some pictures (cameras, poses, no points).

The original's script of that name: the pictures are those of a list
(`--picture_list_path`, one image path a line, relative to the image root like the
model's image names) or the `image_path` column of a CSV (`--metadata_path`: a video's
`metadata.csv`, or `pictures_metadata.csv`). It is `extract_video_from_model.py` with the
original's defaults (a text model; `.txt`/`.bin` as the original spells them); both run
`rdc.sfm.video_model.extract_pictures`.

When only one picture is found, the original adds another image of the model so that
ETH3D's GroundTruthCreator, which stops on fewer than two, can run. rdc does not: its
ground truth (`rdc.gt`) renders each image on its own, and a model should hold only
what was asked for; it warns instead.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.formats.colmap_model import FORMAT_NAMES, read_model, write_model
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, output_folder

logger = logging.getLogger(__name__)

RULES: dict[str, Rule] = {
    "input_model": ExistingFolder(),
    "output_model": output_folder(outside="input_model"),
    "metadata_path": ExistingFile(),
    "picture_list_path": ExistingFile(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write a COLMAP model with only the pictures of a list or of a metadata CSV (their "
        "cameras and poses, no points).",
        RULES,
    )
    p.add_argument(
        "--input_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="model holding the pictures (binary or text)",
    )
    p.add_argument(
        "--output_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder of the model to write (replaced when it holds one)",
    )
    p.add_argument(
        "--output_format",
        choices=list(FORMAT_NAMES),
        default=".txt",
        help="format of the written model",
    )
    pictures = p.add_mutually_exclusive_group(required=True)
    pictures.add_argument(
        "--metadata_path",
        type=Path,
        metavar="CSV",
        help="CSV with an image_path column: a video's metadata.csv "
        "(COLMAP_img_root/Videos/<W>x<H>/<stem>/metadata.csv) or pictures_metadata.csv",
    )
    pictures.add_argument(
        "--picture_list_path",
        type=Path,
        metavar="FILE",
        help="the pictures to keep, one image path a line, relative to the image root "
        "(as the model's image names)",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.media.metadata import read_video_metadata
    from rdc.sfm.video_model import extract_pictures, read_picture_list

    if args.picture_list_path is not None:
        listing = args.picture_list_path
        names = read_picture_list(listing)
    else:
        listing = args.metadata_path
        table = read_video_metadata(listing, required=("image_path",))
        names = [str(name) for name in table["image_path"].dropna()]
        if not names:
            raise RdcError(
                "no image_path in this CSV", path=listing, fix="give a CSV with a row per picture"
            )
    rec = read_model(args.input_model)
    pictures = extract_pictures(rec, names, listing)
    if pictures.num_images() == 1:
        logger.warning(
            "only one picture in the model: ETH3D's GroundTruthCreator needs two "
            "(rdc's ground truth does not)"
        )
    write_model(pictures, args.output_model, FORMAT_NAMES[args.output_format])
    print(f"{pictures.num_images()} pictures written to {args.output_model}")
    return 0
