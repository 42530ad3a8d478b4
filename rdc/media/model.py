"""The inspection model: cameras and metadata poses of the video frames, no points.

Written at `COLMAP_img_root/Videos` (the original's place) for `colmap gui --import_path`.
Poses follow docs/formats.md: `R_cam_from_world = NED2cam @ R(q)^T @ world2NED` from the
metadata quaternion (body -> NED) and the camera centre in the world frame.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pycolmap

from rdc.formats.database import CameraRow
from rdc.frames import cam_from_world_from_ned_quat, matrix_to_quat_wxyz, translation_from_centre
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)


def cam_from_world_poses(
    q_body_to_ned_wxyz: npt.ArrayLike, centre_world_m: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """`(N, 4)` quaternions (qw, qx, qy, qz) and `(N, 3)` translations of `cam_from_world`
    from metadata orientations and world-frame camera centres."""
    rotation = cam_from_world_from_ned_quat(np.asarray(q_body_to_ned_wxyz, dtype=np.float64))
    translation = translation_from_centre(rotation, np.asarray(centre_world_m, dtype=np.float64))
    return matrix_to_quat_wxyz(rotation), translation


def build_model(
    cameras: dict[int, CameraRow],
    image_ids: npt.ArrayLike,
    names: list[str],
    camera_ids: npt.ArrayLike,
    q_cam_from_world_wxyz: npt.ArrayLike,
    t_cam_from_world: npt.ArrayLike,
) -> pycolmap.Reconstruction:
    """A reconstruction with the cameras, one rig per camera and one posed frame per image."""
    reconstruction = pycolmap.Reconstruction()
    for camera_id, spec in sorted(cameras.items()):
        camera = spec.to_pycolmap(camera_id)
        reconstruction.add_camera(camera)
        rig = pycolmap.Rig(rig_id=camera_id)
        rig.add_ref_sensor(camera.sensor_id)
        reconstruction.add_rig(rig)
    add_posed_images(
        reconstruction, image_ids, names, camera_ids, q_cam_from_world_wxyz, t_cam_from_world
    )
    return reconstruction


def add_posed_images(
    reconstruction: pycolmap.Reconstruction,
    image_ids: npt.ArrayLike,
    names: list[str],
    camera_ids: npt.ArrayLike,
    q_cam_from_world_wxyz: npt.ArrayLike,
    t_cam_from_world: npt.ArrayLike,
) -> None:
    """Add images (without 2D points) to `reconstruction`, each in a posed frame of its own
    on the rig of its camera (which must be in `reconstruction`; a rig is added for a camera
    without one). A frame's id is its image's id where that is free. The image ids must be
    free."""
    ids = np.asarray(image_ids, dtype=np.int64)
    cams = np.asarray(camera_ids, dtype=np.int64)
    quats = np.asarray(q_cam_from_world_wxyz, dtype=np.float64).reshape(-1, 4)
    trans = np.asarray(t_cam_from_world, dtype=np.float64).reshape(-1, 3)
    for i, name in enumerate(names):
        image_id, camera_id = int(ids[i]), int(cams[i])
        frame_id = image_id
        if reconstruction.exists_frame(frame_id):
            frame_id = max(reconstruction.frames) + 1
        frame = pycolmap.Frame(frame_id=frame_id, rig_id=_rig_of(reconstruction, camera_id))
        image = pycolmap.Image(name=name, camera_id=camera_id, image_id=image_id)
        frame.add_data_id(image.data_id)
        qw, qx, qy, qz = quats[i]
        frame.rig_from_world = pycolmap.Rigid3d(
            pycolmap.Rotation3d(np.array([qx, qy, qz, qw])), trans[i]
        )
        reconstruction.add_frame(frame)
        image.frame_id = frame_id
        reconstruction.add_image(image)


def _rig_of(reconstruction: pycolmap.Reconstruction, camera_id: int) -> int:
    """The id of the rig whose reference sensor is camera `camera_id` (added when none is)."""
    sensor = reconstruction.cameras[camera_id].sensor_id
    for rig_id, rig in reconstruction.rigs.items():
        if rig.ref_sensor_id == sensor:
            return int(rig_id)
        if rig.has_sensor(sensor):
            raise ValueError(f"camera {camera_id} is a secondary sensor of rig {rig_id}")
    rig = pycolmap.Rig(rig_id=max(reconstruction.rigs, default=0) + 1)
    rig.add_ref_sensor(sensor)
    reconstruction.add_rig(rig)
    return int(rig.rig_id)


def write_model_files(
    reconstruction: pycolmap.Reconstruction, folder: Path, output_format: str = "bin"
) -> list[Path]:
    """Write the model's files into `folder` (which holds other things too), each file
    atomically. `output_format` is `bin` or `txt`."""
    if output_format not in ("bin", "txt"):
        raise ValueError(f"{output_format=} but expected 'bin' or 'txt'")
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".rdc_model_", dir=folder) as scratch:
        if output_format == "bin":
            reconstruction.write_binary(scratch)
        else:
            reconstruction.write_text(scratch)
        produced = sorted(Path(scratch).iterdir())
        with ExitStack() as stack:
            for path in produced:
                tmp = stack.enter_context(atomic_path(folder / path.name))
                shutil.move(path, tmp)
    written = [folder / p.name for p in produced]
    logger.info(
        "inspection model with %d images and %d cameras in %s",
        reconstruction.num_images(),
        reconstruction.num_cameras(),
        folder,
    )
    return written
