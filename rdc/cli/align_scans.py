"""`align_scans.py`: ICP alignment of a MeshLab project's clouds (ETH3D `ICPScanAligner`'s role).

    align_scans.py -i Workspace/lidar.mlp -o Workspace/lidar.mlp --number_of_scales 5

The first cloud stays where it is; the others are registered onto it (and onto
each other) by robust point-to-plane ICP, and their matrices written to `-o`.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.lidar.align_scans import align_scans
from rdc.lidar.icp import IcpOptions, RobustLoss
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, count, output_file, positive

logger = logging.getLogger(__name__)


RULES: dict[str, Rule] = {
    "input": ExistingFile(),
    "output": output_file(),
    "number_of_scales": count(1),
    "resolution": positive(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed; `--passes`
is a choice."""


def build_parser() -> argparse.ArgumentParser:
    defaults = IcpOptions()
    p = parser(
        "Refine the placement of every cloud of a MeshLab project but the first by robust, "
        "coarse-to-fine point-to-plane ICP.",
        RULES,
    )
    p.add_argument(
        "-i", "--input", type=Path, required=True, metavar="MLP", help="project to align"
    )
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="MLP", help="aligned project"
    )
    p.add_argument("--number_of_scales", type=int, default=defaults.number_of_scales)
    p.add_argument(
        "--resolution",
        type=float,
        default=None,
        metavar="M",
        help="voxel size of the finest scale (metres); default: twice the target's point spacing",
    )
    p.add_argument(
        "--loss",
        type=RobustLoss,
        choices=list(RobustLoss),
        default=defaults.loss,
        help="robust loss",
    )
    p.add_argument("--with_scale", action="store_true", help="also estimate a scale (Sim3)")
    p.add_argument(
        "--passes",
        type=int,
        choices=(1, 2),
        default=1,
        help="1: each cloud onto those before it; 2: then each onto all the others",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    options = IcpOptions(resolution_m=args.resolution, loss=args.loss, with_scale=args.with_scale)
    alignments = align_scans(
        args.input,
        args.output,
        number_of_scales=args.number_of_scales,
        options=options,
        passes=args.passes,
    )
    for alignment in alignments:
        if alignment.icp is None:
            print(f"{alignment.label}: reference, kept")
        else:
            print(
                f"{alignment.label}: residual {alignment.icp.rms_residual_m:.4f} m, "
                f"inliers {100 * alignment.icp.inlier_fraction:.1f}%"
            )
    return 0
