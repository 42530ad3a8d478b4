"""`picture_localization.py`, step 1: the input's new pictures into a finished workspace.

A picture of `Input/Pictures` is new when its image name (`Individual_pictures/<folder>/
<file>`, as step 2 names it) has no row in `scan_thorough.db`. The new pictures are
prepared as step 2 prepares pictures (`rdc.media.pictures.prepare_pictures`): copied (RAW
developed) into `COLMAP_img_root/Individual_pictures`, their EXIF GPS converted to the
world frame (the main run's `--system`, read from its step-2 marker, minus the
workspace's centroid), one database row each with its pose prior, their rows added to
`pictures_metadata.csv` and `georef.txt`, their sky masks; then their features are
extracted into the database.

Cameras: a new picture in a folder the workspace already has takes that folder's camera
(already refined by the thorough photogrammetry; it must have the same size); a new
folder gets its own camera of `--generic_model`, focal length from EXIF when there.

Nothing is left half-done: the pictures are staged in a temporary folder of the
workspace and the database is worked on as a copy; the pictures are moved into the
image root, then `new_pictures.txt` (the names added), `pictures_metadata.csv`,
`georef.txt` and last the database are renamed into place. A run killed before the
database is renamed leaves the pictures new, and the next run takes them again.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd
import pycolmap

from rdc.errors import RdcError
from rdc.formats.database import CameraRow, ImageRow, existing_images, max_ids, write_rows
from rdc.formats.lists import georef_lines, list_text
from rdc.fsutil import atomic_path
from rdc.layout import INDIVIDUAL_PICTURES, RunState, Workspace
from rdc.markers import Marker
from rdc.media.centroid import workspace_centroid
from rdc.media.gps import check_system
from rdc.media.pictures import (
    Picture,
    copy_pictures,
    folder_cameras,
    gps_positions,
    picture_names,
    pictures_table,
    write_skipped_list,
)
from rdc.media.sky import generate_sky_masks
from rdc.options import default_of
from rdc.pipelines.tables import step_named
from rdc.step_options import NewPicturesStepOptions

logger = logging.getLogger(__name__)

FeatureExtractor = Callable[[Path, Path, list[str]], None]
"""Extracts the features of images (their names relative to an image folder, the second
argument) into a COLMAP database (the first): the photogrammetry's backend, which the
caller (`rdc.sfm.step.run_new_pictures`) chooses."""


def workspace_system(workspace: Workspace) -> str:
    """The `--system` the workspace's pictures were converted with (its step-2 marker)."""
    marker_path = RunState(workspace.state).marker(step_named("pictures").marker_name)
    marker = Marker.load(marker_path)
    if marker is not None and isinstance(marker.options.get("system"), str):
        return str(marker.options["system"])
    system = str(default_of("system"))
    logger.warning(
        "no record of the main run's --system in %s: the GPS of the new pictures is read in %s",
        marker_path,
        system,
    )
    return system


def picture_folder_of(name: str) -> str:
    """The leaf folder, relative to `Input/Pictures`, of image `Individual_pictures/a/b/x.jpg`
    (`a/b`; `""` for a picture at the top), as `Picture.folder`."""
    parent = PurePosixPath(name).parent
    if parent == PurePosixPath(INDIVIDUAL_PICTURES):
        return ""
    return parent.relative_to(INDIVIDUAL_PICTURES).as_posix()


def workspace_folder_cameras(database: Path) -> dict[str, tuple[int, CameraRow]]:
    """Picture folder -> (camera id, camera) of the individual pictures in `database`."""
    with pycolmap.Database.open(database) as db:
        cameras = {camera.camera_id: camera for camera in db.read_all_cameras()}
        found: dict[str, tuple[int, CameraRow]] = {}
        for image in db.read_all_images():
            if not image.name.startswith(f"{INDIVIDUAL_PICTURES}/"):
                continue
            camera = cameras[image.camera_id]
            found.setdefault(
                picture_folder_of(image.name),
                (
                    int(image.camera_id),
                    CameraRow(
                        camera.model_name,
                        int(camera.width),
                        int(camera.height),
                        tuple(float(v) for v in camera.params),
                        bool(camera.has_prior_focal_length),
                    ),
                ),
            )
        return found


