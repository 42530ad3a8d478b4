"""`split_dataset.py`: SfmLearner-style training folders of frames that move enough."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Cut the training scenes into sequences of consecutive frames that move at least "
        "--min_displacement and rotate at most --max_rotation between frames."
    )
    p.add_argument(
        "--dataset_dir", type=Path, required=True, metavar="DIR", help="the converted dataset"
    )
    p.add_argument(
        "--output_dir", type=Path, required=True, metavar="DIR", help="training folder to write"
    )
    p.add_argument(
        "--scenes_list",
        type=Path,
        default=None,
        metavar="FILE",
        help="train_folders.txt (default: every folder of the dataset)",
    )
    p.add_argument(
        "--min_displacement",
        type=float,
        default=0.0,
        help="least camera displacement between kept frames (metres)",
    )
    p.add_argument(
        "--max_rotation",
        type=float,
        default=1.0,
        help="most rotation between consecutive kept frames (radians)",
    )
    p.add_argument("--min_num_frames", type=int, default=5, help="shortest sequence kept")
    p.add_argument(
        "--train_split",
        type=float,
        default=0.9,
        help="share of sequences in train.txt (the rest in val.txt)",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("split_dataset.py", "the training split (issue 8)")
