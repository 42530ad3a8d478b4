#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.edit_exif`: run it with -h for its options.

`set_gps_location` and `get_gps_location`, the original's functions, import from here as
before."""

from rdc.cli import run
from rdc.cli.edit_exif import get_gps_location, main, set_gps_location

__all__ = ["get_gps_location", "set_gps_location"]

if __name__ == "__main__":
    run(main)
