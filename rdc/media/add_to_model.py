"""`add_video_to_model.py`: a model with a video's frames added at their telemetry poses.

The frames (a list of image names, or every frame of the video's `metadata.csv`) get
the image ids the COLMAP database gives their names, one camera (the database's for
them, or the one asked for) and the pose of their metadata row (`rdc.media.model`: the
body -> NED quaternion and the camera centre, docs/formats.md). The model's own images
are kept with their cameras and poses, without points (as the original's script,
which writes an empty points file); a frame the model holds already is replaced by its
telemetry pose.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import images_by_name, poses_only_model
from rdc.formats.database import check_database, existing_images
from rdc.media.metadata import POSITION_COLUMNS, QUATERNION_COLUMNS, read_video_metadata
from rdc.media.model import add_posed_images, cam_from_world_poses
from rdc.media.videos import FAR_FROM_CENTROID_M

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AddedVideo:
    model: pycolmap.Reconstruction
    camera_id: int
    added: list[str]
    """The frames added (or replaced), in the list's order."""
    replaced: list[str]
    """Those the input model held already."""
    without_pose: list[str]
    """The listed frames left out: their telemetry has no position or no orientation."""


def _some(names: list[str], n: int = 5) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" and {len(names) - n} more" if len(names) > n else "")


def add_video_to_model(
    rec: pycolmap.Reconstruction,
    metadata_path: Path,
    database: Path,
    names: list[str] | None = None,
    *,
    list_path: Path | None = None,
    camera_id: int | None = None,
    centroid: np.ndarray | None = None,
) -> AddedVideo:
    """`rec` without its points, plus the frames `names` (listed in `list_path`; None:
    every frame of the metadata) at the poses of `metadata_path` (a video's
    `metadata.csv`, world frame; system coordinates when `centroid` is given, which is then
    subtracted), with their image ids in `database`. Raises `RdcError` for a frame the
    metadata or the database lacks, for an ambiguous or absent camera, for positions that
    are not in the model's frame and for ids that the model and the database disagree on."""
    metadata_path, database = Path(metadata_path), Path(database)
    table = read_video_metadata(
        metadata_path, required=("image_path", *POSITION_COLUMNS, *QUATERNION_COLUMNS)
    )
    index = {str(name): i for i, name in enumerate(table["image_path"])}
    names = list(dict.fromkeys(names if names is not None else index))
    if not names:
        raise RdcError("no frame to add", path=list_path or metadata_path, fix="list some frames")
    unknown = [n for n in names if n not in index]
    if unknown:
        raise RdcError(
            f"{len(unknown)} listed frame(s) are not in the metadata: {_some(unknown)}",
            path=list_path,
            fix=f"give the metadata.csv of the video these frames come from (not {metadata_path})",
        )
    check_database(database)
    in_database = existing_images(database)
    absent = [n for n in names if n not in in_database]
    if absent:
        raise RdcError(
            f"{len(absent)} frame(s) are not in the database: {_some(absent)}",
            path=database,
            fix="give the database the frames were added to (scan_thorough.db, where step 3 "
            "reserves every frame), or add them with add_video_to_db.py",
        )
    rows = table.iloc[[index[n] for n in names]]
    xyz = rows[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
    quaternions = rows[list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64)
    posed = np.isfinite(xyz).all(axis=1) & np.isfinite(quaternions).all(axis=1)
    without_pose = [n for n, p in zip(names, posed, strict=True) if not p]
    if not posed.any():
        raise RdcError(
            f"none of the {len(names)} frames has a telemetry position and orientation",
            path=metadata_path,
            fix="give a video whose metadata has x, y, z and frame_quat_w..z",
        )
    if without_pose:
        logger.warning(
            "%d frames left out, their telemetry has no position or orientation: %s",
            len(without_pose),
            _some(without_pose),
        )
    names = [n for n, p in zip(names, posed, strict=True) if p]
    xyz, quaternions = xyz[posed], quaternions[posed]
    if "location_valid" in rows and not rows["location_valid"].to_numpy(dtype=bool)[posed].all():
        logger.warning(
            "some frames have location_valid 0: their positions are relative, maybe not in "
            "the model's frame"
        )
    if centroid is not None:
        xyz = xyz - np.asarray(centroid, dtype=np.float64).reshape(1, 3)
    _check_in_world_frame(xyz, metadata_path, centred_here=centroid is not None)
    chosen = _camera(rec, [in_database[n][1] for n in names], camera_id, database)
    image_ids = [in_database[n][0] for n in names]
    replaced = _replaced(rec, names, image_ids, database)
    gone = set(replaced)
    kept = [i for i in sorted(rec.images) if rec.images[i].name not in gone]
    out = poses_only_model(rec, kept)
    if not out.exists_camera(chosen):
        out.add_camera(rec.cameras[chosen])
        for rig_id, rig in rec.rigs.items():
            if rig.ref_sensor_id == rec.cameras[chosen].sensor_id and not out.exists_rig(rig_id):
                out.add_rig(rig)
    q, t = cam_from_world_poses(quaternions, xyz)
    try:
        add_posed_images(out, image_ids, names, [chosen] * len(names), q, t)
    except ValueError as error:  # a camera of a multi-camera rig, not its reference
        raise RdcError(
            f"{error}: a video's frames need a camera of their own",
            fix="give --camera_id, the reference camera of a rig or a camera alone",
        ) from error
    logger.info(
        "%d frames added at their telemetry poses (camera %d), %d of them replacing the model's",
        len(names),
        chosen,
        len(replaced),
    )
    return AddedVideo(out, chosen, names, replaced, without_pose)


def _check_in_world_frame(xyz: np.ndarray, metadata_path: Path, *, centred_here: bool) -> None:
    farthest = float(np.linalg.norm(xyz, axis=1).max())
    if farthest <= FAR_FROM_CENTROID_M:
        return
    if centred_here:
        raise RdcError(
            f"with the centroid subtracted, the positions lie up to {farthest / 1000:.0f} km "
            "from the model's origin: they were centred already (step 3 writes them so)",
            path=metadata_path,
            fix="leave out --centroid_path",
        )
    raise RdcError(
        f"the positions lie up to {farthest / 1000:.0f} km from the model's origin: they are "
        "system coordinates, not centred on the centroid",
        path=metadata_path,
        fix="give --centroid_path (the centroid las2ply.py wrote, as step 3 used)",
    )


def _camera(
    rec: pycolmap.Reconstruction, in_database: list[int], asked: int | None, database: Path
) -> int:
    """The frames' camera: `asked`, else the database's for them; it must be in `rec`."""
    cameras = ", ".join(
        f"{i} ({c.model_name} {c.width}x{c.height})" for i, c in sorted(rec.cameras.items())
    )
    if asked is not None:
        if not rec.exists_camera(asked):
            raise RdcError(
                f"--camera_id {asked} is not a camera of the model (its cameras: {cameras})",
                fix="give one of the model's cameras",
            )
        if set(in_database) != {asked}:
            logger.warning(
                "the database gives these frames camera(s) %s, not %d",
                ", ".join(map(str, sorted(set(in_database)))),
                asked,
            )
        return asked
    found = sorted(set(in_database))
    if len(found) > 1:
        raise RdcError(
            f"the frames have {len(found)} cameras in the database "
            f"({', '.join(map(str, found))}): which one is the video's?",
            path=database,
            fix=f"give --camera_id, one of the model's cameras: {cameras}",
        )
    if not rec.exists_camera(found[0]):
        raise RdcError(
            f"the database's camera of these frames, {found[0]}, is not in the model "
            f"(its cameras: {cameras})",
            path=database,
            fix="give --camera_id, one of the model's cameras",
        )
    return found[0]


def _replaced(
    rec: pycolmap.Reconstruction, names: list[str], image_ids: list[int], database: Path
) -> list[str]:
    """The frames the model holds already (same name, same id); `RdcError` when the model
    and the database give a name or an id to different images."""
    by_name = images_by_name(rec)
    replaced = []
    for name, image_id in zip(names, image_ids, strict=True):
        if name in by_name and by_name[name] != image_id:
            problem = f"{name} is image {by_name[name]} in the model but {image_id} in the database"
        elif name not in by_name and rec.exists_image(image_id):
            other = rec.images[image_id].name
            problem = f"image {image_id} is {other} in the model but {name} in the database"
        else:
            if name in by_name:
                replaced.append(name)
            continue
        raise RdcError(
            f"{problem}: the model does not come from this database",
            path=database,
            fix="give the database the model was made from (scan_thorough.db)",
        )
    return replaced
