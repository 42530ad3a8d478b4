#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.main_pipeline` (and `main_pipeline.py -h`)."""

from rdc.cli import run
from rdc.cli.main_pipeline import main

if __name__ == "__main__":
    run(main)
