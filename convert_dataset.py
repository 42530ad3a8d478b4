#!/usr/bin/env python3
"""Thin entry point: see `rdc.cli.convert_dataset` (and `convert_dataset.py -h`)."""

from rdc.cli import run
from rdc.cli.convert_dataset import main

if __name__ == "__main__":
    run(main)
