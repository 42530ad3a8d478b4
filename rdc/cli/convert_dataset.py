"""`convert_dataset.py`: raw ground truth -> the KITTI-like dataset and its visualization."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, not_built, parser


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Convert one video's raw depth maps into the dataset (resized images, .npy depth, "
        "intrinsics, KITTI poses, metadata) and a 4-panel visualization."
    )
    p.add_argument(
        "--depth_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="raw ground-truth depth of the video",
    )
    p.add_argument(
        "--images_root_folder",
        type=Path,
        required=True,
        metavar="DIR",
        help="image root holding the video's frames",
    )
    p.add_argument(
        "--occ_dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="raw occlusion depth of the video (for the visualization)",
    )
    p.add_argument(
        "--metadata_path", type=Path, required=True, metavar="FILE", help="the video's metadata.csv"
    )
    p.add_argument(
        "--reg_matrix",
        type=Path,
        default=None,
        metavar="FILE",
        help="matrix_thorough.txt, whose scale makes the poses metric",
    )
    p.add_argument(
        "--dataset_output_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="dataset folder to write",
    )
    p.add_argument(
        "--video_output_dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="visualization folder to write",
    )
    p.add_argument(
        "--interpolated_frames_list",
        type=Path,
        default=None,
        metavar="FILE",
        help="frames whose pose was interpolated",
    )
    p.add_argument(
        "--final_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="the video's final model (cameras and poses)",
    )
    p.add_argument("--video", action="store_true", help="encode the visualization as an mp4")
    p.add_argument("--downscale", type=int, default=1, help="integer downscale factor")
    p.add_argument("--threads", type=int, default=8, help="frames processed in parallel")
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    raise not_built("convert_dataset.py", "dataset conversion (issue 8)")
