"""The mapper starts from the best connected pair of pictures, never from video frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from rdc.formats.database import CameraRow, ImageRow, write_rows
from rdc.sfm.initial_pair import picture_pairs_by_inliers


def _geometry(db: pycolmap.Database, first: int, second: int, inliers: int) -> None:
    geometry = pycolmap.TwoViewGeometry()
    geometry.config = pycolmap.TwoViewGeometryConfiguration.CALIBRATED
    geometry.inlier_matches = np.stack([np.arange(inliers), np.arange(inliers)], axis=1)
    db.write_two_view_geometry(first, second, geometry)


def test_pictures_with_the_most_inliers_first_frames_never(tmp_path: Path) -> None:
    database = tmp_path / "db.db"
    camera = CameraRow("PINHOLE", 320, 240, (160.0, 160.0, 160.0, 120.0))
    names = [
        "Individual_pictures/a.jpg", "Individual_pictures/b.jpg", "Individual_pictures/c.jpg",
        "Videos/320x240/v/v_00001.jpg", "Videos/320x240/v/v_00002.jpg",
    ]  # fmt: skip
    write_rows(database, {1: camera}, [ImageRow(i, n, 1) for i, n in enumerate(names, 1)])
    db = pycolmap.Database.open(database)
    _geometry(db, 1, 2, 300)
    _geometry(db, 2, 3, 500)
    _geometry(db, 1, 3, 60)  # too few to start from
    _geometry(db, 4, 5, 2000)  # two frames: the best connected, and never chosen
    _geometry(db, 3, 4, 900)
    db.close()
    assert picture_pairs_by_inliers(database, names) == [(2, 3), (1, 2)]
    # only the pictures of the scan count
    assert picture_pairs_by_inliers(database, names[1:]) == [(2, 3)]
    assert picture_pairs_by_inliers(database, names[3:]) == []
