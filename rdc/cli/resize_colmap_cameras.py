"""`resize_colmap_cameras.py`: rescale the cameras of a model (e.g. for smaller depth maps)."""

from __future__ import annotations

import argparse
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import pycolmap

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.errors import RdcError
from rdc.formats.colmap_model import check_model_file_name, read_model, write_model_file
from rdc.logs import setup_logging
from rdc.option_rules import ExistingFile, Rule, count, output_file, positive
from rdc.sfm.cameras import rescale_cameras

RULES: dict[str, Rule] = {
    "input_cameras_colmap": ExistingFile(),
    "output_cameras_colmap": output_file(),
    "width": count(1),
    "rescale": positive(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Rescale every camera of a cameras.txt/.bin so that its width is --width (same aspect "
        "ratio) or its size is multiplied by --rescale; focal lengths and principal point follow.",
        RULES,
    )
    p.add_argument(
        "-i",
        "--input_cameras_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="cameras.txt or cameras.bin to read (its model folder is read)",
    )
    p.add_argument(
        "-o",
        "--output_cameras_colmap",
        type=Path,
        required=True,
        metavar="FILE",
        help="cameras file to write (.txt or .bin; may be the input)",
    )
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("-w", "--width", type=int, help="new width in pixels")
    size.add_argument("-r", "--rescale", type=float, help="scale factor of width and height")
    add_verbosity(p)
    return p  # fmt: skip


def _read_cameras(path: Path) -> pycolmap.Reconstruction:
    """A model holding the cameras of `path` (and the images and points beside it, if any)."""
    if not path.is_file():
        raise RdcError("cameras file not found", path=path, fix="give a cameras.txt or .bin")
    try:
        return read_model(path.parent)
    except RdcError:
        pass
    # A cameras file alone: read it through a minimal model.
    with tempfile.TemporaryDirectory() as tmp:
        ext = path.suffix
        shutil.copyfile(path, Path(tmp) / f"cameras{ext}")
        if ext == ".txt":
            for name in ("images", "points3D"):
                (Path(tmp) / f"{name}.txt").write_text("")
        else:
            for name in ("images", "points3D"):
                (Path(tmp) / f"{name}.bin").write_bytes(b"\0" * 8)
        return read_model(tmp)


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.log)
    check_model_file_name(args.output_cameras_colmap, "cameras")
    rec = _read_cameras(args.input_cameras_colmap)
    rescale_cameras(rec, new_width=args.width, scale=args.rescale)
    write_model_file(rec, args.output_cameras_colmap, "cameras")
    for camera_id, camera in sorted(rec.cameras.items()):
        print(f"camera {camera_id}: {camera.model.name} {camera.width}x{camera.height}")
    return 0
