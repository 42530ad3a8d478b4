"""The video cameras through the photogrammetry: which are held, what each started from and
what the bundle adjustments made of it, and step 4's gate on the change.

A video's intrinsics (`rdc.media.telemetry`, `video.json`'s `intrinsics`) come from a
calibration the user gives (`<stem>_calibration.txt`), from its telemetry (fields of view,
a 35 mm equivalent focal length, a metadata CSV's parameters) or from the generic model's
guess. Only a calibration is held through the mappings and bundle adjustments. Intrinsics
from telemetry are a prior: a DJI SRT's `focal_len` is a rounded 35 mm equivalent meant
against the frame's diagonal or its width, by drone and video mode, so a few percent off
either way, and a depth map rendered through a focal length 4.5 % short is 4.5 % wrong
everywhere. The mapper and the final bundle adjustment of step 4 refine them with the
pictures' cameras (focal lengths, and the principal point in the final adjustment).

After step 4, `Thorough/video_cameras.json` (`Workspace.video_cameras`) lists every video
camera of the model: its origin, its videos, its prior and refined parameters and the
focal length's relative change. A telemetry camera whose focal length moved more than
`--max_focal_change` (a share, `MAX_FOCAL_CHANGE`) stops the step, or only warns with
`--focal_gate warn`: either the telemetry is far off (give a calibration) or the model
is wrong. A calibration is checked too: a bundle adjustment of a copy of the model with
every camera free, and a warning when the focal length the data asks for is more than
`CALIBRATION_TOLERANCE` away from it (the model keeps the calibration).
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import read_model
from rdc.fsutil import write_text_atomic
from rdc.layout import VIDEOS
from rdc.media.videos import intrinsics_origin
from rdc.sfm.backend import BundleOptions, PhotogrammetryBackend

logger = logging.getLogger(__name__)

MAX_FOCAL_CHANGE = 0.15
"""`--max_focal_change`'s default: a telemetry focal length refined by more than this share
is not a rounding or a convention (the diagonal and the width conventions differ by 4 to
5 % on 4:3 and 16:9 frames), but a wrong value or a wrong model."""
CALIBRATION_TOLERANCE = 0.02
"""A calibration whose focal length the free bundle adjustment moves by more than this
share is reported (a warning, the summary and the report)."""


@dataclass(frozen=True)
class VideoCamera:
    """A camera of the videos, as step 3 made it."""

    camera_id: int
    origin: str
    """`calibration`, `telemetry` or `guess` (`rdc.media.telemetry.sources.INTRINSICS_ORIGINS`)."""
    videos: tuple[str, ...]
    """`<WxH>/<stem>` of the videos whose frames it is."""


def video_cameras(videos_root: Path) -> dict[int, VideoCamera]:
    """The cameras of step 3's videos under `videos_root` (`COLMAP_img_root/Videos`), by id,
    from each video's `video.json` and `metadata.csv`."""
    origins: dict[int, str] = {}
    videos: dict[int, list[str]] = {}
    for info_path in sorted(videos_root.glob("*/*/video.json")):
        metadata = info_path.with_name("metadata.csv")
        if not metadata.is_file():
            continue
        origin = intrinsics_origin(json.loads(info_path.read_text()))
        key = f"{info_path.parent.parent.name}/{info_path.parent.name}"
        ids = pd.read_csv(metadata, usecols=["camera_id"])["camera_id"].unique()
        for camera_id in (int(i) for i in ids):
            origins.setdefault(camera_id, origin)
            videos.setdefault(camera_id, []).append(key)
    return {i: VideoCamera(i, origins[i], tuple(videos[i])) for i in sorted(origins)}


def calibrated_cameras(videos_root: Path) -> frozenset[int]:
    """Ids of the video cameras a calibration gives: the ones the photogrammetry holds."""
    return frozenset(
        i for i, camera in video_cameras(videos_root).items() if camera.origin == "calibration"
    )


