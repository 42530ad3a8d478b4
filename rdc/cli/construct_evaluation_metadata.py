"""`construct_evaluation_metadata.py`: choose the evaluation frames of a dataset."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Select at most --max_num_samples test frames from the dataset, keeping a share of the "
        "folders for training; writes test_files.txt, train_folders.txt and fpv.txt."
    )
    p.add_argument(
        "--dataset_dir", type=Path, required=True, metavar="DIR", help="the converted dataset"
    )
    p.add_argument("--max_num_samples", type=int, default=500, help="most test frames")
    p.add_argument(
        "--split", type=float, default=0.9, help="share of folders kept as training folders"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--min_shift",
        type=int,
        default=0,
        help="frames with valid odometry needed before a test frame",
    )
    p.add_argument(
        "--allow_interpolated_frames",
        action="store_true",
        help="interpolated frames count as valid odometry (never as depth)",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("construct_evaluation_metadata.py", "the evaluation list (issue 8)")
