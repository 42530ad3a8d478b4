#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.videos_to_colmap`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.videos_to_colmap import main

if __name__ == "__main__":
    run(main)
