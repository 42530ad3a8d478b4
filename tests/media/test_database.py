"""Reserved database rows: reused by feature extraction, removable, addable with their ids."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.formats.database import (
    CameraRow,
    ImageRow,
    add_reserved_rows,
    existing_images,
    keep_only_images,
    remove_images_under,
    write_rows,
)

CAMERA = CameraRow("PINHOLE", 96, 72, (80.0, 81.0, 48.0, 36.0))


def _count(db: Path, table: str) -> int:
    with sqlite3.connect(db) as connection:
        return int(connection.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])


def test_feature_extraction_reuses_the_reserved_rows(tmp_path: Path) -> None:
    root = tmp_path / "images"
    names = [f"Videos/96x72/v/v_{i:05d}.jpg" for i in range(1, 6)]
    rng = np.random.default_rng(0)
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        image = cv2.GaussianBlur((rng.random((72, 96, 3)) * 255).astype(np.uint8), (5, 5), 1.5)
        cv2.imwrite(str(root / name), image)
    db = tmp_path / "scan.db"
    rows = [ImageRow(40 + i, n, 7, (float(i), 0.0, 1.0)) for i, n in enumerate(names)]
    write_rows(db, {7: CAMERA}, rows)
    assert (_count(db, "rigs"), _count(db, "frames"), _count(db, "pose_priors")) == (1, 5, 5)
    pycolmap.extract_features(
        str(db),
        str(root),
        image_names=names[1:3],
        camera_mode=pycolmap.CameraMode.PER_FOLDER,
        reader_options=pycolmap.ImageReaderOptions(camera_model="OPENCV"),
        device=pycolmap.Device.cpu,
    )
    database = pycolmap.Database.open(str(db))
    try:
        assert database.num_images() == 5 and database.num_cameras() == 1
        camera = database.read_camera(7)
        assert camera.model_name == "PINHOLE"
        np.testing.assert_allclose(camera.params, CAMERA.params)
        for row in rows:
            image = database.read_image(row.image_id)
            assert (image.name, image.camera_id) == (row.name, 7)
        assert database.num_keypoints_for_image(41) > 0
        assert database.num_keypoints_for_image(40) == 0
    finally:
        database.close()


def test_rows_under_a_prefix_are_removed_with_what_hangs_on_them(tmp_path: Path) -> None:
    db = tmp_path / "scan.db"
    picture = CameraRow("OPENCV", 64, 48, (60.0, 60.0, 32.0, 24.0, 0, 0, 0, 0), False)
    write_rows(db, {1: picture}, [ImageRow(1, "Individual_pictures/a.jpg", 1, (0.0, 0.0, 0.0))])
    write_rows(
        db, {2: CAMERA}, [ImageRow(i, f"Videos/v_{i}.jpg", 2, (1.0, 2.0, 3.0)) for i in (2, 3)]
    )
    assert remove_images_under(db, "Videos/") == 2
    assert list(existing_images(db)) == ["Individual_pictures/a.jpg"]
    assert [_count(db, t) for t in ("cameras", "rigs", "frames", "frame_data", "pose_priors")] == [
        1,
        1,
        1,
        1,
        1,
    ]
    assert remove_images_under(db, "Videos/") == 0


def test_adding_reserved_rows_checks_the_ids(tmp_path: Path) -> None:
    db = tmp_path / "copy.db"
    write_rows(db, {3: CAMERA}, [ImageRow(10, "a.jpg", 3)])
    ids = add_reserved_rows(db, ["a.jpg", "b.jpg"], [10, 11], [3, 5], {5: CAMERA})
    assert ids == [10, 11]
    assert existing_images(db) == {"a.jpg": (10, 3), "b.jpg": (11, 5)}
    with pytest.raises(RdcError, match=r"already in the database as image 10"):
        add_reserved_rows(db, ["a.jpg"], [12], [3], {})
    with pytest.raises(RdcError, match=r"image id 11, reserved for c\.jpg, is taken by b\.jpg"):
        add_reserved_rows(db, ["c.jpg"], [11], [3], {})


def test_keep_only_images(tmp_path: Path) -> None:
    db = tmp_path / "scan.db"
    write_rows(
        db, {1: CAMERA}, [ImageRow(i, f"Videos/v_{i}.jpg", 1, (1.0, 2.0, 3.0)) for i in (1, 2, 3)]
    )
    assert keep_only_images(db, ["Videos/v_2.jpg", "unknown.jpg"]) == 2
    assert existing_images(db) == {"Videos/v_2.jpg": (2, 1)}
    assert [_count(db, t) for t in ("cameras", "rigs", "frames", "pose_priors")] == [1, 1, 1, 1]


def test_the_priors_have_a_covariance_only_within_the_block(tmp_path: Path) -> None:
    from rdc.formats.database import position_uncertainty

    database = tmp_path / "priors.db"
    camera = CameraRow("PINHOLE", 64, 48, (50.0, 50.0, 32.0, 24.0))
    write_rows(database, {1: camera}, [ImageRow(i, f"{i}.jpg", 1, (i, 0.0, 0.0)) for i in (1, 2)])

    def covariances() -> list[np.ndarray]:
        db = pycolmap.Database.open(database)
        try:
            return [np.asarray(p.position_covariance) for p in db.read_all_pose_priors()]
        finally:
            db.close()

    assert all(np.isnan(c).all() for c in covariances())
    with position_uncertainty(database, 2.0, 4.0) as count:
        assert count == 2
        for c in covariances():
            np.testing.assert_array_equal(c, np.diag([4.0, 4.0, 16.0]))
    assert all(np.isnan(c).all() for c in covariances())
