"""Reading, writing and reshaping COLMAP models (pycolmap `Reconstruction`s)."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import pycolmap

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)

ModelFormat = Literal["bin", "txt"]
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


def poses_only_model(
    source: pycolmap.Reconstruction, image_ids: Iterable[int]
) -> pycolmap.Reconstruction:
    """A model with only `image_ids` of `source`: their cameras and poses, no points.

    Image ids, names and camera ids are kept, so the result still lines up with
    the database and the video's metadata.
    """
    out = pycolmap.Reconstruction()
    for image_id in image_ids:
        image = source.images[image_id]
        if not out.exists_camera(image.camera_id):
            out.add_camera_with_trivial_rig(source.cameras[image.camera_id])
        copy = pycolmap.Image(name=image.name, camera_id=image.camera_id, image_id=image_id)
        if image.has_pose:
            out.add_image_with_trivial_frame(copy, image.cam_from_world())
        else:
            out.add_image_with_trivial_frame(copy)
    return out


def images_by_name(rec: pycolmap.Reconstruction) -> dict[str, int]:
    """Image name -> image id."""
    return {image.name: image_id for image_id, image in rec.images.items()}
