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
from rdc.option_rules import (
    ExistingFile,
    ExistingFolder,
    Needs,
    Rule,
    output_file,
    output_folder,
)
from rdc.options import FIELDS
from rdc.options import RULES as PIPELINE_RULES

logger = logging.getLogger(__name__)


RULES: dict[str, Rule] = {
    "video_folder": ExistingFolder(),
    "centroid_path": ExistingFile(),
    "colmap_img_root": output_folder(),
    "thorough_db": output_file(),
    "mask_root": output_folder(),
    "full_metadata": output_file(),
    "fps": PIPELINE_RULES["lowfps"],
    "metadata_source": Needs("pdraw", "nw", "--nw"),
    **{
        name: PIPELINE_RULES[name]
        for name in (
            "nw",
            "ffmpeg",
            "total_frames",
            "max_sequence_length",
            "num_neighbours",
            "orientation_weight",
            "resolution_weight",
        )
    },
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed; the
pipeline's options of the same names keep their rules."""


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
        "--system",
        default=FIELDS["system"].default,
        help="projected coordinate system of the GPS conversion (the LAS files')",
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
        "--output_format",
        default="bin",
        choices=["bin", "txt"],
        help="format of the inspection model written at <colmap_img_root>/Videos",
    )
    p.add_argument("--vid_ext", nargs="+", default=[".mp4", ".MP4"], help="video extensions")
    p.add_argument(
        "--pic_ext",
        nargs="+",
        default=[".jpg", ".JPG", ".png", ".PNG"],
        help="extensions of pictures already in the image root",
    )
    p.add_argument(
        "--nw",
        type=Path,
        default=None,
        metavar="FILE",
        help="PDrAW native-wrapper.sh (Anafi metadata through vmeta-extract)",
    )
    p.add_argument(
        "--metadata_source",
        choices=["auto", "csv", "parrot", "srt", "pdraw", "none"],
        default="auto",
        help="where each video's telemetry comes from: auto (the first found of "
        "<video>_metadata.csv, the video's Parrot metadata track, a DJI <video>.SRT beside "
        "it, vmeta-extract with --nw), or one forced",
    )
    p.add_argument(
        "--ffmpeg",
        type=Path,
        default=None,
        metavar="EXE",
        help="ffmpeg executable; without it PyAV decodes",
    )
    p.add_argument(
        "--fps",
        type=int,
        default=1,
        help="framerate of the low-fps frames mapped with the reconstruction",
    )
    p.add_argument(
        "--total_frames", type=int, default=200, help="frames used for the thorough photogrammetry"
    )
    p.add_argument(
        "--max_sequence_length", type=int, default=1000, help="most frames in a localization chunk"
    )
    p.add_argument(
        "--num_neighbours", type=int, default=10, help="frames shared by consecutive chunks"
    )
    p.add_argument(
        "--orientation_weight",
        type=float,
        default=1.0,
        help="weight of orientation in the optimal sampling",
    )
    p.add_argument(
        "--resolution_weight",
        type=float,
        default=1.0,
        help="weight of image quality in the optimal sampling",
    )
    p.add_argument(
        "--save_space", action="store_true", help="extract only the sampled and low-fps frames"
    )
    p.add_argument(
        "--include_lowfps_thorough",
        action="store_true",
        help="use low-fps frames of videos without GPS in the thorough scan",
    )
    p.add_argument(
        "--thorough_db",
        type=Path,
        required=True,
        metavar="FILE",
        help="database of the thorough photogrammetry",
    )
    p.add_argument(
        "--generic_model", default="OPENCV", help="COLMAP camera model of videos without metadata"
    )
    p.add_argument(
        "--mask_root",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write classical sky masks of the extracted frames under this mask root",
    )
    p.add_argument(
        "--full_metadata",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write every video's metadata in this one CSV",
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
    from rdc.media.videos import VideoOptions, videos_to_colmap

    options = VideoOptions(
        system=args.system,
        total_frames=args.total_frames,
        orientation_weight=args.orientation_weight,
        resolution_weight=args.resolution_weight,
        lowfps=float(args.fps),
        max_sequence_length=args.max_sequence_length,
        num_neighbours=args.num_neighbours,
        include_lowfps_thorough=args.include_lowfps_thorough,
        generic_model=args.generic_model,
        save_space=args.save_space,
        vid_ext=tuple(args.vid_ext),
        pic_ext=tuple(args.pic_ext),
        nw=args.nw,
        metadata_source=args.metadata_source,
        ffmpeg=args.ffmpeg,
        output_format=args.output_format,
        full_metadata=args.full_metadata,
        mask_root=args.mask_root,
    )
    result = videos_to_colmap(
        args.video_folder,
        args.colmap_img_root,
        args.thorough_db,
        options,
        _centroid_provider(args.centroid_path),
        no_groundtruth=args.video_folder / "no_groundtruth",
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
