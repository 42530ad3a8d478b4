"""How far a COLMAP model's cameras are from a synthetic scene's truth, in the world frame.

For a model that should already be in the world frame (`Thorough/georef` after
georegistration, a video's final model): no alignment, each image's camera
centre and rotation are compared with the true ones. Images are matched by
name: `Individual_pictures/<path under Input/Pictures>` with the pictures'
truth, `<stem>_<frame:05d>.<ext>` (any folder) with the video frames' truth;
other images are ignored.

`python -m rdc.cli.synthetic_model_errors --truth DIR/truth --model MODEL` prints a
JSON object: images compared, median and max centre error (metres), median
rotation error (degrees).
"""

from __future__ import annotations

import re
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pycolmap

from rdc.frames import camera_centre, rotation_angle_deg
from rdc.layout import INDIVIDUAL_PICTURES
from rdc.synthetic.truth import frame_stem, load_truth

_FRAME = re.compile(r"^(?P<stem>.+)_(?P<frame>\d{5})$")


def true_poses(truth_dir: Path | str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Key -> (true cam_from_world rotation, translation): pictures and video frames.

    Keys: `Individual_pictures/<picture path>` and `<stem>_<frame:05d>`.
    """
    truth = load_truth(truth_dir)
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    names, rotations, translations = truth.pictures()
    for name, r, t in zip(names, rotations, translations, strict=True):
        poses[f"{INDIVIDUAL_PICTURES}/{name}"] = (r, t)
    for stem in truth.video_stems:
        video = truth.video(stem)
        for frame, r, t in zip(
            video.frames, video.cam_from_world_r, video.cam_from_world_t, strict=True
        ):
            poses[frame_stem(stem, frame)] = (r, t)
    return poses


def _key(image_name: str) -> str:
    path = PurePosixPath(image_name)
    if path.parts and path.parts[0] == INDIVIDUAL_PICTURES:
        return image_name
    return path.stem if _FRAME.match(path.stem) else image_name


def model_errors(truth_dir: Path | str, model: Path | str) -> dict[str, Any]:
    """Centre and rotation errors of `model`'s posed images that the truth knows."""
    poses = true_poses(truth_dir)
    reconstruction = pycolmap.Reconstruction(str(model))
    centre_errors, rotation_errors = [], []
    for image in reconstruction.images.values():
        key = _key(image.name)
        if not image.has_pose or key not in poses:
            continue
        true_r, true_t = poses[key]
        pose = image.cam_from_world()
        rotation = np.asarray(pose.rotation.matrix())
        centre = np.asarray(image.projection_center())
        centre_errors.append(float(np.linalg.norm(centre - camera_centre(true_r, true_t))))
        rotation_errors.append(float(rotation_angle_deg(rotation, true_r)))
    if not centre_errors:
        return {"images": 0}
    return {
        "images": len(centre_errors),
        "centre_error_median_m": float(np.median(centre_errors)),
        "centre_error_max_m": float(np.max(centre_errors)),
        "rotation_error_median_deg": float(np.median(rotation_errors)),
    }
