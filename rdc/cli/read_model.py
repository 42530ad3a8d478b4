"""`read_model.py`: print what a COLMAP model holds (its cameras, images, points, means).

The original ships COLMAP's `read_model.py`, whose command line (`MODEL FORMAT`,
positional) prints a model's numbers of cameras, images and points and, with
`--output_model`, writes it again (`--output_format`). This one prints a summary
(`rdc.sfm.model_summary`) of a binary or text model, its format found from its files,
takes the model as `--input_model` or as the original's positional arguments, and
writes it again as the original's does.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.formats.colmap_model import ModelFormat, model_format, read_model, write_model
from rdc.logs import setup_logging
from rdc.option_rules import Both, ExistingFolder, Rule, count, output_folder

RULES: dict[str, Rule] = {
    "input_model": ExistingFolder(),
    "model": ExistingFolder(),
    "output_model": Both(output_folder(outside="input_model"), output_folder(outside="model")),
    "max_images": count(0),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""

FORMATS: dict[str, ModelFormat] = {".bin": "bin", ".txt": "txt", "bin": "bin", "txt": "txt"}
"""The formats' names: the original's `.bin`, `.txt`, or without the dot."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Print a summary of a COLMAP model: its cameras, images (registered, observations), "
        "3D points, mean track length, mean observations per image and reprojection error.",
        RULES,
    )
    p.add_argument(
        "model", nargs="?", type=Path, metavar="MODEL", help="the original's form of --input_model"
    )
    p.add_argument(
        "format", nargs="?", choices=list(FORMATS), help="the original's form of --input_format"
    )
    p.add_argument(
        "--input_model",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder of the model (cameras, images, points3D as .bin or .txt files)",
    )
    p.add_argument(
        "--input_format",
        choices=list(FORMATS),
        default=None,
        help="the model's format, checked against its files (which tell it when left out)",
    )
    p.add_argument(
        "--output_model",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write the model into this folder",
    )
    p.add_argument(
        "--output_format",
        choices=list(FORMATS),
        default=".txt",
        help="format of --output_model, as the original's",
    )
    p.add_argument(
        "--max_images",
        type=int,
        default=0,
        metavar="N",
        help="also list the first N images (by id): name, camera id, centre",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.sfm.model_summary import summarize

    folder = args.input_model if args.input_model is not None else args.model
    if folder is None or (args.model is not None and args.input_model is not None):
        p.error("give the model once: --input_model DIR (or the original's MODEL argument)")
    if args.format is not None and args.input_format is not None:
        p.error("give the format once: --input_format (or the original's FORMAT argument)")
    given = args.input_format if args.input_format is not None else args.format
    found = model_format(folder)
    if given is not None and found is not None and FORMATS[given] != found:
        raise RdcError(
            f"the format given is {given} but this model's files are .{found}",
            path=folder,
            fix=f"leave the format out, or give .{found}",
        )
    rec = read_model(folder)
    print(f"COLMAP model {folder} ({'binary' if found == 'bin' else 'text'})")
    for line in summarize(rec, args.max_images).lines():
        print(line)
    if args.output_model is not None:
        write_model(rec, args.output_model, FORMATS[args.output_format])
        print(f"written to {args.output_model}")
    return 0
