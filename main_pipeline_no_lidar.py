#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.main_pipeline_no_lidar` (and `main_pipeline_no_lidar.py -h`)."""

from rdc.cli import run
from rdc.cli.main_pipeline_no_lidar import main

if __name__ == "__main__":
    run(main)
