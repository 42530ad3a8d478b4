#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.resize_colmap_cameras` (and `resize_colmap_cameras.py -h`)."""

from rdc.cli import run
from rdc.cli.resize_colmap_cameras import main

if __name__ == "__main__":
    run(main)
