#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.add_video_to_model`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.add_video_to_model import main

if __name__ == "__main__":
    run(main)
