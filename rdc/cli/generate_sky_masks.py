"""`generate_sky_masks.py`: masks that keep feature extraction off the sky."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, count, output_folder

RULES: dict[str, Rule] = {
    "img_dir": ExistingFolder(),
    "colmap_img_root": ExistingFolder(),
    "mask_root": output_folder(),
    "batch_size": count(1),
    "model_path": ExistingFile(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write, for every image under --img_dir, a black-and-white mask that is black on the "
        "sky: the mask of <colmap_img_root>/rel/x.jpg is <mask_root>/rel/x.jpg.png.",
        RULES,
    )
    p.add_argument(
        "--img_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="images to mask (searched recursively)",
    )
    p.add_argument(
        "--colmap_img_root",
        type=Path,
        required=True,
        metavar="DIR",
        help="image root that mask paths are relative to",
    )
    p.add_argument(
        "--mask_root",
        type=Path,
        required=True,
        metavar="DIR",
        help="where masks are written (mirror of the image root)",
    )
    p.add_argument("-b", "--batch_size", type=int, default=8, help="images per network batch")
    p.add_argument(
        "--method",
        choices=["classical", "network"],
        default="classical",
        help="classical detector (no weights) or a segmentation network (torch)",
    )
    p.add_argument(
        "--model_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="checkpoint of the segmentation network, for --method network",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="write masks again where they already exist"
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.media.sky import find_images, generate_sky_masks

    if args.method == "network" and args.model_path is None:
        raise RdcError("--method network needs --model_path", fix="give the checkpoint file")
    images = find_images(args.img_dir)
    masks = generate_sky_masks(
        images,
        args.colmap_img_root,
        args.mask_root,
        method=args.method,
        model_path=args.model_path,
        batch_size=args.batch_size,
        overwrite=args.overwrite,
    )
    print(f"{len(masks)} masks under {args.mask_root}")
    return 0
