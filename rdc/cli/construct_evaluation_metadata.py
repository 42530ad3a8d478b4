"""`construct_evaluation_metadata.py`: choose the evaluation frames of a dataset.

Writes `test_files.txt`, `train_folders.txt` and `fpv.txt` in `--dataset_dir`; see
`rdc.dataset.evaluation_list` for their definitions.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFolder, Rule, count, fraction

RULES: dict[str, Rule] = {
    "dataset_dir": ExistingFolder(),
    "max_num_samples": count(1),
    "split": fraction(),
    "seed": count(0),
    "min_shift": count(0),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Select at most --max_num_samples test frames from the dataset, keeping a share of the "
        "folders for training; writes test_files.txt, train_folders.txt and fpv.txt.",
        RULES,
    )
    p.add_argument(
        "--dataset_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="the converted dataset's root (Converted_output/dataset)",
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
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.dataset.evaluation_list import EvaluationListOptions, construct_evaluation_metadata

    options = EvaluationListOptions(
        max_num_samples=args.max_num_samples,
        split=args.split,
        seed=args.seed,
        min_shift=args.min_shift,
        allow_interpolated_frames=args.allow_interpolated_frames,
    )
    for path in construct_evaluation_metadata(args.dataset_dir, options):
        print(f"wrote {path}")
    return 0
