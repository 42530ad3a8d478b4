#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.las2ply`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.las2ply import main

if __name__ == "__main__":
    run(main)
