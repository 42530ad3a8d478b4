"""`filter_colmap_model.py`: smooth a video's trajectory and interpolate rejected frames."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.formats.colmap_model import check_model_file_name, read_model, write_model_file
from rdc.fsutil import write_text_atomic
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, count, non_negative, output_file, positive
from rdc.sfm.trajectory import FilterSettings
from rdc.sfm.video_model import filter_video_model, read_frames_in_time_order

logger = logging.getLogger(__name__)


RULES: dict[str, Rule] = {
    "input_images_colmap": ExistingFile(),
    "output_images_colmap": output_file(),
    "metadata": ExistingFile(),
    "interpolated_frames_list": output_file(),
    "noise_multiple": non_negative(),
    "filter_degree": count(0),
    "filter_time": positive(),
    "threshold_t": positive(),
    "threshold_q": positive(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Exclude frames with an absurd acceleration from a video's localization, interpolate "
        "them and the unlocalized frames (never extrapolating), and list the interpolated frames.",
        RULES,
    )
    p.add_argument(
        "--input_images_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="images.txt or images.bin of the video's model (its folder is read)",
    )
    p.add_argument(
        "--output_images_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="filtered images file to write (.txt or .bin)",
    )
    p.add_argument(
        "--metadata",
        "--metadata_path",
        dest="metadata",
        type=Path,
        required=True,
        metavar="FILE",
        help="the video's metadata.csv (frame times); --metadata_path is the original's name",
    )
    p.add_argument(
        "--interpolated_frames_list",
        type=Path,
        required=True,
        metavar="FILE",
        help="where to list the interpolated frames",
    )
    defaults = FilterSettings()
    p.add_argument(
        "--filter_degree",
        type=int,
        default=defaults.degree,
        help="degree of the Savitzky-Golay filter",
    )
    p.add_argument(
        "--filter_time",
        type=float,
        default=defaults.window_s,
        help="half-width of the filter's time window (seconds)",
    )
    p.add_argument(
        "--threshold_t",
        type=float,
        default=defaults.threshold_t,
        help="largest distance from the filtered trajectory (metres)",
    )
    p.add_argument(
        "--threshold_q",
        type=float,
        default=defaults.threshold_q,
        help="largest rotation from the filtered trajectory (radians)",
    )
    p.add_argument(
        "--noise_multiple",
        type=float,
        default=defaults.noise_multiple,
        help="the thresholds grow to this many times the video's median deviation from the "
        "filtered trajectory (its own localization noise), never below --threshold_t and "
        "--threshold_q; 0: the fixed thresholds alone, as the original",
    )
    p.add_argument(
        "--visualize",
        action="store_true",
        help="save plots of the trajectory next to the output, as PNG",
    )
    add_verbosity(p)
    return p  # fmt: skip


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    check_model_file_name(args.output_images_colmap, "images")
    rec = read_model(args.input_images_colmap.parent)
    metadata = read_frames_in_time_order(args.metadata)
    settings = FilterSettings(
        degree=args.filter_degree,
        window_s=args.filter_time,
        threshold_t=args.threshold_t,
        threshold_q=args.threshold_q,
        noise_multiple=args.noise_multiple or None,
    )
    filtered, report = filter_video_model(rec, metadata, settings)
    write_model_file(filtered, args.output_images_colmap, "images")
    write_text_atomic(args.interpolated_frames_list, "".join(f"{n}\n" for n in report.interpolated))
    if args.visualize:
        from rdc.sfm.plots import plot_filtered_trajectory

        plot = args.output_images_colmap.with_suffix(".png")
        plot_filtered_trajectory(rec, filtered, metadata, report, plot)
        logger.info("trajectory plot: %s", plot)
    print(
        f"{report.frames} frames, {report.registered} localized, {len(report.rejected)} rejected, "
        f"{len(report.interpolated)} interpolated"
    )
    return 0
