"""The registration matrix (`matrix_thorough.txt`, step 8), as the later steps read it.

4x4 text, a similarity mapping the reconstruction onto the lidar; its scale
`cbrt(det(M[:3, :3]))` makes the reconstruction's translations metric (steps 9 to 11).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.frames import similarity_scale


def registration_scale(path: Path | None) -> float:
    """The scale `cbrt(det(M[:3, :3]))` of the 4x4 similarity in `path`; 1 when `path` is None."""
    if path is None:
        return 1.0
    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "the registration matrix file does not exist",
            path=path,
            fix="give --reg_matrix the workspace's matrix_thorough.txt (lidar registration "
            "step), or leave the option out if the model is already metric",
        )
    try:
        values = np.loadtxt(path, dtype=np.float64).reshape(-1)
    except ValueError as error:
        raise RdcError(
            f"cannot read a matrix ({error})", path=path, fix="write 4 lines of 4 numbers"
        ) from error
    if values.size != 16:
        raise RdcError(
            f"holds {values.size} numbers, not the 16 of a 4x4 matrix",
            path=path,
            fix="write the 4x4 registration matrix, 4 lines of 4 numbers",
        )
    det = float(np.linalg.det(values.reshape(4, 4)[:3, :3]))
    if not np.isfinite(det) or det <= 0:
        raise RdcError(
            f"the matrix's 3x3 part has determinant {det:g}: not a similarity",
            path=path,
            fix="the matrix must map the reconstruction onto the lidar with a positive scale",
        )
    return similarity_scale(values.reshape(4, 4))
