"""COLMAP database rows reserved before feature extraction.

COLMAP's feature extractor reuses an image row that already has the image's name, with
its image id and camera id (measured on pycolmap 4.2.1). So the pictures (step 2) and
every frame of every video (step 3) get their rows now: one camera per camera group, one
rig per camera (the camera is its reference sensor), one frame per image holding that
image, and a CARTESIAN pose prior (world frame, metres) for the images with an absolute
position. Later steps extract features on a subset and the ids stay those of the
metadata files. Without the rig and frame rows, mapping fails ("Rig with ID ... does not
exist").
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pycolmap

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

CAMERA_SENSOR = int(pycolmap.SensorType.CAMERA)
#: COLMAP's pair id: `image_id1 * MAX_IMAGE_ID + image_id2`, with `image_id1 < image_id2`.
MAX_IMAGE_ID = 2147483647


@dataclass(frozen=True)
class CameraRow:
    """A camera to write: COLMAP model name, size (pixels), parameters in COLMAP order,
    and whether the focal length is known (`prior_focal_length`)."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]
    prior_focal_length: bool = True

    def to_pycolmap(self, camera_id: int) -> pycolmap.Camera:
        camera = pycolmap.Camera.create_from_model_name(
            int(camera_id), self.model, 1.0, int(self.width), int(self.height)
        )
        camera.params = list(self.params)
        camera.has_prior_focal_length = bool(self.prior_focal_length)
        return camera


@dataclass(frozen=True)
class ImageRow:
    """One image row: its id, name (relative to the image root), camera id, and its
    world-frame position (metres) for the pose prior, or None."""

    image_id: int
    name: str
    camera_id: int
    position: tuple[float, float, float] | None = None


_DATABASE_FIX = (
    "give a COLMAP database (e.g. the workspace's scan_thorough.db), or copy it again from "
    "the workspace"
)


