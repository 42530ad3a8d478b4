"""`main_pipeline.py`: the whole pipeline, steps 1 to 11, with the lidar."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from rdc.cli import entry_point
from rdc.options import full_parser, options_from_args
from rdc.pipeline import run_pipeline


def build_parser() -> argparse.ArgumentParser:
    return full_parser()


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    options = options_from_args(build_parser().parse_args(argv))
    run_pipeline(options, lidar=True)
    return 0
