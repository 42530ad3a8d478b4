"""`python -m rdc.cli.synthetic --preset tiny --seed 0 --out DIR [--preview DIR]`."""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point, run
from rdc.cli._common import add_verbosity
from rdc.logs import setup_logging
from rdc.option_rules import CheckedParser, Number, Rule
from rdc.synthetic.capture import CAPTURES, Capture
from rdc.synthetic.presets import PRESETS

logger = logging.getLogger("rdc.synthetic")

RULES: dict[str, Rule] = {
    "readout_s": Number(minimum=0.0, maximum=0.1),
    "exposure_s": Number(minimum=0.0, maximum=0.1),
    "exposure_drift": Number(minimum=0.0, maximum=0.5),
    "white_balance_drift": Number(minimum=0.0, maximum=0.5),
    "telemetry_offset_s": Number(minimum=-5.0, maximum=5.0),
    "altitude_bias_m": Number(minimum=-100.0, maximum=100.0),
}
"""What the capture options' values may be (`rdc.option_rules`), checked when parsed (the
bounds of `rdc.synthetic.capture.Capture`; a readout or an exposure longer than a frame is
refused when the scene's frame rate is known)."""

CAPTURE_OPTIONS = (
    "readout_s",
    "exposure_s",
    "exposure_drift",
    "white_balance_drift",
    "telemetry_offset_s",
    "altitude_bias_m",
    "altitude_bias_video",
)
"""The options that override a field of `--capture` (`Capture`'s fields, same names)."""


def build_parser() -> argparse.ArgumentParser:
    """The command line of the generator."""
    parser = CheckedParser(
        prog="python -m rdc.cli.synthetic",
        description="Generate a synthetic scene: DIR/Input (lidar, pictures, videos with "
        "metadata) and DIR/truth (poses and depth of every video frame).",
        rules=RULES,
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
        choices=("csv", "parrot", "gopro", "srt", "mixed"),
        default="csv",
        help="how the videos' GPS and attitude are written: csv (<stem>_metadata.csv), parrot "
        "(a Parrot metadata track of v3 records in each MP4), gopro (a GoPro GPMF track of "
        "GPS5 samples in each MP4, positions only), srt (a DJI per-frame SRT "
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
    add_capture_options(parser)
    add_verbosity(parser)
    return parser


def add_capture_options(parser: argparse.ArgumentParser) -> None:
    """`--capture` and the options that override its fields (docs/synthetic.md, "Real
    captures")."""
    group = parser.add_argument_group(
        "Capture", "how the videos are captured: the ideal camera, or a real one's effects"
    )
    group.add_argument(
        "--capture",
        choices=sorted(CAPTURES),
        default="ideal",
        help="ideal (the default: every row at the frame's time, no blur, constant exposure, "
        "exact telemetry clock and altitude) or real (a DJI-class 4K drone's: 30 ms "
        "rolling-shutter readout, 1/100 s exposure, +-18 %% exposure and +-3 %% white-balance "
        "drift, telemetry 0.12-0.20 s late, 4 m altitude bias on one video); the options "
        "below override one effect",
    )
    group.add_argument(
        "--readout_s",
        type=float,
        default=None,
        metavar="S",
        help="rolling-shutter readout time, top row to bottom row, seconds (0: global shutter)",
    )
    group.add_argument(
        "--exposure_s",
        type=float,
        default=None,
        metavar="S",
        help="exposure time, seconds: motion blur over it (0: none)",
    )
    group.add_argument(
        "--exposure_drift",
        type=float,
        default=None,
        metavar="A",
        help="amplitude of the slow exposure gain drift (0.18: within +-18 %%)",
    )
    group.add_argument(
        "--white_balance_drift",
        type=float,
        default=None,
        metavar="A",
        help="amplitude of the slow red and blue gain drift against green",
    )
    group.add_argument(
        "--telemetry_offset_s",
        type=float,
        default=None,
        metavar="S",
        help="the telemetry's clock this late on the video's (every video; the telemetry of a "
        "frame holds the state S seconds after it)",
    )
    group.add_argument(
        "--altitude_bias_m",
        type=float,
        default=None,
        metavar="M",
        help="added to the telemetry altitude of one video (metres)",
    )
    group.add_argument(
        "--altitude_bias_video",
        default=None,
        metavar="STEM",
        help="the video whose altitude is biased (default: the first with telemetry)",
    )


def capture_from_args(args: argparse.Namespace) -> Capture:
    """The `Capture` of `--capture` with the overrides given."""
    return CAPTURES[args.capture].with_overrides(
        **{name: getattr(args, name) for name in CAPTURE_OPTIONS}
    )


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
        capture=capture_from_args(args),
    )
    if args.preview is not None:
        write_preview(out, args.preview)
    print(
        f"{args.preset} scene (seed {args.seed}) in {out} ({time.perf_counter() - started:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    run(main)
