"""One video's model: extracting its frames from a bigger model, filtering its trajectory.

A video's `metadata.csv` (written by step 3) has one row per frame with at least
`image_path` (relative to the image root, the model's image names) and `time`
(microseconds); `db_id` (the image id reserved in the database) and `camera_id`
are used when present, to give interpolated frames their ids.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import images_by_name, poses_only_model
from rdc.media import metadata as media_metadata
from rdc.sfm.trajectory import FilterSettings, filter_trajectory

logger = logging.getLogger(__name__)

REQUIRED_COLUMNS = ("image_path", "time")


def read_frames_in_time_order(path: Path) -> pd.DataFrame:
    """A video's metadata.csv (`rdc.media.metadata`), sorted by time, times checked unique."""
    metadata = media_metadata.read_video_metadata(path, required=REQUIRED_COLUMNS)
    if metadata["time"].duplicated().any():
        raise RdcError("two frames share a time stamp", path=path, fix="re-run step 3")
    return metadata.sort_values("time").reset_index(drop=True)


def extract_video(rec: pycolmap.Reconstruction, metadata: pd.DataFrame) -> pycolmap.Reconstruction:
    """The frames of `rec` listed in `metadata`, their cameras and poses, no points."""
    by_name = images_by_name(rec)
    ids = [by_name[name] for name in metadata["image_path"] if name in by_name]
    ids = [i for i in ids if rec.images[i].has_pose]
    logger.info("%d of the video's %d frames are localized in the model", len(ids), len(metadata))
    return poses_only_model(rec, ids)


def read_picture_list(path: Path) -> list[str]:
    """The non-empty lines of a picture list (image paths relative to the image root)."""
    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "no such picture list",
            path=path,
            fix="give a text file with one image path (relative to the image root) a line",
        )
    names = [line.strip() for line in path.read_text().splitlines() if line.strip()]
    if not names:
        raise RdcError(
            "the picture list is empty",
            path=path,
            fix="list one image path (relative to the image root, as in the model) a line",
        )
    return names


def extract_pictures(
    rec: pycolmap.Reconstruction, names: list[str], list_path: Path | None = None
) -> pycolmap.Reconstruction:
    """The localized images of `rec` named in `names` (listed at `list_path`), their
    cameras and poses, no points. Raises `RdcError` when none of them is in `rec`."""
    by_name = images_by_name(rec)
    ids = [by_name[name] for name in dict.fromkeys(names) if name in by_name]
    ids = [i for i in ids if rec.images[i].has_pose]
    if not ids:
        raise RdcError(
            f"none of the {len(names)} listed pictures (e.g. {names[0]}) is localized in the model",
            path=list_path,
            fix="list image paths relative to the image root, as the model's image names "
            "are (e.g. Individual_pictures/<folder>/<file>)",
        )
    logger.info("%d of the %d listed pictures are localized in the model", len(ids), len(names))
    return poses_only_model(rec, ids)


@dataclass(frozen=True)
class FilterReport:
    frames: int
    registered: int
    rejected: list[str]
    interpolated: list[str]
    threshold_t: float = 0.0
    """The video's position threshold (metres; `rdc.sfm.trajectory`)."""
    threshold_q: float = 0.0
    """Its rotation threshold (radians)."""
    rejected_for_rotation: int = 0
    """Of the rejected frames, those rejected for their rotation (the others: position)."""

    def to_json(self) -> dict[str, object]:
        return {
            "frames": self.frames,
            "registered": self.registered,
            "rejected": len(self.rejected),
            "rejected_for_rotation": self.rejected_for_rotation,
            "interpolated": len(self.interpolated),
            "threshold_m": self.threshold_t,
            "threshold_deg": math.degrees(self.threshold_q),
            "rejected_frames": self.rejected,
            "interpolated_frames": self.interpolated,
        }

    def describe(self) -> str:
        """One line: what the filter took from the video, and why."""
        rotation = self.rejected_for_rotation
        return (
            f"{len(self.rejected)} of {self.registered} localized frames rejected by the "
            f"trajectory filter ({len(self.rejected) - rotation} for their position, {rotation} "
            f"for their rotation; thresholds {100 * self.threshold_t:.1f} cm, "
            f"{math.degrees(self.threshold_q):.2f} deg), {len(self.interpolated)} frames "
            "interpolated (no depth)"
        )

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FilterReport:
        return cls(
            int(data["frames"]),
            int(data["registered"]),
            [str(name) for name in data["rejected_frames"]],
            [str(name) for name in data["interpolated_frames"]],
            float(data["threshold_m"]),
            math.radians(float(data["threshold_deg"])),
            int(data["rejected_for_rotation"]),
        )


