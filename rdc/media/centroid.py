"""The centroid of the world frame (docs/formats.md: world = system minus centroid).

With lidar, step 1 writes `Workspace/Lidar/<cloud>_centroid.txt`; the first one
(sorted by name) is used. Without lidar, the original's rule: the first valid GPS
position (pictures first, in name order, then videos), written once to
`Workspace/gps_centroid.txt` so that every later step uses the same one.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.formats.centroid import read_centroid, write_centroid
from rdc.layout import Workspace

logger = logging.getLogger(__name__)


def centroid_file(workspace: Workspace) -> Path | None:
    """The centroid file in use: the first `Lidar/*_centroid.txt`, else `gps_centroid.txt`."""
    if workspace.lidar.is_dir():
        found = sorted(workspace.lidar.glob("*_centroid.txt"))
        if found:
            return found[0]
    if workspace.gps_centroid.is_file():
        return workspace.gps_centroid
    return None


def workspace_centroid(
    workspace: Workspace, first_valid_position: npt.ArrayLike | None = None
) -> np.ndarray | None:
    """The centroid (system coordinates, metres), or None when there is none yet and
    no position is given. A given position becomes the centroid (and is saved) only
    when no centroid file exists."""
    path = centroid_file(workspace)
    if path is not None:
        centroid = read_centroid(path)
        logger.info("centroid %s from %s", np.array2string(centroid, precision=3), path)
        return centroid
    if first_valid_position is None:
        return None
    centroid = np.asarray(first_valid_position, dtype=np.float64).reshape(3)
    write_centroid(workspace.gps_centroid, centroid)
    logger.info(
        "no lidar centroid in %s: the first valid GPS position %s is the centroid (saved in %s)",
        workspace.lidar,
        np.array2string(centroid, precision=3),
        workspace.gps_centroid,
    )
    return centroid


def first_valid(xyz_m: npt.ArrayLike) -> np.ndarray | None:
    """The first row of `(N, 3)` positions that is finite, or None."""
    xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(xyz).all(axis=1)
    return xyz[int(np.argmax(finite))] if finite.any() else None
