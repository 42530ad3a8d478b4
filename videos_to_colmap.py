#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.videos_to_colmap` (and `videos_to_colmap.py -h`)."""

from rdc.cli import run
from rdc.cli.videos_to_colmap import main

if __name__ == "__main__":
    run(main)
