"""`python -m rdc.cli.synthetic_evaluate --truth DIR/truth --dataset CONVERTED_DATASET`:
a converted dataset scored against a synthetic scene's truth (`rdc.synthetic.evaluate`),
printed as one JSON object."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run
from rdc.cli._common import add_verbosity
from rdc.logs import setup_logging


def build_parser() -> argparse.ArgumentParser:
    """The evaluator's command line."""
    parser = argparse.ArgumentParser(
        prog="python -m rdc.cli.synthetic_evaluate",
        description="Score a converted dataset against a synthetic scene's truth; print JSON.",
    )
    parser.add_argument("--truth", type=Path, required=True, help="DIR/truth of the scene")
    parser.add_argument(
        "--dataset",
        type=Path,
        required=True,
        help="converted dataset folder (holding <WxH>/<stem>/)",
    )
    parser.add_argument("--output", type=Path, default=None, help="also write the JSON here")
    add_verbosity(parser)
    return parser


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    """Print the metrics as one JSON object."""
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.synthetic.evaluate import evaluate

    text = json.dumps(evaluate(args.truth, args.dataset), indent=2)
    if args.output is not None:
        from rdc.fsutil import write_text_atomic

        write_text_atomic(args.output, text + "\n")
    sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    run(main)
