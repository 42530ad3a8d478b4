#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.picture_localization`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.picture_localization import main

if __name__ == "__main__":
    run(main)
