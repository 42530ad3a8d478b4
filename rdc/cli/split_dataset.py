"""`split_dataset.py`: SfmLearner-style training folders of frames that move enough.

See `rdc.dataset.split` for what is written.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import (
    ExistingFile,
    ExistingFolder,
    Number,
    Rule,
    count,
    fraction,
    non_negative,
    output_folder,
)

RULES: dict[str, Rule] = {
    "dataset_dir": ExistingFolder(),
    "output_dir": output_folder(),
    "scenes_list": ExistingFile(),
    "min_displacement": non_negative(),
    "max_rotation": Number(above=0.0, maximum=math.pi),
    "min_num_frames": count(1),
    "train_split": fraction(),
    "seed": count(0),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Cut the training scenes into sequences of consecutive frames that move at least "
        "--min_displacement and rotate at most --max_rotation between frames.",
        RULES,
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
        help="train_folders.txt (folders relative to --dataset_dir; default: every folder "
        "of the dataset)",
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
    p.add_argument(
        "--allow_interpolated_frames",
        action="store_true",
        help="interpolated frames count as valid odometry",
    )
    p.add_argument(
        "--adapt_min_disp_to_depth",
        action="store_true",
        help="--min_displacement is the displacement at the median nearest depth of the "
        "frames (least value of each .npy); between two frames it is scaled by the nearer of "
        "their nearest depths over that median: the same parallax at any flight height",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the train/val split")
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.dataset.split import SplitOptions, split_dataset

    options = SplitOptions(
        min_displacement=args.min_displacement,
        max_rotation=args.max_rotation,
        min_num_frames=args.min_num_frames,
        train_split=args.train_split,
        allow_interpolated_frames=args.allow_interpolated_frames,
        seed=args.seed,
        adapt_min_disp_to_depth=args.adapt_min_disp_to_depth,
    )
    folders = split_dataset(args.dataset_dir, args.output_dir, args.scenes_list, options)
    print(f"wrote {len(folders)} sequences in {args.output_dir}")
    return 0