@dataclass(frozen=True)
class CameraChange:
    """One video camera's prior and what the data made of it."""

    camera: VideoCamera
    model: str
    prior: tuple[float, ...]
    refined: tuple[float, ...]
    """The model's parameters; for a calibration (held), the free adjustment's."""
    frames: int
    """Frames of the model seen through it."""

    @property
    def prior_focal(self) -> float:
        """The prior's focal length (the mean of fx and fy), pixels."""
        return _focal(self.model, self.prior)

    @property
    def refined_focal(self) -> float:
        return _focal(self.model, self.refined)

    @property
    def focal_change(self) -> float:
        """Relative change of the focal length, refined against prior."""
        return self.refined_focal / self.prior_focal - 1.0

    @property
    def held(self) -> bool:
        return self.camera.origin == "calibration"

    def describe(self) -> str:
        verb = "the data asks for" if self.held else "refined to"
        return (
            f"video camera {self.camera.camera_id} ({self.camera.origin}, "
            f"{', '.join(self.camera.videos)}): focal {self.prior_focal:.1f} px, "
            f"{verb} {self.refined_focal:.1f} px ({100 * self.focal_change:+.2f} %)"
        )

    def to_json(self) -> dict[str, object]:
        return {
            "camera_id": self.camera.camera_id,
            "origin": self.camera.origin,
            "videos": list(self.camera.videos),
            "model": self.model,
            "prior": list(self.prior),
            "refined": list(self.refined),
            "held": self.held,
            "frames": self.frames,
            "focal_change": self.focal_change,
        }

    @classmethod
    def from_json(cls, entry: dict[str, Any]) -> CameraChange:
        camera = VideoCamera(int(entry["camera_id"]), str(entry["origin"]), tuple(entry["videos"]))
        return cls(
            camera,
            str(entry["model"]),
            tuple(float(v) for v in entry["prior"]),
            tuple(float(v) for v in entry["refined"]),
            int(entry["frames"]),
        )


def _focal(model: str, params: tuple[float, ...]) -> float:
    idx = pycolmap.Camera(model=model, width=2, height=2).focal_length_idxs()
    return float(np.mean([params[i] for i in idx]))


def camera_changes(
    database: Path,
    model: pycolmap.Reconstruction,
    cameras: dict[int, VideoCamera],
    free: pycolmap.Reconstruction | None = None,
) -> list[CameraChange]:
    """The video cameras with a prior (not the generic guess) that `model` sees: the
    database's parameters (the prior) against the model's, or `free`'s for a calibration."""
    with pycolmap.Database.open(database) as db:
        priors = {c.camera_id: c for c in db.read_all_cameras()}
    seen: dict[int, int] = {}
    for image in model.images.values():
        if image.has_pose and image.name.startswith(f"{VIDEOS}/"):
            seen[image.camera_id] = seen.get(image.camera_id, 0) + 1
    changes = []
    for camera_id, camera in cameras.items():
        if camera.origin == "guess" or camera_id not in seen or camera_id not in priors:
            continue
        source = free if camera.origin == "calibration" and free is not None else model
        changes.append(
            CameraChange(
                camera,
                priors[camera_id].model.name,
                tuple(float(v) for v in priors[camera_id].params),
                tuple(float(v) for v in source.cameras[camera_id].params),
                seen[camera_id],
            )
        )
    return changes


def free_adjustment(backend: PhotogrammetryBackend, model_path: Path) -> pycolmap.Reconstruction:
    """A copy of the model at `model_path` bundle-adjusted with every camera free (focal
    length and distortion): what the data says of a calibration."""
    with tempfile.TemporaryDirectory(prefix="rdc_free_cameras_") as scratch:
        copy = Path(scratch) / "model"
        shutil.copytree(model_path, copy)
        backend.bundle_adjust(
            copy, copy, BundleOptions(refine_extra_params=True, refine_principal_point=False)
        )
        return read_model(copy)


def write_changes(path: Path, changes: list[CameraChange], max_change: float) -> None:
    payload = {
        "max_focal_change": max_change,
        "calibration_tolerance": CALIBRATION_TOLERANCE,
        "cameras": [c.to_json() for c in changes],
    }
    write_text_atomic(path, json.dumps(payload, indent=2) + "\n")


def read_changes(path: Path) -> list[CameraChange]:
    """The cameras of a `video_cameras.json` (none when it is not there)."""
    if not path.is_file():
        return []
    return [CameraChange.from_json(entry) for entry in json.loads(path.read_text())["cameras"]]


def check_changes(changes: list[CameraChange], max_change: float, stop: bool, where: Path) -> None:
    """Log every change; warn on a calibration the data disagrees with; stop (`stop`) or
    warn on a telemetry focal length that moved more than `max_change`."""
    too_far = []
    for change in changes:
        logger.info("%s", change.describe())
        if change.held and abs(change.focal_change) > CALIBRATION_TOLERANCE:
            logger.warning(
                "%s: more than %.0f %% from the calibration, which is kept: is it this "
                "camera's, at this video mode?",
                change.describe(),
                100 * CALIBRATION_TOLERANCE,
            )
        elif not change.held and abs(change.focal_change) > max_change:
            too_far.append(change)
    if not too_far:
        return
    message = (
        f"telemetry focal length changed by more than {100 * max_change:.0f} % in the "
        "photogrammetry: " + "; ".join(c.describe() for c in too_far)
    )
    fix = (
        "check the video's telemetry (its focal length, its video mode) and give a "
        "<stem>_calibration.txt beside the video; --focal_gate warn goes on with the refined "
        "focal length, --max_focal_change moves the bound"
    )
    if stop:
        raise RdcError(message, path=where, fix=fix)
    logger.warning("%s (%s)", message, fix)
