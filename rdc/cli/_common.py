"""Pieces shared by the scripts' parsers."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path

from rdc.option_rules import CheckedParser, Rule, output_file

VERBOSITY_RULES: dict[str, Rule] = {"log": output_file()}
"""The rules of the options `add_verbosity` adds."""


def parser(description: str, rules: Mapping[str, Rule] | None = None) -> CheckedParser:
    """A script's parser, checking `rules` (`{dest: rule}`, `rdc.option_rules`) and those of
    `--log` once it has parsed."""
    return CheckedParser(
        description=description,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        rules={**VERBOSITY_RULES, **(rules or {})},
    )


def add_verbosity(p: argparse.ArgumentParser, *, log_file: bool = True) -> None:
    """`-v`/`-vv`, `-q` (stored together as `verbose`: -1 for `-q`) and, unless the command
    gives `--log` a meaning of its own (`log_file=False`), `--log`."""
    terminal = p.add_mutually_exclusive_group()
    terminal.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="progress by default, -v for details, -vv for everything",
    )
    terminal.add_argument(
        "-q",
        "--quiet",
        dest="verbose",
        action="store_const",
        const=-1,
        help="warnings and errors only",
    )
    if log_file:
        p.add_argument("--log", type=Path, default=None, metavar="FILE", help="log everything here")
