"""`extract_video_with_gps.py`: videos' frames as JPEG files with the telemetry's GPS in
their EXIF (`rdc.media.frames_with_gps`), for photogrammetry tools that read positions
from EXIF.

`--input` is a video or a folder of videos (searched recursively, `--vid_ext`). Each
video's frames go to `<output_folder>/<its folder under the input>/<stem>` (with `--fps F`,
`<stem>_<F>fps`, as the original's), with an `images.txt` listing them relative to
`--origin` (by default the input folder, or the video's folder for one video).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.logs import setup_logging
from rdc.option_rules import Rule, output_folder, positive
from rdc.options import RULES as PIPELINE_RULES
from rdc.options import add_options

logger = logging.getLogger(__name__)

SHARED = ["vid_ext", "metadata_source", "nw", "system", "ffmpeg"]
"""The pipeline's options the script takes (declared, defaults included, in `rdc.options`)."""


@dataclass(frozen=True)
class _VideoOrFolder:
    """A file or a folder that exists."""

    def problem(self, value: Any, args: argparse.Namespace) -> str | None:
        return None if Path(value).exists() else f"no such file or folder: {value}"


RULES: dict[str, Rule] = {
    "input": _VideoOrFolder(),
    "output_folder": output_folder(outside="input"),
    "origin": output_folder(),  # a folder, or a path to be one: only paths are computed
    "fps": positive(),
    **{name: PIPELINE_RULES[name] for name in SHARED if name in PIPELINE_RULES},
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Extract videos' frames as JPEG files with the telemetry's GPS position in their EXIF.",
        RULES,
    )
    p.add_argument(
        "--input",
        type=Path,
        required=True,
        metavar="PATH",
        help="a video, or a folder of videos (searched recursively)",
    )
    p.add_argument(
        "--output_folder",
        type=Path,
        required=True,
        metavar="DIR",
        help="where each video's folder of frames goes (outside the input folder)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        metavar="F",
        help="keep the first frame of every 1/F seconds; without it, every frame",
    )
    p.add_argument(
        "--origin",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder the paths of each images.txt are relative to; without it, the input "
        "folder (or the video's folder)",
    )
    add_options(
        p,
        SHARED,
        help={
            "vid_ext": "Video extensions to scrape from the input folder.",
            "system": "Projected coordinate system of the x y z of <video>_metadata.csv files "
            "(turned back into GPS positions).",
        },
    )
    add_verbosity(p)
    return p


def video_folder(root: Path, video: Path, output_folder: Path, fps: float | None) -> Path:
    """`<output_folder>/<video's folder under root>/<stem>[_<fps>fps]`."""
    name = video.stem if fps is None else f"{video.stem}_{fps:g}fps"
    return output_folder / video.parent.relative_to(root) / name


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.media.frames_with_gps import extract_video_with_gps
    from rdc.media.videos import find_videos

    source: Path = args.input
    if source.is_file():
        root, videos = source.parent, [source]
    else:
        root = source
        videos = [found.path for found in find_videos(source, args.vid_ext)]
        if not videos:
            raise RdcError(
                f"no video ({', '.join(args.vid_ext)}) in this folder or below it",
                path=source,
                fix="give a video or a folder of videos, or their extensions with --vid_ext",
            )
        logger.info("%d videos under %s", len(videos), source)
    origin = args.origin if args.origin is not None else root
    for video in videos:
        result = extract_video_with_gps(
            video,
            video_folder(root, video, args.output_folder, args.fps),
            origin=origin,
            fps=args.fps,
            metadata_source=str(args.metadata_source),
            system=args.system,
            nw=args.nw,
            ffmpeg=args.ffmpeg,
        )
        print(
            f"{video}: {len(result.images)} frames in {result.folder}, "
            f"{result.with_gps} with a GPS position"
        )
    return 0
