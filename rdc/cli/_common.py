"""Pieces shared by the scripts' parsers."""

from __future__ import annotations

import argparse
from pathlib import Path

from rdc.errors import NotBuiltError


def parser(description: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )


def add_verbosity(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="-v for progress, -vv for details"
    )
    p.add_argument("--log", type=Path, default=None, metavar="FILE", help="log everything here")


def not_built(script: str, stage: str) -> NotBuiltError:
    """The error a script raises while its stage is not implemented."""
    return NotBuiltError(
        f"{script}: {stage} is not built yet in this version of rdc",
        fix="see the README's list of scripts for what works today",
    )
