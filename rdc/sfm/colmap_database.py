"""One COLMAP database that both pycolmap 4.2 and a COLMAP 3.8 executable can use.

What was measured (pycolmap 4.2.1, Debian's COLMAP 3.8):

- COLMAP 3.8 cannot use a database created by pycolmap 4.2: its image rows have
  no `prior_q*`/`prior_t*` columns, so every 3.8 command fails on reading them
  ("SQLite error ... SQL logic error"), and some, e.g. `exhaustive_matcher`,
  still exit with status 0.
- pycolmap 4.2 opens a 3.8 database and upgrades it in place: it adds the
  tables for rigs, frames and pose priors, a `type` column to the descriptors
  (`DEFAULT 0`: SIFT) and the `camera1`/`camera2` columns to the two-view
  geometries, and keeps the 3.8 columns. COLMAP 3.8 reads and writes such a
  database (it ignores the tables and columns it does not know, and the
  added columns have defaults), and pycolmap goes on reading it after 3.8
  wrote to it. What 3.8 does not do is give the images it creates a rig and
  frame, without which pycolmap cannot map them.

So `prepare_for_colmap3` gives a pycolmap database the layout of an upgraded
one (the `prior_*` columns, a default for the descriptor type), once, and
`complete_for_pycolmap` gives every image a frame (and its camera a rig) after
a 3.8 command. `write_prior_positions` copies the pose priors into the 3.8
columns that 3.8's spatial matcher reads.
"""

from __future__ import annotations

import logging
import sqlite3
from pathlib import Path

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.formats.database import CAMERA_SENSOR, ensure_database, sqlite_connection

logger = logging.getLogger(__name__)

PRIOR_COLUMNS = ("prior_qw", "prior_qx", "prior_qy", "prior_qz", "prior_tx", "prior_ty", "prior_tz")
WGS84 = int(pycolmap.PosePriorCoordinateSystem.WGS84)
CARTESIAN = int(pycolmap.PosePriorCoordinateSystem.CARTESIAN)

_DESCRIPTORS_WITH_DEFAULT_TYPE = (
    "CREATE TABLE descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows      INTEGER               NOT NULL,"
    "    cols      INTEGER               NOT NULL,"
    "    data      BLOB, type INTEGER NOT NULL DEFAULT 0,"
    "FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE)"
)


def _columns(db: sqlite3.Connection, table: str) -> dict[str, tuple[bool, str | None]]:
    """column name -> (NOT NULL, default) of `table`."""
    return {
        str(row[1]): (bool(row[3]), row[4])
        for row in db.execute(f"PRAGMA table_info({table})").fetchall()
    }


def prepare_for_colmap3(path: Path) -> None:
    """Make the database at `path` (created when missing) usable by COLMAP 3.8 and pycolmap.

    Idempotent. A 3.8 database is first upgraded by pycolmap (see the module
    docstring); a pycolmap one gets the 3.8 image columns and a default type
    for the descriptors, the table being rebuilt for it (once: it copies the
    descriptors).
    """
    ensure_database(path)
    try:
        pycolmap.Database.open(str(path)).close()  # upgrades a 3.8 database in place
    except Exception as error:  # pycolmap raises plain RuntimeErrors
        raise RdcError(
            f"not a COLMAP database pycolmap can open: {error}",
            path=path,
            fix="give a database written by COLMAP or rdc, or remove it to start anew",
        ) from error
    with sqlite_connection(path) as db:
        images = _columns(db, "images")
        for column in PRIOR_COLUMNS:
            if column not in images:
                db.execute(f"ALTER TABLE images ADD COLUMN {column} REAL")
        descriptor_type = _columns(db, "descriptors").get("type")
        if descriptor_type is not None and descriptor_type[0] and descriptor_type[1] is None:
            logger.info("%s: giving the descriptors' type a default, for COLMAP 3", path)
            db.execute("ALTER TABLE descriptors RENAME TO descriptors_pycolmap")
            db.execute(_DESCRIPTORS_WITH_DEFAULT_TYPE)
            db.execute(
                "INSERT INTO descriptors (image_id, rows, cols, data, type) "
                "SELECT image_id, rows, cols, data, type FROM descriptors_pycolmap"
            )
            db.execute("DROP TABLE descriptors_pycolmap")


