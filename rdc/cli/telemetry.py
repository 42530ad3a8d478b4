"""`python -m rdc.cli.telemetry SOURCE --out OUT.csv`: a video's, an SRT file's or a
Parrot record's telemetry as a CSV, one row per record or cue."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, output_file

RULES: dict[str, Rule] = {"source": ExistingFile(), "out": output_file()}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    from rdc.media.telemetry.sources import FORMATS, TELEMETRY_COLUMNS

    p = parser(
        "Write the telemetry of a drone video (its Parrot metadata track, else the DJI SRT "
        "file beside it), of an SRT file, or of one raw Parrot metadata record, as a CSV "
        "with one row per record or cue: " + ", ".join(TELEMETRY_COLUMNS) + " (empty where "
        "the source does not say).",
        RULES,
    )
    p.prog = "python -m rdc.cli.telemetry"
    p.add_argument("source", type=Path, metavar="SOURCE", help="a video, an SRT file or a record")
    p.add_argument("--out", type=Path, required=True, metavar="OUT.csv", help="the CSV to write")
    p.add_argument(
        "--format",
        choices=FORMATS,
        default="auto",
        help="what SOURCE is: auto (from its extension), parrot-mp4 (a video), parrot-record "
        "(the raw bytes of one metadata sample) or srt",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.fsutil import atomic_path
    from rdc.media.telemetry.sources import read_source, telemetry_table

    telemetry, size = read_source(args.source, args.format)
    table = telemetry_table(telemetry, size)
    with atomic_path(args.out) as tmp:
        table.to_csv(tmp, index=False, float_format="%.10g", na_rep="")
    valid = int(table["location_valid"].sum())
    oriented = int(table["frame_quat_w"].notna().sum())
    print(
        f"{telemetry.label}: {len(table)} rows, {valid} with a position, "
        f"{oriented} with an orientation -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    run(main)
