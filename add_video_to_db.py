#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.add_video_to_db` (and `add_video_to_db.py -h`)."""

from rdc.cli import run
from rdc.cli.add_video_to_db import main

if __name__ == "__main__":
    run(main)