def read_filter_report(path: Path) -> FilterReport | None:
    """A video's `trajectory_filter.json` (step 6 with `--filter_models`), None if absent."""
    if not path.is_file():
        return None
    return FilterReport.from_json(json.loads(path.read_text()))


def filter_video_model(
    rec: pycolmap.Reconstruction,
    metadata: pd.DataFrame,
    settings: FilterSettings | None = None,
) -> tuple[pycolmap.Reconstruction, FilterReport]:
    """The video's model with impossible poses replaced and gaps interpolated.

    `rec` holds (at least) the video's localized frames; the result holds every
    frame that is localized or interpolated, without points.
    """
    by_name = images_by_name(rec)
    names = list(metadata["image_path"])
    n = len(names)
    centres = np.full((n, 3), np.nan)
    quats = np.full((n, 4), np.nan)
    for i, name in enumerate(names):
        image_id = by_name.get(name)
        if image_id is not None and rec.images[image_id].has_pose:
            pose = rec.images[image_id].cam_from_world()
            centres[i] = rec.images[image_id].projection_center()
            quats[i] = pose.rotation.quat
    times_s = metadata["time"].to_numpy(dtype=np.float64) / 1e6
    result = filter_trajectory(times_s, centres, quats, settings)

    registered_rows = [i for i in range(n) if np.isfinite(centres[i]).all()]
    out = pycolmap.Reconstruction()
    used_ids = set(rec.images)
    next_id = max(used_ids, default=0) + 1
    for i in (int(i) for i in np.flatnonzero(result.localized)):
        name = names[i]
        if name in by_name:
            image_id = by_name[name]
            camera_id = rec.images[image_id].camera_id
        else:
            image_id, camera_id = _ids_for(metadata, i, rec, by_name, names, registered_rows)
            if image_id is None or image_id in used_ids:
                image_id, next_id = next_id, next_id + 1
            used_ids.add(image_id)
        if not out.exists_camera(camera_id):
            out.add_camera_with_trivial_rig(rec.cameras[camera_id])
        rotation = pycolmap.Rotation3d(result.quats_xyzw[i])
        translation = -(rotation.matrix() @ result.centres[i])
        image = pycolmap.Image(name=name, camera_id=camera_id, image_id=int(image_id))
        out.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rotation, translation))
    report = FilterReport(
        frames=n,
        registered=len(registered_rows),
        rejected=[names[i] for i in np.flatnonzero(result.rejected)],
        interpolated=[names[i] for i in np.flatnonzero(result.interpolated)],
        threshold_t=result.threshold_t,
        threshold_q=result.threshold_q,
        rejected_for_rotation=int(np.sum(result.rejected_for_rotation))
        if result.rejected_for_rotation is not None
        else 0,
    )
    return out, report


def _ids_for(
    metadata: pd.DataFrame,
    row: int,
    rec: pycolmap.Reconstruction,
    by_name: dict[str, int],
    names: list[str],
    registered_rows: list[int],
) -> tuple[int | None, int]:
    """Image id and camera id of an interpolated frame: from the metadata, else its neighbour's."""
    image_id = None
    if "db_id" in metadata.columns and pd.notna(metadata.at[row, "db_id"]):
        image_id = int(metadata.at[row, "db_id"])
    nearest = min(registered_rows, key=lambda r: abs(r - row))
    camera_id = rec.images[by_name[names[nearest]]].camera_id
    if "camera_id" in metadata.columns and pd.notna(metadata.at[row, "camera_id"]):
        candidate = int(metadata.at[row, "camera_id"])
        if rec.exists_camera(candidate):
            camera_id = candidate
    return image_id, camera_id
