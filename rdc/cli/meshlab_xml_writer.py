"""`meshlab_xml_writer.py`: create and edit MeshLab projects (`.mlp`), as in the original's guide.

    meshlab_xml_writer.py create --input_models a.ply b.ply --output_meshlab lidar.mlp
    meshlab_xml_writer.py add --input_models georef_dense.ply --start_index 0 \\
        --input_meshlab lidar.mlp --output_meshlab aligned.mlp
    meshlab_xml_writer.py transform --input_meshlab lidar.mlp --output_meshlab aligned.mlp \\
        --transform matrix_thorough.txt --inverse
    meshlab_xml_writer.py remove --input_meshlab aligned.mlp --output_meshlab aligned.mlp --index 0

`transform` left-multiplies every mesh's matrix by the 4x4 of `--transform`
(4 rows of 4 numbers), or by its inverse with `--inverse`. `create` and `add` take, as the
original does, `--transforms` (one matrix file for every model, or one per model: each
model's matrix in the project, identity without it) and `--labels` (one per model; default
the file names).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rdc.cli import entry_point
from rdc.cli._common import VERBOSITY_RULES, add_verbosity, parser
from rdc.errors import RdcError
from rdc.formats.meshlab import (
    add_meshes,
    create_project,
    read_project,
    read_transform,
    remove_mesh,
    transform_project,
    write_project,
)
from rdc.logs import setup_logging
from rdc.option_rules import (
    ANY_WHOLE_NUMBER,
    CheckedParser,
    Every,
    ExistingFile,
    Rule,
    count,
    named_file,
    output_file,
)

logger = logging.getLogger(__name__)

RULES: dict[str, Rule] = {
    **VERBOSITY_RULES,
    "input_models": Every(named_file()),
    "input_meshlab": ExistingFile(),
    "output_meshlab": output_file(),
    "transform": ExistingFile(),
    "transforms": Every(ExistingFile()),
    "start_index": count(0),
    "index": ANY_WHOLE_NUMBER,
}
"""What the operations' options may be (`rdc.option_rules`), checked when parsed: the models
of a project need not be there yet; `--index` counts from the end when negative."""


def build_parser() -> argparse.ArgumentParser:
    p = parser("Create or edit a MeshLab project (.mlp): clouds and the 4x4 matrix placing each.")
    common = CheckedParser(add_help=False)
    add_verbosity(common)
    sub = p.add_subparsers(dest="operation", required=True, metavar="OPERATION")
    formatter = argparse.ArgumentDefaultsHelpFormatter

    create = sub.add_parser(
        "create",
        rules=RULES,
        parents=[common],
        formatter_class=formatter,
        help="a new project of the given models, identity matrices",
    )
    create.add_argument("--input_models", nargs="+", type=Path, required=True, metavar="FILE")
    create.add_argument("--output_meshlab", type=Path, required=True, metavar="MLP")
    _add_placement(create)

    add = sub.add_parser(
        "add",
        rules=RULES,
        parents=[common],
        formatter_class=formatter,
        help="insert models into a project",
    )
    add.add_argument("--input_models", nargs="+", type=Path, required=True, metavar="FILE")
    add.add_argument("--input_meshlab", type=Path, required=True, metavar="MLP")
    add.add_argument("--output_meshlab", type=Path, required=True, metavar="MLP")
    add.add_argument(
        "--start_index",
        type=int,
        default=None,
        help="position of the first added model (0: before all); default: at the end",
    )
    _add_placement(add)

    transform = sub.add_parser(
        "transform",
        rules=RULES,
        parents=[common],
        formatter_class=formatter,
        help="left-multiply every matrix by a 4x4 transform",
    )
    transform.add_argument("--input_meshlab", type=Path, required=True, metavar="MLP")
    transform.add_argument("--output_meshlab", type=Path, required=True, metavar="MLP")
    transform.add_argument(
        "--transform", type=Path, required=True, metavar="FILE", help="4 rows of 4 numbers"
    )
    transform.add_argument("--inverse", action="store_true", help="apply the inverse transform")

    remove = sub.add_parser(
        "remove",
        rules=RULES,
        parents=[common],
        formatter_class=formatter,
        help="remove one model",
    )
    remove.add_argument("--input_meshlab", type=Path, required=True, metavar="MLP")
    remove.add_argument("--output_meshlab", type=Path, required=True, metavar="MLP")
    remove.add_argument(
        "--index",
        "--start_index",
        dest="index",
        type=int,
        default=0,
        help="0-based index of the model to remove (negative: from the end)",
    )
    return p


def _add_placement(p: argparse.ArgumentParser) -> None:
    """`--transforms` and `--labels` of `create` and `add`."""
    p.add_argument(
        "--transforms",
        nargs="+",
        type=Path,
        default=None,
        metavar="TXT",
        help="4x4 matrix files (4 rows of 4 numbers) placing the models in the project: one "
        "for every model, or one per model in their order (default: identity)",
    )
    p.add_argument(
        "--labels",
        nargs="+",
        default=None,
        metavar="LABEL",
        help="the models' names in MeshLab, one per model (default: their file names)",
    )


def _placement(args: argparse.Namespace) -> tuple[list[np.ndarray] | None, list[str] | None]:
    """The models' matrices and labels from `--transforms` and `--labels`, checked."""
    n = len(args.input_models)
    if args.labels is not None and len(args.labels) != n:
        raise RdcError(
            f"{len(args.labels)} labels for {n} models",
            fix="give one --labels value per --input_models file, or none",
        )
    if args.transforms is None:
        return None, args.labels
    if len(args.transforms) not in (1, n):
        raise RdcError(
            f"{len(args.transforms)} transform files for {n} models",
            path=args.transforms[0],
            fix="give one --transforms file for every model, or one per model",
        )
    matrices = [read_transform(t) for t in args.transforms]
    return (matrices * n if len(matrices) == 1 else matrices), args.labels


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    if args.operation == "create":
        transforms, labels = _placement(args)
        create_project(args.output_meshlab, args.input_models, labels, transforms)
    else:
        project = read_project(args.input_meshlab)
        if args.operation == "add":
            transforms, labels = _placement(args)
            project = add_meshes(project, args.input_models, args.start_index, transforms, labels)
        elif args.operation == "transform":
            project = transform_project(project, read_transform(args.transform), args.inverse)
        else:
            project = remove_mesh(project, args.index)
        write_project(project, args.output_meshlab)
    logger.info("%s written", args.output_meshlab)
    return 0
