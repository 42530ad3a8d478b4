#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.generate_sky_masks` (and `generate_sky_masks.py -h`)."""

from rdc.cli import run
from rdc.cli.generate_sky_masks import main

if __name__ == "__main__":
    run(main)
