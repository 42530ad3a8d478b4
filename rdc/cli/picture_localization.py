"""`picture_localization.py`: add new pictures to a finished workspace, with their ground truth."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from rdc.cli import entry_point
from rdc.options import new_images_parser, options_from_args
from rdc.pipelines.pictures import run_picture_localization


def build_parser() -> argparse.ArgumentParser:
    return new_images_parser()


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    run_picture_localization(options_from_args(build_parser().parse_args(argv)))
    return 0