def complete_for_pycolmap(path: Path) -> int:
    """Give every image without a frame a frame of its own, and its camera a rig when it has
    none (what COLMAP 3.8 leaves out of the rows it creates). Returns the frames added."""
    with sqlite_connection(path) as db:
        lonely = db.execute(
            "SELECT image_id, camera_id FROM images WHERE image_id NOT IN "
            "(SELECT data_id FROM frame_data WHERE sensor_type = ?) ORDER BY image_id",
            (CAMERA_SENSOR,),
        ).fetchall()
        if not lonely:
            return 0
        rigs = {
            int(camera): int(rig)
            for rig, camera in db.execute(
                "SELECT rig_id, ref_sensor_id FROM rigs WHERE ref_sensor_type = ?",
                (CAMERA_SENSOR,),
            ).fetchall()
        }
        sensors = {
            int(camera): int(rig)
            for rig, camera in db.execute(
                "SELECT rig_id, sensor_id FROM rig_sensors WHERE sensor_type = ?",
                (CAMERA_SENSOR,),
            ).fetchall()
        }
        for image_id, camera_id in lonely:
            camera_id = int(camera_id)
            rig_id = rigs.get(camera_id, sensors.get(camera_id))
            if rig_id is None:
                cursor = db.execute(
                    "INSERT INTO rigs (ref_sensor_id, ref_sensor_type) VALUES (?, ?)",
                    (camera_id, CAMERA_SENSOR),
                )
                rig_id = rigs[camera_id] = int(cursor.lastrowid or 0)
            cursor = db.execute("INSERT INTO frames (rig_id) VALUES (?)", (rig_id,))
            db.execute(
                "INSERT INTO frame_data (frame_id, data_id, sensor_id, sensor_type) "
                "VALUES (?, ?, ?, ?)",
                (int(cursor.lastrowid or 0), int(image_id), camera_id, CAMERA_SENSOR),
            )
    logger.info("%s: %d frames added for images COLMAP 3 created", path, len(lonely))
    return len(lonely)


def write_prior_positions(path: Path) -> bool | None:
    """Copy each image's pose-prior position into the 3.8 `prior_t*` columns.

    3.8's spatial matcher takes a position of exactly (0, 0, 0) for "none" (and
    pairs an image whose position is NULL, read as NaN, with every other), so
    images without a prior get zeros and a prior at x = y = 0 is moved by 1e-9.
    Returns whether the priors are GPS (WGS84: latitude, longitude, altitude, as
    3.8's `--SpatialMatching.is_gps 1` reads them), or None when there are none.
    Priors in both systems are an `RdcError`.
    """
    with sqlite_connection(path) as db:
        rows = db.execute(
            "SELECT corr_data_id, position, coordinate_system FROM pose_priors "
            "WHERE corr_sensor_type = ? AND position IS NOT NULL",
            (CAMERA_SENSOR,),
        ).fetchall()
        db.execute("UPDATE images SET prior_tx = 0, prior_ty = 0, prior_tz = 0")
        systems = {int(system) for _, _, system in rows}
        if not rows:
            return None
        if len(systems) > 1:
            raise RdcError(
                "the pose priors mix GPS and local coordinates",
                path=path,
                fix="give every image's position in the same system",
            )
        values = []
        for image_id, blob, _ in rows:
            position = np.frombuffer(blob, dtype=np.float64)
            if len(position) == 3 and np.isfinite(position).all():
                x, y, z = (float(v) for v in position)
                values.append((x if x or y else 1e-9, y, z, int(image_id)))
        db.executemany(
            "UPDATE images SET prior_tx = ?, prior_ty = ?, prior_tz = ? WHERE image_id = ?",
            values,
        )
    return systems == {WGS84}
