"""`picture_localization.py`: add new pictures to a finished workspace, with their ground truth."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from rdc.cli import entry_point
from rdc.cli._common import not_built
from rdc.options import new_images_parser, options_from_args


def build_parser() -> argparse.ArgumentParser:
    return new_images_parser()


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    options_from_args(build_parser().parse_args(argv))
    raise not_built("picture_localization.py", "adding pictures to a workspace (issue 9)")
