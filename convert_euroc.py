#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.convert_euroc`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.convert_euroc import main

if __name__ == "__main__":
    run(main)
