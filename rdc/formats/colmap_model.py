"""Reading, writing and reshaping COLMAP models (pycolmap `Reconstruction`s)."""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)

ModelFormat = Literal["bin", "txt"]

FORMAT_NAMES: dict[str, ModelFormat] = {"txt": "txt", "bin": "bin", ".txt": "txt", ".bin": "bin"}
"""What the scripts' `--output_format` takes: `txt`, `bin`, or the original's `.txt`, `.bin`."""
_MODEL_FILES = ("cameras", "images")


def model_format(folder: Path) -> ModelFormat | None:
    """`"bin"` or `"txt"` for a folder holding a COLMAP model, None when it holds none."""
    formats: tuple[ModelFormat, ...] = ("bin", "txt")
    for fmt in formats:
        if all((folder / f"{name}.{fmt}").is_file() for name in _MODEL_FILES):
            return fmt
    return None


def read_model(folder: Path | str) -> pycolmap.Reconstruction:
    """The COLMAP model (binary or text) in `folder`."""
    folder = Path(folder)
    if model_format(folder) is None:
        raise RdcError(
            "no COLMAP model here (cameras and images .bin or .txt files)",
            path=folder,
            fix="give the folder of a model written by COLMAP or rdc",
        )
    try:
        return pycolmap.Reconstruction(folder)
    except Exception as error:  # pycolmap raises plain RuntimeErrors on corrupt files
        raise RdcError(
            f"cannot read this COLMAP model: {error}", path=folder, fix="re-create the model"
        ) from error


def write_model(rec: pycolmap.Reconstruction, folder: Path | str, fmt: ModelFormat = "bin") -> Path:
    """Write `rec` into `folder` (replacing what is there) atomically."""
    folder = Path(folder)
    with atomic_path(folder) as tmp:
        tmp.mkdir()
        if fmt == "txt":
            rec.write_text(tmp)
        else:
            rec.write_binary(tmp)
    return folder


def check_model_file_name(path: Path, part: str) -> None:
    """`path` names a `<part>.txt` or `<part>.bin`-like file (text or binary by its suffix)."""
    if Path(path).suffix not in (".txt", ".bin"):
        raise RdcError(
            f"the output {part} file must end in .txt or .bin",
            path=path,
            fix=f"name it {part}.txt or {part}.bin",
        )


def write_model_file(rec: pycolmap.Reconstruction, output: Path, part: str) -> Path:
    """Write only the `part` file (`cameras`, `images`) of `rec` at `output`, atomically."""
    output = Path(output)
    check_model_file_name(output, part)
    with tempfile.TemporaryDirectory() as tmp:
        if output.suffix == ".txt":
            rec.write_text(tmp)
        else:
            rec.write_binary(tmp)
        with atomic_path(output) as out:
            shutil.copyfile(Path(tmp) / f"{part}{output.suffix}", out)
    return output


def copy_image(
    target: pycolmap.Reconstruction,
    source: pycolmap.Reconstruction,
    image_id: int,
    *,
    with_keypoints: bool = True,
) -> None:
    """Add image `image_id` of `source` to `target`, with its camera, rig, frame and pose.

    Image, camera and rig ids are kept: the models come from copies of one
    database, where they name the same images and cameras. The frame id too,
    unless `target` already uses it for another frame. The image's 2D points are copied
    without their 3D points (or not at all without `with_keypoints`).
    """
    image = source.images[image_id]
    frame = source.frames[image.frame_id]
    if not target.exists_camera(image.camera_id):
        target.add_camera(source.cameras[image.camera_id])
    if not target.exists_rig(frame.rig_id):
        target.add_rig(source.rigs[frame.rig_id])
    frame_id = frame.frame_id
    if target.exists_frame(frame_id):
        # Frame ids are the database's autoincrement, which copies of one database may hand
        # out twice; images (not frames) are what the models share, so give it a new one.
        frame_id = max(target.frames, default=0) + 1
    copy_frame = pycolmap.Frame()
    copy_frame.frame_id = frame_id
    copy_frame.rig_id = frame.rig_id
    copy_frame.add_data_id(image.data_id)
    if frame.has_pose():
        copy_frame.rig_from_world = frame.rig_from_world
    target.add_frame(copy_frame)
    keypoints = np.array([p.xy for p in image.points2D], dtype=np.float64).reshape(-1, 2)
    copy = pycolmap.Image(
        name=image.name,
        keypoints=keypoints if with_keypoints else np.zeros((0, 2)),
        camera_id=image.camera_id,
        image_id=image_id,
    )
    copy.frame_id = frame_id
    target.add_image(copy)
    if frame.has_pose():
        target.register_frame(frame_id)


def poses_only_model(
    source: pycolmap.Reconstruction, image_ids: Iterable[int]
) -> pycolmap.Reconstruction:
    """A model with only `image_ids` of `source`: their cameras and poses, no points.

    Image, camera, rig and frame ids are kept, so the result still lines up with
    the database and the video's metadata.
    """
    out = pycolmap.Reconstruction()
    for image_id in image_ids:
        copy_image(out, source, image_id, with_keypoints=False)
    return out


def images_by_name(rec: pycolmap.Reconstruction) -> dict[str, int]:
    """Image name -> image id."""
    return {image.name: image_id for image_id, image in rec.images.items()}
