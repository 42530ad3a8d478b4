#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.main_pipeline`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.main_pipeline import main

if __name__ == "__main__":
    run(main)
