#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.main_pipeline_no_lidar`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.main_pipeline_no_lidar import main

if __name__ == "__main__":
    run(main)
