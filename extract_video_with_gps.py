#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.extract_video_with_gps`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.extract_video_with_gps import main

if __name__ == "__main__":
    run(main)
