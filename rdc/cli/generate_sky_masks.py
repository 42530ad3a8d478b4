"""`generate_sky_masks.py`: masks that keep feature extraction off the sky."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write, for every image under --img_dir, a black-and-white mask that is black on the "
        "sky: the mask of <colmap_img_root>/rel/x.jpg is <mask_root>/rel/x.jpg.png."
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
    p.add_argument("--batch_size", type=int, default=8, help="images per network batch")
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
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("generate_sky_masks.py", "sky masks (issue 5)")
