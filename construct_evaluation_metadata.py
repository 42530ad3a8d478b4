#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.construct_evaluation_metadata` (and `construct_evaluation_metadata.py -h`)."""

from rdc.cli import run
from rdc.cli.construct_evaluation_metadata import main

if __name__ == "__main__":
    run(main)
