"""`add_video_to_model.py`: add a video's frames to a model at the poses of its telemetry.

The original's script of that name: the frames' image ids come from the COLMAP
database, their poses from the video's metadata (`rdc.media.add_to_model`), no points.
The original asks which camera the frames use (`input()`); this one takes `--camera_id`,
by default the camera the database gives the frames.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.formats.colmap_model import ModelFormat, read_model, write_model
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, count, output_folder
from rdc.options import default_of

RULES: dict[str, Rule] = {
    "video_list": ExistingFile(),
    "metadata": ExistingFile(),
    "database": ExistingFile(),
    "input_model": ExistingFolder(),
    "output_model": output_folder(outside="input_model"),
    "centroid_path": ExistingFile(),
    "camera_id": count(1),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""

FORMATS: dict[str, ModelFormat] = {".bin": "bin", ".txt": "txt", "bin": "bin", "txt": "txt"}
"""`--output_format`'s values (`.bin`, `.txt`, or without the dot)."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Add a video's frames to a COLMAP model with the poses of their telemetry (metadata) "
        "and their image ids in the database; the model is written without points.",
        RULES,
    )
    p.add_argument(
        "--video_list",
        type=Path,
        default=None,
        metavar="FILE",
        help="the frames to add, one image path a line, relative to the image root (default: "
        "every frame of the metadata with a position and an orientation)",
    )
    p.add_argument(
        "--metadata",
        type=Path,
        required=True,
        metavar="CSV",
        help="the video's metadata.csv (COLMAP_img_root/Videos/<W>x<H>/<stem>/metadata.csv)",
    )
    p.add_argument(
        "--database",
        type=Path,
        required=True,
        metavar="DB",
        help="the COLMAP database that gives the frames' image ids (scan_thorough.db)",
    )
    p.add_argument(
        "--input_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="the model to add the frames to (e.g. Thorough/georef; it is not changed)",
    )
    p.add_argument(
        "--output_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder of the model to write",
    )
    p.add_argument(
        "--output_format", choices=list(FORMATS), default=".bin", help="format of the written model"
    )
    p.add_argument(
        "--camera_id",
        type=int,
        default=None,
        metavar="ID",
        help="the model's camera of the frames (default: the one the database gives them)",
    )
    p.add_argument(
        "--system",
        default=default_of("system"),
        help="the projected CRS of the positions, as the original's; rdc's metadata holds "
        "projected positions already, so it is only checked",
    )
    p.add_argument(
        "--centroid_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="a centroid to subtract from the positions, for a metadata CSV in system "
        "coordinates (step 3's metadata.csv is centred already: leave it out)",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.formats.centroid import read_centroid
    from rdc.formats.crs import parse_system
    from rdc.formats.lists import read_list
    from rdc.media.add_to_model import add_video_to_model

    parse_system(args.system)
    centroid = read_centroid(args.centroid_path) if args.centroid_path is not None else None
    names = read_list(args.video_list) if args.video_list is not None else None
    rec = read_model(args.input_model)
    added = add_video_to_model(
        rec,
        args.metadata,
        args.database,
        names,
        list_path=args.video_list,
        camera_id=args.camera_id,
        centroid=centroid,
    )
    write_model(added.model, args.output_model, FORMATS[args.output_format])
    print(
        f"{len(added.added)} frames added (camera {added.camera_id}, {len(added.replaced)} "
        f"replacing the model's), {len(added.without_pose)} without telemetry left out: "
        f"{added.model.num_images()} images in {args.output_model}"
    )
    return 0
