"""`add_video_to_db.py`: add listed frames to a database with the ids reserved for them.

The frames' `db_id` and `camera_id` come from the video's `metadata.csv`
(written by `videos_to_colmap`); the database is normally a copy of
`scan_thorough.db`. The database is changed through a temporary copy renamed
into place, so a failure leaves it as it was.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.formats.database import CameraRow, add_reserved_rows, check_database
from rdc.formats.lists import read_list
from rdc.fsutil import atomic_path
from rdc.media.metadata import POSITION_COLUMNS, read_video_metadata

logger = logging.getLogger(__name__)

_REQUIRED = ("image_path", "db_id", "camera_id", "camera_model", "camera_params", "width", "height")


def add_frames_to_database(database: Path, metadata: Path, frame_list: Path) -> list[int]:
    """Add the frames of `frame_list` (image names, one a line) to `database`; return their
    image ids. Raises `RdcError` for a frame the metadata does not know."""
    database, metadata, frame_list = Path(database), Path(metadata), Path(frame_list)
    if not frame_list.is_file():
        raise RdcError(
            "no such frame list", path=frame_list, fix="give lowfps.txt or a full_chunk_<n>.txt"
        )
    if database.is_file():
        check_database(database)
    table = read_video_metadata(metadata, required=_REQUIRED)
    names = read_list(frame_list)
    index = {name: i for i, name in enumerate(table["image_path"])}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise RdcError(
            f"{len(unknown)} frame(s) of the list are not in the metadata, e.g. {unknown[0]}",
            path=frame_list,
            fix=f"give the metadata.csv of the video these frames come from (not {metadata})",
        )
    rows = table.iloc[[index[n] for n in names]]
    prior_focal = True
    info = metadata.with_name("video.json")
    if info.is_file():
        prior_focal = json.loads(info.read_text()).get("kind") != "generic"
    cameras = {
        int(r.camera_id): CameraRow(
            str(r.camera_model), int(r.width), int(r.height), tuple(r.camera_params), prior_focal
        )
        for r in rows.drop_duplicates("camera_id").itertuples()
    }
    positions = None
    if all(c in rows for c in POSITION_COLUMNS) and "location_valid" in rows:
        positions = rows[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
        positions[~rows["location_valid"].to_numpy(dtype=bool)] = np.nan
    with atomic_path(database) as tmp:
        if database.is_file():
            shutil.copy2(database, tmp)
        else:
            logger.warning("%s does not exist: a new database is created", database)
        ids = add_reserved_rows(
            tmp,
            names,
            rows["db_id"].to_numpy(),
            rows["camera_id"].to_numpy(),
            cameras,
            positions,
        )
    return ids
