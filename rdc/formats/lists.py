"""The text files the later steps read: image lists and georeference lists.

An image list has one image name (relative to the image root) a line. A
georeference list (`georef.txt`, COLMAP's `model_aligner --ref_images_path`)
has `name x y z` a line, world frame (system minus centroid), metres: written from
`georef_lines`, read by `read_georef`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError
from rdc.fsutil import write_text_atomic


def list_text(names: Iterable[str]) -> str:
    """One name a line, a newline at the end (empty text for no names)."""
    return "".join(f"{name}\n" for name in names)


def georef_lines(names: Sequence[str], xyz_m: npt.ArrayLike) -> list[str]:
    """`name x y z` for the rows whose position is finite (millimetre precision and better)."""
    xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    keep = np.isfinite(xyz).all(axis=1).reshape(-1).tolist()
    return [
        f"{name} {x:.6f} {y:.6f} {z:.6f}"
        for name, (x, y, z), k in zip(names, xyz, list(keep), strict=True)
        if k
    ]


def read_georef(path: Path) -> dict[str, np.ndarray]:
    """`georef.txt`: one `image_name x y z` a line (world frame, metres)."""
    references: dict[str, np.ndarray] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.rsplit(maxsplit=3)
        try:
            references[parts[0]] = np.array([float(v) for v in parts[1:]], dtype=np.float64)
        except (ValueError, IndexError) as error:
            raise RdcError(
                f"line {number} is not 'name x y z': {line!r}",
                path=path,
                fix="re-run step 3, which writes this file",
            ) from error
    return references


def read_list(path: Path) -> list[str]:
    """The non-empty lines of a list file (no file: no lines)."""
    if not path.is_file():
        return []
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def write_list(path: Path, lines: Iterable[str]) -> Path:
    """Write a list file atomically."""
    write_text_atomic(path, list_text(lines))
    return path
