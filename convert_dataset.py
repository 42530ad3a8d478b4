#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.convert_dataset`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.convert_dataset import main

if __name__ == "__main__":
    run(main)
