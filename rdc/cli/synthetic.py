"""`python -m rdc.cli.synthetic --preset tiny --seed 0 --out DIR [--preview DIR]`."""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run
from rdc.logs import setup_logging
from rdc.synthetic.presets import PRESETS

logger = logging.getLogger("rdc.synthetic")


def build_parser() -> argparse.ArgumentParser:
    """The command line of the generator."""
    parser = argparse.ArgumentParser(
        prog="python -m rdc.cli.synthetic",
        description="Generate a synthetic scene: DIR/Input (lidar, pictures, videos with "
        "metadata) and DIR/truth (poses and depth of every video frame).",
    )
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="tiny",
        help="scene size: tiny (CI), small (demo, accuracy), medium (performance)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (same seed, same scene)")
    parser.add_argument("--out", type=Path, required=True, help="output folder DIR")
    parser.add_argument(
        "--preview",
        type=Path,
        default=None,
        help="also write PNGs of a few frames, their depth and a lidar top view here",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="rendering processes (default: the number of CPUs)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing scene or folder at --out"
    )
    parser.add_argument(
        "--telemetry",
        choices=("csv", "parrot", "srt", "mixed"),
        default="csv",
        help="how the videos' GPS and attitude are written: csv (<stem>_metadata.csv), parrot "
        "(a Parrot metadata track of v3 records in each MP4), srt (a DJI per-frame SRT "
        "sidecar, positions only), mixed (Parrot, DJI 1 Hz SRT with gimbal angles, DJI "
        "per-frame SRT and CSV in turn)",
    )
    parser.add_argument(
        "--srt_focal_convention",
        choices=("diagonal", "width"),
        default="diagonal",
        help="what a per-frame SRT's 35 mm equivalent focal_len is equivalent to: the frame's "
        "diagonal (what rdc assumes) or its width (what some drones write)",
    )
    parser.add_argument(
        "--srt_focal_error",
        type=float,
        default=0.0,
        help="a per-frame SRT's focal_len off by this share (0.05: 5 %% long), as a drone's "
        "nominal lens value is",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="progress by default, -v details, -vv everything",
    )
    parser.add_argument("--log", type=Path, default=None, help="also log everything to this file")
    return parser


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    """Generate the scene (and its preview); exit status 0 on success."""
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.synthetic.generate import generate
    from rdc.synthetic.preview import write_preview
    from rdc.synthetic.telemetry import SrtFocal

    started = time.perf_counter()
    out = generate(
        args.out,
        args.preset,
        args.seed,
        workers=args.workers,
        overwrite=args.overwrite,
        telemetry=args.telemetry,
        srt_focal=SrtFocal(args.srt_focal_convention, args.srt_focal_error),
    )
    if args.preview is not None:
        write_preview(out, args.preview)
    print(
        f"{args.preset} scene (seed {args.seed}) in {out} ({time.perf_counter() - started:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    run(main)
