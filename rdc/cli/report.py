"""`python -m rdc.cli.report`: the report of an existing run (see `rdc.report`)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run
from rdc.cli._common import add_verbosity
from rdc.errors import RdcError
from rdc.layout import Layout
from rdc.logs import setup_logging


def build_parser() -> argparse.ArgumentParser:
    """The report's command line."""
    parser = argparse.ArgumentParser(
        prog="python -m rdc.cli.report",
        description="Write the HTML report of a pipeline run from its folders.",
    )
    parser.add_argument("--workspace", type=Path, required=True, metavar="W")
    parser.add_argument("--raw_output_folder", type=Path, required=True, metavar="R")
    parser.add_argument("--converted_output_folder", type=Path, required=True, metavar="C")
    parser.add_argument(
        "--out", type=Path, default=None, metavar="DIR",
        help="folder of the report (default: C/report); index.html and its PNG files",
    )  # fmt: skip
    parser.add_argument(
        "--input_folder",
        type=Path,
        default=None,
        metavar="I",
        help="the run's input folder, to count its files",
    )
    parser.add_argument(
        "--log",
        type=Path,
        default=None,
        metavar="FILE",
        help="the run's --log file, for its warnings",
    )
    parser.add_argument(
        "--truth", type=Path, default=None, metavar="DIR",
        help="a synthetic scene's truth (DIR/truth of python -m rdc.cli.synthetic): "
        "score the dataset",
    )  # fmt: skip
    add_verbosity(parser, log_file=False)
    return parser


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    """Write the report; print where it is."""
    from rdc.report import write_report

    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    if not args.workspace.is_dir():
        raise RdcError("no such workspace", path=args.workspace, fix="give the run's --workspace")
    for path, what in ((args.log, "--log"), (args.truth, "--truth")):
        if path is not None and not path.exists():
            raise RdcError(f"{what}: no such file or folder", path=path)
    layout = Layout.from_folders(
        args.input_folder or Path(),
        args.workspace,
        args.raw_output_folder,
        args.converted_output_folder,
    )
    index = write_report(
        layout, args.out, log=args.log, truth=args.truth, input_folder=args.input_folder
    )
    print(index)
    return 0


if __name__ == "__main__":
    run(main)
