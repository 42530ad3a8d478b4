"""`python -m rdc.cli.synthetic_model_errors --truth DIR/truth --model MODEL`: the camera
errors of a world-frame COLMAP model against a synthetic scene's truth
(`rdc.synthetic.model_errors`), printed as one JSON object."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rdc.cli.synthetic_model_errors",
        description="Camera errors of a world-frame COLMAP model against a synthetic truth.",
    )
    parser.add_argument("--truth", type=Path, required=True, help="DIR/truth of the scene")
    parser.add_argument("--model", type=Path, required=True, help="the COLMAP model folder")
    return parser


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from rdc.synthetic.model_errors import model_errors

    sys.stdout.write(json.dumps(model_errors(args.truth, args.model), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    run(main)
