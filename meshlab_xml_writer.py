#!/usr/bin/env python3
"""Thin entry point into `rdc.cli.meshlab_xml_writer`: run it with -h for its options."""

from rdc.cli import run
from rdc.cli.meshlab_xml_writer import main

if __name__ == "__main__":
    run(main)
