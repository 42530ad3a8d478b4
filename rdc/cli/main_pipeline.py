"""`main_pipeline.py`: the whole pipeline, steps 1 to 11, with the lidar (or the demo)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.option_rules import count, output_folder
from rdc.options import full_parser, options_from_args
from rdc.pipelines.main import run_pipeline


def build_parser() -> argparse.ArgumentParser:
    parser = full_parser()
    parser.rules["demo"] = output_folder()
    parser.rules["demo_seed"] = count(minimum=0)
    demo = parser.add_argument_group("Demo")
    demo.add_argument(
        "--demo",
        type=Path,
        default=None,
        metavar="DIR",
        help="Generate a synthetic scene in DIR, run the whole pipeline on it (folders in DIR; "
        "--input_folder and the output folders are ignored), then print its scores against "
        "the scene's truth. Run again, it resumes.",
    )
    demo.add_argument(
        "--demo_preset",
        choices=("tiny", "small"),
        default="small",
        help="Scene of the demo: small (5 videos) or tiny (2 videos, a few times faster); how "
        "long each takes: BENCHMARKS.md, the whole pipeline on the tiny and small scenes.",
    )
    demo.add_argument(
        "--demo_seed",
        type=int,
        default=0,
        metavar="N",
        help="Seed of the demo's scene: another seed, another layout, trajectories and noise.",
    )
    demo.add_argument(
        "--demo_telemetry",
        choices=("csv", "parrot", "gopro", "srt", "mixed"),
        default="csv",
        help="How the demo's videos carry their GPS and attitude: metadata CSVs, Parrot metadata "
        "tracks, GoPro GPMF tracks or DJI SRT sidecars (both positions only), or a mix "
        "(`python -m rdc.cli.synthetic --telemetry`).",
    )
    demo.add_argument(
        "--demo_capture",
        choices=("ideal", "real"),
        default="ideal",
        help="How the demo's videos are captured: ideal, or as a real drone does (rolling "
        "shutter, motion blur, exposure and white-balance drift, telemetry clock offset, "
        "altitude bias; `python -m rdc.cli.synthetic --capture`, docs/synthetic.md).",
    )
    return parser


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    options = options_from_args(args)
    if args.demo is not None and not options.show_steps:
        from rdc.demo import run_demo

        run_demo(
            args.demo,
            options,
            preset=args.demo_preset,
            seed=args.demo_seed,
            telemetry=args.demo_telemetry,
            capture=args.demo_capture,
        )
        return 0
    run_pipeline(options, lidar=True)
    return 0
