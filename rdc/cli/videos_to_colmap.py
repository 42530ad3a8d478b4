"""`videos_to_colmap.py`: video frames, metadata, optimal sampling and the COLMAP database."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, output_file, output_folder
from rdc.options import RULES as PIPELINE_RULES
from rdc.options import add_options, options_from_args
from rdc.step_options import VideosStepOptions

logger = logging.getLogger(__name__)


SHARED = [
    "system",
    "vid_ext",
    "pic_ext",
    "nw",
    "metadata_source",
    "ffmpeg",
    "lowfps",
    "total_frames",
    "max_sequence_length",
    "num_neighbours",
    "orientation_weight",
    "resolution_weight",
    "save_space",
    "include_lowfps_thorough",
    "generic_model",
    "full_metadata",
]
"""The pipeline's options the script takes: declared, defaults included, in `rdc.options`
(`--lowfps` is `--fps` here, the original's name)."""

RULES: dict[str, Rule] = {
    "video_folder": ExistingFolder(),
    "centroid_path": ExistingFile(),
    "colmap_img_root": output_folder(),
    "thorough_db": output_file(),
    "mask_root": output_folder(),
    **{name: PIPELINE_RULES[name] for name in SHARED if name in PIPELINE_RULES},
    "full_metadata": output_file(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed; the
pipeline's options keep their rules (but `--full_metadata`, which needs no input folder)."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Take all the videos of a folder, extract their metadata and frames, select an optimal "
        "subset for the thorough photogrammetry and fill the COLMAP database.",
        RULES,
    )
    p.add_argument(
        "--video_folder",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder of the videos (searched recursively)",
    )
    p.add_argument(
        "--centroid_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="centroid written by las2ply.py",
    )
    p.add_argument(
        "--colmap_img_root",
        type=Path,
        required=True,
        metavar="DIR",
        help="image root of every COLMAP call",
    )
    p.add_argument(
        "--thorough_db",
        type=Path,
        required=True,
        metavar="FILE",
        help="database of the thorough photogrammetry",
    )
    p.add_argument(
        "--output_format",
        default="bin",
        choices=["bin", "txt"],
        help="format of the inspection model written at <colmap_img_root>/Videos",
    )
    p.add_argument(
        "--mask_root",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write classical sky masks of the extracted frames under this mask root",
    )
    add_options(
        p,
        SHARED,
        flags={"lowfps": ("--fps",)},
        metavar={"lowfps": "FPS"},
        help={
            "vid_ext": "Video extensions to scrape from the video folder.",
            "pic_ext": "Extensions of the pictures already in the image root.",
            "save_space": "Extract only the sampled and low-fps frames.",
            "full_metadata": "Also write every video's metadata in this one CSV.",
        },
    )
    add_verbosity(p)
    return p


def _centroid_provider(path: Path | None) -> Callable[[np.ndarray | None], np.ndarray | None]:
    """The file's centroid; without one, the first valid GPS position (the original's rule)."""
    from rdc.formats.centroid import read_centroid

    fixed = read_centroid(path) if path is not None else None

    def provide(first: np.ndarray | None) -> np.ndarray | None:
        if fixed is not None:
            return fixed
        if first is not None:
            logger.info(
                "no --centroid_path: the first valid GPS position %s is the centroid",
                np.array2string(first, precision=3),
            )
        return first

    return provide


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.media.videos import videos_to_colmap

    options = VideosStepOptions.of(options_from_args(args))
    result = videos_to_colmap(
        args.video_folder,
        args.colmap_img_root,
        args.thorough_db,
        options,
        _centroid_provider(args.centroid_path),
        no_groundtruth=args.video_folder / "no_groundtruth",
        mask_root=args.mask_root,
        output_format=args.output_format,
    )
    for video in result.videos:
        t = video.telemetry
        print(
            f"{video.source.path.name}: telemetry {t.get('source')}"
            + (f" ({Path(str(t['file'])).name})" if t.get("file") else "")
            + f", {t.get('frames_with_position')} of {len(video.table)} frames with a position, "
            f"{t.get('frames_with_orientation')} with an orientation"
        )
    print(
        f"{len(result.videos)} videos, {len(result.thorough)} frames for the thorough scan, "
        f"{len(result.georef)} georeferenced images"
    )
    return 0
