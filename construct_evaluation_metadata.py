#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.construct_evaluation_metadata`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.construct_evaluation_metadata import main

if __name__ == "__main__":
    run(main)
