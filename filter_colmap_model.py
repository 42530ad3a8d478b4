#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.filter_colmap_model` (and `filter_colmap_model.py -h`)."""

from rdc.cli import run
from rdc.cli.filter_colmap_model import main

if __name__ == "__main__":
    run(main)
