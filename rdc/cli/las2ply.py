"""`las2ply.py`: lidar clouds (LAS/LAZ/PLY) -> centred float32 PLY files and their centroid.

    las2ply.py Input/Lidar/cloud.las --output_folder Workspace/Lidar --system epsg:2154

writes `Workspace/Lidar/cloud.ply` (system coordinates minus the centroid) and
`Workspace/Lidar/cloud_centroid.txt`. With several clouds, all share the first
LAS cloud's centroid. `--SOR K STD` and `--pointcloud_resolution M` also write
the cleaned `<stem>_filtered.ply` (the guide's step 2).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.formats.centroid import read_centroid
from rdc.lidar.las2ply import las_to_ply
from rdc.lidar.prepare import clean_cloud
from rdc.logs import setup_logging
from rdc.option_rules import Every, ExistingFile, Rule, output_folder
from rdc.options import RULES as PIPELINE_RULES

logger = logging.getLogger(__name__)


RULES: dict[str, Rule] = {
    "inputs": Every(ExistingFile()),
    "output_folder": output_folder(),
    "centroid_path": ExistingFile(),
    "SOR": PIPELINE_RULES["SOR"],
    "pointcloud_resolution": PIPELINE_RULES["pointcloud_resolution"],
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed; the
pipeline's options of the same names keep their rules."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Convert LAS/LAZ (or PLY) point clouds to float32 PLY files centred on a float64 "
        "centroid, written beside them as <name>_centroid.txt.",
        RULES,
    )
    p.add_argument("inputs", nargs="+", type=Path, metavar="INPUT", help=".las, .laz or .ply files")
    p.add_argument(
        "--output_folder",
        type=Path,
        required=True,
        metavar="DIR",
        help="where to write <name>.ply and <name>_centroid.txt",
    )
    p.add_argument(
        "--system",
        default=None,
        metavar="CRS",
        help="the pipeline's projected CRS (e.g. epsg:2154); the files' own CRS must agree. "
        "Default: the first file's CRS",
    )
    p.add_argument(
        "--centroid_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="centre on this centroid (3 numbers) instead of the first LAS cloud's mean",
    )
    p.add_argument(
        "--ignore_file_crs",
        action="store_true",
        help="take the coordinates as --system whatever CRS the files claim",
    )
    p.add_argument(
        "--SOR",
        nargs=2,
        type=float,
        default=None,
        metavar=("K", "STD"),
        help="also write <name>_filtered.ply without statistical outliers (e.g. 10 6)",
    )
    p.add_argument(
        "--pointcloud_resolution",
        type=float,
        default=None,
        metavar="M",
        help="also subsample <name>_filtered.ply to one point per voxel of this size (metres)",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    centroid = None if args.centroid_path is None else read_centroid(args.centroid_path)
    result = las_to_ply(
        args.inputs,
        args.output_folder,
        system=args.system,
        centroid=centroid,
        ignore_file_crs=args.ignore_file_crs,
    )
    for cloud in result.clouds:
        print(
            f"{cloud.source} -> {cloud.ply_path} ({cloud.point_count} points), "
            f"{cloud.centroid_path}"
        )
        if args.SOR is not None or args.pointcloud_resolution is not None:
            sor = None if args.SOR is None else (int(args.SOR[0]), float(args.SOR[1]))
            filtered = cloud.ply_path.with_name(f"{cloud.ply_path.stem}_filtered.ply")
            _, sor_result = clean_cloud(
                cloud.ply_path, filtered, sor=sor, resolution_m=args.pointcloud_resolution
            )
            removed = "" if sor_result is None else f", {sor_result.removed} outliers removed"
            print(f"{cloud.ply_path} -> {filtered}{removed}")
    return 0
