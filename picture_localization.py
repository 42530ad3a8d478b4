#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.picture_localization` (and `picture_localization.py -h`)."""

from rdc.cli import run
from rdc.cli.picture_localization import main

if __name__ == "__main__":
    run(main)