def _cameras(
    pictures: list[Picture],
    known: dict[str, tuple[int, CameraRow]],
    generic_model: str,
    first: int,
) -> tuple[dict[str, CameraRow], dict[str, int], dict[int, CameraRow]]:
    """(camera by folder, camera id by folder, the new cameras by id) of the new pictures."""
    cameras: dict[str, CameraRow] = {}
    camera_ids: dict[str, int] = {}
    for picture in pictures:
        if picture.folder in known:
            camera_id, spec = known[picture.folder]
            if (picture.exif.width, picture.exif.height) != (spec.width, spec.height):
                raise RdcError(
                    f"this new picture is {picture.exif.width}x{picture.exif.height} but the "
                    f"pictures of folder {picture.folder or '.'!r} in the workspace are "
                    f"{spec.width}x{spec.height}; a folder is one camera calibration",
                    path=picture.source,
                    fix="put pictures of another camera, lens or zoom level in a folder of "
                    "their own",
                )
            cameras[picture.folder], camera_ids[picture.folder] = spec, camera_id
    fresh = [p for p in pictures if p.folder not in known]
    new_cameras: dict[int, CameraRow] = {}
    if fresh:
        specs, _ = folder_cameras(fresh, generic_model)
        for n, folder in enumerate(sorted(specs)):
            cameras[folder], camera_ids[folder] = specs[folder], first + n
            new_cameras[first + n] = specs[folder]
    return cameras, camera_ids, new_cameras


def add_new_pictures(
    workspace: Workspace,
    source: Path,
    options: NewPicturesStepOptions,
    extract_features: FeatureExtractor,
) -> list[Path]:
    """Step 1 of `picture_localization.py` (module docstring): the new pictures of `source`
    (`Input/Pictures`) into `workspace`, their features extracted into the staged database
    by `extract_features`; the paths written."""
    known = existing_images(workspace.thorough_db)
    names = picture_names(source, pic_ext=options.pic_ext, raw_ext=options.raw_ext)
    new = [name for name in names if name not in known]
    if not new:
        raise RdcError(
            f"no new pictures: the {len(names)} pictures of the input are all in the workspace "
            "already",
            path=source,
            fix="put the new pictures in Input/Pictures/<folder>/ (one folder per camera); to "
            "redo the later steps for the pictures added last, pass --begin_step 2",
        )
    system = workspace_system(workspace)
    check_system(system)
    logger.info("%d new pictures (%d in the workspace already)", len(new), len(names) - len(new))
    with ExitStack() as stack:
        # Entered first, renamed last: while the database lacks them, the pictures stay new.
        database = stack.enter_context(atomic_path(workspace.thorough_db))
        staging = Path(
            stack.enter_context(
                tempfile.TemporaryDirectory(prefix=".new_pictures_", dir=workspace.root)
            )
        )
        pictures, skipped = copy_pictures(
            source,
            staging / INDIVIDUAL_PICTURES,
            pic_ext=options.pic_ext,
            raw_ext=options.raw_ext,
            exclude=known,
        )
        if not pictures:
            raise RdcError(
                f"none of the {len(new)} new pictures can be read",
                path=skipped[0].source if skipped else source,
                fix="replace them by good copies (the warning above says what is wrong with each)",
            )
        write_skipped_list(workspace.unreadable_pictures, skipped)
        shutil.copyfile(workspace.thorough_db, database)
        first = max_ids(database)
        cameras, camera_ids, new_cameras = _cameras(
            pictures, workspace_folder_cameras(database), options.generic_model, first["camera"] + 1
        )
        xyz = gps_positions(pictures, system)
        table = pictures_table(
            pictures, cameras, xyz, workspace_centroid(workspace), camera_ids, first["image"] + 1
        )
        positions = table[["x", "y", "z"]].to_numpy(dtype=np.float64)
        rows = [
            ImageRow(int(i), str(name), int(c), tuple(p) if np.isfinite(p).all() else None)
            for i, name, c, p in zip(
                table["db_id"], table["image_path"], table["camera_id"], positions, strict=True
            )
        ]
        write_rows(database, new_cameras, rows)
        staged = [staging / p.name for p in pictures]
        generate_sky_masks(staged, staging, workspace.masks, overwrite=True)
        extract_features(database, staging, [p.name for p in pictures])

        georef = stack.enter_context(atomic_path(workspace.georef_txt))
        earlier = workspace.georef_txt.read_text() if workspace.georef_txt.is_file() else ""
        if earlier and not earlier.endswith("\n"):
            earlier += "\n"
        added = georef_lines(table["image_path"].tolist(), positions)
        georef.write_text(earlier + list_text(added))
        listing = stack.enter_context(atomic_path(workspace.pictures_metadata))
        if workspace.pictures_metadata.is_file():
            table = pd.concat([pd.read_csv(workspace.pictures_metadata), table], ignore_index=True)
        table.to_csv(listing, index=False, float_format="%.10g")
        new_list = stack.enter_context(atomic_path(workspace.new_pictures_list))
        new_list.write_text(list_text(p.name for p in pictures))
        for picture, path in zip(pictures, staged, strict=True):
            target = workspace.colmap_img_root / picture.name
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)
    logger.info(
        "%d new pictures in %d folders (%d new cameras), %d georeferenced",
        len(pictures),
        len(camera_ids),
        len(new_cameras),
        int(np.isfinite(positions).all(axis=1).sum()),
    )
    return [workspace.new_pictures_list, workspace.thorough_db]
