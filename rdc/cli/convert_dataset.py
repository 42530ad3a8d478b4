"""`convert_dataset.py`: raw ground truth -> the KITTI-like dataset and its visualization.

One video (or individual-picture folder) per call, as in the original's guide (step 16).
The video's folder is placed in `--dataset_output_dir` like its frames are in the image
root: frames at `Videos/<WxH>/<stem>/` go to `<dataset_output_dir>/<WxH>/<stem>/`, and
the visualization to `<video_output_dir>/<WxH>/<stem>.mp4` (`--video`) or to PNGs in
`<video_output_dir>/<WxH>/<stem>/`. See `rdc.dataset.convert` for the formats.

The original's flags: `--visualize` writes the visualization (PNGs; `--video` an mp4),
into `--video_output_dir` or, without it, the `visualization` folder beside
`--dataset_output_dir` (`Converted_output/visualization`); `--compressed` takes only
gzip-compressed raw maps (`<frame file name>.gz`) and refuses an uncompressed one;
`-j` is `--threads`; `--interpolated_frames_path` is `--interpolated_frames_list`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, ExistingFolder, Rule, count, output_folder

RULES: dict[str, Rule] = {
    "depth_dir": ExistingFolder(),
    "images_root_folder": ExistingFolder(),
    "occ_dir": ExistingFolder(),
    "metadata_path": ExistingFile(),
    "reg_matrix": ExistingFile(),
    "dataset_output_dir": output_folder(),
    "video_output_dir": output_folder(),
    "interpolated_frames_list": ExistingFile(),
    "final_model": ExistingFolder(),
    "downscale": count(1),
    "threads": count(1),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Convert one video's raw depth maps into the dataset (resized images, .npy depth, "
        "intrinsics, KITTI poses, metadata) and a 4-panel visualization.",
        RULES,
    )
    p.add_argument(
        "--depth_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="raw ground-truth depth of the video (Raw_output/ground_truth_depth/<video>): "
        "<frame file name>.gz, float32 at the final model's camera resolution",
    )
    p.add_argument(
        "--images_root_folder",
        type=Path,
        required=True,
        metavar="DIR",
        help="image root holding the video's frames (Raw_output/COLMAP_img_root)",
    )
    p.add_argument(
        "--occ_dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="raw occlusion depth of the video (Raw_output/occlusion_depth/<video>): shown "
        "in the visualization, and used to empty depth pixels whose block a nearer occluder "
        "covers but no lidar point of it reached",
    )
    p.add_argument(
        "--no_occlusion_check",
        action="store_true",
        help="keep every block minimum, even where --occ_dir shows a nearer surface",
    )
    p.add_argument(
        "--metadata_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="the video's metadata.csv (image_path, frame, time); without it (individual "
        "pictures) the frames are the final model's images",
    )
    p.add_argument(
        "--reg_matrix",
        type=Path,
        default=None,
        metavar="FILE",
        help="matrix_thorough.txt, whose scale makes the poses metric (none: scale 1)",
    )
    p.add_argument(
        "--dataset_output_dir",
        type=Path,
        required=True,
        metavar="DIR",
        help="dataset root (Converted_output/dataset): the video goes to <WxH>/<stem>/ in it",
    )
    p.add_argument(
        "--video_output_dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="visualization root (Converted_output/visualization); none: no visualization",
    )
    p.add_argument(
        "--interpolated_frames_list",
        "--interpolated_frames_path",
        dest="interpolated_frames_list",
        type=Path,
        default=None,
        metavar="FILE",
        help="frames whose pose was interpolated (image paths, one a line): they get a pose "
        "but no .npy; --interpolated_frames_path is the original's name",
    )
    p.add_argument(
        "--final_model",
        type=Path,
        required=True,
        metavar="DIR",
        help="the video's final model (cameras and poses)",
    )
    p.add_argument(
        "--visualize",
        action="store_true",
        help="write the 4-panel visualization (one PNG per frame; --video: one mp4) into "
        "--video_output_dir, or without it into the visualization folder beside "
        "--dataset_output_dir (Converted_output/visualization); --video_output_dir alone "
        "also writes it",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="encode the visualization as one mp4 (otherwise one PNG per frame); implies "
        "--visualize",
    )
    p.add_argument(
        "--compressed",
        action="store_true",
        help="the raw depth maps are gzip-compressed (<frame file name>.gz, GroundTruthCreator's "
        "--compress_depth_maps): only those are read, an uncompressed map is refused; "
        "without it either form is read",
    )
    p.add_argument("--downscale", type=int, default=1, help="integer downscale factor")
    p.add_argument(
        "-j",
        "--threads",
        type=int,
        default=min(8, os.cpu_count() or 1),
        help="frames processed in parallel",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.dataset.convert import ConversionOptions, VideoSources, convert_into_dataset

    visualization_root = args.video_output_dir
    if visualization_root is None and (args.visualize or args.video):
        visualization_root = args.dataset_output_dir.parent / "visualization"
        if visualization_root.resolve() == args.dataset_output_dir.resolve():
            raise RdcError(
                "--visualize without --video_output_dir would write into the dataset",
                path=args.dataset_output_dir,
                fix="give --video_output_dir the visualization root",
            )
    sources = VideoSources(
        final_model=args.final_model,
        depth_dir=args.depth_dir,
        images_root=args.images_root_folder,
        metadata_path=args.metadata_path,
        occlusion_dir=args.occ_dir,
        interpolated_frames_list=args.interpolated_frames_list,
        registration_matrix=args.reg_matrix,
    )
    options = ConversionOptions(
        downscale=args.downscale,
        threads=args.threads,
        video=args.video,
        occlusion_check=not args.no_occlusion_check,
        compressed=args.compressed,
    )
    result = convert_into_dataset(sources, args.dataset_output_dir, visualization_root, options)
    print(
        f"{result.dataset_folder}: {result.frames} frames, {result.registered} localized, "
        f"{result.interpolated} interpolated, {result.depth_maps} depth maps"
        + (f"; visualization {result.visualization}" if result.visualization else "")
    )
    return 0
