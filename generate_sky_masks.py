#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.generate_sky_masks`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.generate_sky_masks import main

if __name__ == "__main__":
    run(main)
