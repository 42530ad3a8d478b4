#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.extract_video_from_model` (and `extract_video_from_model.py -h`)."""

from rdc.cli import run
from rdc.cli.extract_video_from_model import main

if __name__ == "__main__":
    run(main)
