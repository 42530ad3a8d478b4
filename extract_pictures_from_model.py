#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.extract_pictures_from_model`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.extract_pictures_from_model import main

if __name__ == "__main__":
    run(main)
