"""`main_pipeline_no_lidar.py`: the pipeline with the reconstruction's own cloud as ground truth."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from rdc.cli import entry_point
from rdc.options import no_lidar_parser, options_from_args
from rdc.pipelines.main import run_pipeline


def build_parser() -> argparse.ArgumentParser:
    return no_lidar_parser()


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    options = options_from_args(build_parser().parse_args(argv))
    run_pipeline(options, lidar=False)
    return 0
