#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.resize_colmap_cameras`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.resize_colmap_cameras import main

if __name__ == "__main__":
    run(main)