@contextlib.contextmanager
def sqlite_connection(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to the SQLite database `path`, committed when the block ends without error.

    A file that is not a database (or a damaged one) raises `RdcError` naming it."""
    connection = sqlite3.connect(str(path))
    try:
        yield connection
        connection.commit()
    except sqlite3.DatabaseError as error:
        if type(error) is not sqlite3.DatabaseError:  # a query's error, not the file's
            raise
        raise RdcError(f"not a readable database: {error}", path=path, fix=_DATABASE_FIX) from error
    finally:
        connection.close()


def check_database(path: Path) -> None:
    """Raise `RdcError` naming `path` unless it is a COLMAP database whose images can be read
    (before working on a copy of it, so that the message names the file given)."""
    try:
        existing_images(path)
    except sqlite3.Error as error:
        raise RdcError(f"not a COLMAP database: {error}", path=path, fix=_DATABASE_FIX) from error


def ensure_database(path: Path) -> None:
    """Create an empty COLMAP database at `path` when there is none."""
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        pycolmap.Database.open(str(path)).close()


def max_ids(path: Path) -> dict[str, int]:
    """The largest camera, image, rig and frame ids in the database (0 when empty)."""
    queries = {
        "camera": "SELECT MAX(camera_id) FROM cameras",
        "image": "SELECT MAX(image_id) FROM images",
        "rig": "SELECT MAX(rig_id) FROM rigs",
        "frame": "SELECT MAX(frame_id) FROM frames",
    }
    with sqlite_connection(path) as db:
        return {key: int(db.execute(q).fetchone()[0] or 0) for key, q in queries.items()}


def rig_of_cameras(path: Path) -> dict[int, int]:
    """camera id -> id of the rig whose reference sensor it is."""
    with sqlite_connection(path) as db:
        rows = db.execute(
            "SELECT ref_sensor_id, rig_id FROM rigs WHERE ref_sensor_type = ?", (CAMERA_SENSOR,)
        ).fetchall()
    return {int(camera): int(rig) for camera, rig in rows}


def existing_images(path: Path) -> dict[str, tuple[int, int]]:
    """name -> (image id, camera id) of every image row."""
    with sqlite_connection(path) as db:
        rows = db.execute("SELECT name, image_id, camera_id FROM images").fetchall()
    return {str(name): (int(image), int(camera)) for name, image, camera in rows}


def existing_cameras(path: Path) -> set[int]:
    with sqlite_connection(path) as db:
        return {int(r[0]) for r in db.execute("SELECT camera_id FROM cameras").fetchall()}


def write_rows(
    path: Path,
    cameras: dict[int, CameraRow],
    images: Sequence[ImageRow],
) -> None:
    """Write `cameras` (with their ids, plus a rig each unless it has one) and `images`
    (with their ids, a new frame each, a pose prior where `position` is given).

    The ids must be free; the caller chooses them (`max_ids`).
    """
    ensure_database(path)
    rigs = rig_of_cameras(path)
    next_ids = max_ids(path)
    next_rig, next_frame = next_ids["rig"] + 1, next_ids["frame"] + 1
    with pycolmap.Database.open(str(path)) as database:
        with pycolmap.DatabaseTransaction(database):
            for camera_id, spec in sorted(cameras.items()):
                camera = spec.to_pycolmap(camera_id)
                database.write_camera(camera, use_camera_id=True)
                if camera_id not in rigs:
                    rig = pycolmap.Rig(rig_id=next_rig)
                    rig.add_ref_sensor(camera.sensor_id)
                    rigs[camera_id] = database.write_rig(rig, use_rig_id=True)
                    next_rig += 1
            for camera_id in sorted({int(r.camera_id) for r in images} - set(rigs)):
                rig = pycolmap.Rig(rig_id=next_rig)
                rig.add_ref_sensor(database.read_camera(camera_id).sensor_id)
                rigs[camera_id] = database.write_rig(rig, use_rig_id=True)
                next_rig += 1
            for row in images:
                image = pycolmap.Image(
                    name=row.name, camera_id=int(row.camera_id), image_id=int(row.image_id)
                )
                database.write_image(image, use_image_id=True)
                frame = pycolmap.Frame(frame_id=next_frame, rig_id=rigs[int(row.camera_id)])
                frame.add_data_id(image.data_id)
                database.write_frame(frame, use_frame_id=True)
                next_frame += 1
                if row.position is not None:
                    prior = pycolmap.PosePrior(
                        corr_data_id=image.data_id,
                        position=np.asarray(row.position, dtype=np.float64),
                        coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN,
                    )
                    database.write_pose_prior(prior)


def _remove_images(db: sqlite3.Connection, ids: Sequence[int]) -> None:
    """Delete images `ids` and what hangs on them: their frames, keypoints, descriptors,
    matches, two-view geometries and pose priors, then the cameras and rigs no image
    uses any more."""
    db.execute("CREATE TEMP TABLE gone (image_id INTEGER PRIMARY KEY)")
    db.executemany("INSERT INTO gone VALUES (?)", [(int(i),) for i in ids])
    db.execute(
        "DELETE FROM frames WHERE frame_id IN (SELECT frame_id FROM frame_data WHERE "
        "sensor_type = ? AND data_id IN (SELECT image_id FROM gone))",
        (CAMERA_SENSOR,),
    )
    db.execute("DELETE FROM frame_data WHERE frame_id NOT IN (SELECT frame_id FROM frames)")
    db.execute(
        "DELETE FROM pose_priors WHERE corr_sensor_type = ? AND corr_data_id IN "
        "(SELECT image_id FROM gone)",
        (CAMERA_SENSOR,),
    )
    for table in ("keypoints", "descriptors"):
        db.execute(f"DELETE FROM {table} WHERE image_id IN (SELECT image_id FROM gone)")
    for table in ("matches", "two_view_geometries"):
        db.execute(
            f"DELETE FROM {table} WHERE (pair_id / {MAX_IMAGE_ID}) IN (SELECT image_id FROM "
            f"gone) OR (pair_id % {MAX_IMAGE_ID}) IN (SELECT image_id FROM gone)"
        )
    db.execute("DELETE FROM images WHERE image_id IN (SELECT image_id FROM gone)")
    db.execute("DELETE FROM cameras WHERE camera_id NOT IN (SELECT camera_id FROM images)")
    db.execute(
        "DELETE FROM rig_sensors WHERE rig_id IN (SELECT rig_id FROM rigs WHERE "
        "ref_sensor_type = ? AND ref_sensor_id NOT IN (SELECT camera_id FROM cameras))",
        (CAMERA_SENSOR,),
    )
    db.execute(
        "DELETE FROM rigs WHERE ref_sensor_type = ? AND ref_sensor_id NOT IN "
        "(SELECT camera_id FROM cameras)",
        (CAMERA_SENSOR,),
    )
    db.execute("DROP TABLE gone")


def remove_images_under(path: Path, prefix: str) -> int:
    """Delete every image whose name starts with `prefix` (e.g. `Videos/`) and what hangs on
    it (`_remove_images`). Returns the number of images removed."""
    if not path.exists():
        return 0
    pattern = prefix.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
    with sqlite_connection(path) as db:
        ids = [
            int(r[0])
            for r in db.execute(
                "SELECT image_id FROM images WHERE name LIKE ? ESCAPE '\\'", (pattern,)
            )
        ]
        if ids:
            _remove_images(db, ids)
    if ids:
        logger.info("%s: removed the %d earlier rows of images under %s", path, len(ids), prefix)
    return len(ids)


def keep_only_images(path: Path, keep: Iterable[str]) -> int:
    """Delete every image whose name is not in `keep` and what hangs on it (`_remove_images`),
    e.g. to make a video's database from `scan_thorough.db`: the kept rows keep their ids,
    features and matches. Returns the number of images removed."""
    wanted = set(keep)
    present = existing_images(path)
    ids = [image_id for name, (image_id, _) in present.items() if name not in wanted]
    if ids:
        with sqlite_connection(path) as db:
            _remove_images(db, ids)
    logger.info("%s: %d images kept, %d removed", path, len(present) - len(ids), len(ids))
    return len(ids)


def add_reserved_rows(
    path: Path,
    names: Sequence[str],
    image_ids: npt.ArrayLike,
    camera_ids: npt.ArrayLike,
    cameras: dict[int, CameraRow],
    positions: npt.ArrayLike | None = None,
) -> list[int]:
    """Add images with the ids reserved for them (`add_video_to_db.py`).

    A row already there with the same name, id and camera is kept; a name there
    with another id or camera, or an id taken by another name, is an `RdcError`
    (the database is not a copy of the one the ids were reserved in). Cameras
    missing from the database are written with their ids. Returns the image ids.
    """
    ids = np.asarray(image_ids, dtype=np.int64)
    cams = np.asarray(camera_ids, dtype=np.int64)
    where = None if positions is None else np.asarray(positions, dtype=np.float64)
    ensure_database(path)
    present = existing_images(path)
    by_id = {image_id: name for name, (image_id, _) in present.items()}
    rows: list[ImageRow] = []
    for i, name in enumerate(names):
        image_id, camera_id = int(ids[i]), int(cams[i])
        if name in present:
            if present[name] != (image_id, camera_id):
                raise RdcError(
                    f"{name} is already in the database as image {present[name][0]} with camera "
                    f"{present[name][1]}, but its metadata reserves image {image_id}, camera "
                    f"{camera_id}",
                    path=path,
                    fix="add frames to a copy of the scan_thorough.db their metadata was made with",
                )
            continue
        if image_id in by_id:
            raise RdcError(
                f"image id {image_id}, reserved for {name}, is taken by {by_id[image_id]}",
                path=path,
                fix="add frames to a copy of the scan_thorough.db their metadata was made with",
            )
        position = None
        if where is not None and np.isfinite(where[i]).all():
            position = (float(where[i][0]), float(where[i][1]), float(where[i][2]))
        rows.append(ImageRow(image_id, name, camera_id, position))
    have = existing_cameras(path)
    missing = {int(c): cameras[int(c)] for c in {r.camera_id for r in rows} if int(c) not in have}
    write_rows(path, missing, rows)
    logger.info("%s: %d images added, %d already there", path, len(rows), len(names) - len(rows))
    return [int(i) for i in ids]


@contextlib.contextmanager
def position_uncertainty(path: Path, horizontal_m: float, vertical_m: float) -> Iterator[int]:
    """Within the block, every pose prior of the database has the covariance of a GPS fix
    with these standard deviations (metres), which the mapper weighs the priors by; yields
    their number. After it, the covariances are unknown again (NaN), as steps 2 and 3 write
    them: pycolmap 4.2's sequential matching with loop detection corrupts a database whose
    priors have a covariance (`database disk image is malformed`, the process aborted)."""
    covariance = np.diag([horizontal_m**2, horizontal_m**2, vertical_m**2])
    count = _set_prior_covariance(path, covariance)
    try:
        yield count
    finally:
        _set_prior_covariance(path, np.full((3, 3), np.nan))


def _set_prior_covariance(path: Path, covariance: npt.NDArray[np.float64]) -> int:
    with pycolmap.Database.open(str(path)) as database:
        priors = database.read_all_pose_priors()
        with pycolmap.DatabaseTransaction(database):
            for prior in priors:
                prior.position_covariance = covariance
                database.update_pose_prior(prior)
    return len(priors)
