"""`dxf_to_ply.py`: a DXF wireframe (and the faces it holds) -> a triangle mesh PLY, minus
the centroid (`rdc.lidar.dxf_mesh`): every three edges closing a triangle make a face.

    dxf_to_ply.py --dxf model.dxf --centroid_path Workspace/Lidar/cloud_centroid.txt

writes `model.ply` (or `--output`), rdc's binary PLY mesh (`rdc.formats.mesh`). Needs the
`dxf` extra (ezdxf).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, output_file

RULES: dict[str, Rule] = {
    "dxf": ExistingFile(),
    "centroid_path": ExistingFile(),
    "output": output_file(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Convert a DXF wireframe to a triangle mesh PLY: every three edges closing a "
        "triangle are a face (as are the 3DFACE, MESH and polyface entities), minus the "
        "centroid.",
        RULES,
    )
    p.add_argument(
        "--dxf", type=Path, required=True, metavar="FILE", help="the DXF file of the model"
    )
    p.add_argument(
        "--centroid_path",
        type=Path,
        default=None,
        metavar="FILE",
        help="centroid written by las2ply.py, subtracted from every vertex; without it the "
        "DXF's coordinates are kept",
    )
    p.add_argument(
        "--output",
        type=Path,
        default=None,
        metavar="FILE",
        help="the PLY mesh written; without it, the DXF's path with .ply",
    )
    add_verbosity(p)
    return p


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    from rdc.formats.centroid import read_centroid
    from rdc.formats.mesh import write_mesh
    from rdc.lidar.dxf_mesh import dxf_to_mesh

    centroid = None if args.centroid_path is None else read_centroid(args.centroid_path)
    output = args.output if args.output is not None else args.dxf.with_suffix(".ply")
    result = dxf_to_mesh(args.dxf, centroid)
    comments = [f"from {args.dxf.name}"]
    if args.centroid_path is not None:
        comments.append(f"minus the centroid of {args.centroid_path.name}")
    write_mesh(output, result.mesh, tuple(comments))
    read = ", ".join(f"{n} {kind}" for kind, n in sorted(result.entities.items()))
    print(
        f"{args.dxf} ({read}): {result.edges} edges; {len(result.mesh)} faces "
        f"({result.from_edges} from the edges, {result.from_file} from the file's faces), "
        f"{len(result.mesh.vertices)} vertices, written to {output}"
    )
    return 0
