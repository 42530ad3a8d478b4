#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.align_scans`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.align_scans import main

if __name__ == "__main__":
    run(main)
