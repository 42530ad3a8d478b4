#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.split_dataset` (and `split_dataset.py -h`)."""

from rdc.cli import run
from rdc.cli.split_dataset import main

if __name__ == "__main__":
    run(main)
