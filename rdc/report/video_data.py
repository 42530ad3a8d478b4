"""What the report shows of each video, read from whatever of it exists.

A video is known by its `<WxH>/<stem>` from any of the places the pipeline writes it:
its frames folder (step 3), its models (step 6), its dataset folder (step 11). Each
reader returns None when its files are not there, so a run that stopped early gives
what it has.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rdc.layout import INDIVIDUAL_PICTURES, VideoFolder, VideoWorkspace
from rdc.report.clouds import transformed
from rdc.report.context import ReportContext

F64 = NDArray[np.float64]

NOT_REGISTERED, LOCALIZED, INTERPOLATED = 0, 1, 2
STATE_NAMES = ("not registered", "localized", "interpolated")


@dataclass(frozen=True)
class VideoPaths:
    """Where the pipeline put one video's files (each may not exist)."""

    resolution: str
    stem: str
    frames: VideoFolder
    """Its frames and `metadata.csv`: the raw output's copy, else the workspace's."""
    models: VideoWorkspace
    """Its `final` model and interpolated frames: the raw output's copy, else the workspace's."""
    depth: Path
    dataset: Path
    visualization: Path

    @property
    def key(self) -> str:
        return f"{self.resolution}/{self.stem}"

    def dataset_frame(self, image_path: str, suffix: str = ".jpg") -> Path:
        """The dataset's file of the frame `image_path` (step 11 names a video's frames after
        their image's stem): its `.jpg`, or with `suffix` its `.npy`."""
        return self.dataset / f"{Path(image_path).stem}{suffix}"

    def info(self) -> dict[str, object]:
        """`video.json` (step 3), {} when absent or unreadable."""
        try:
            data = json.loads(self.frames.info.read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}


def _pairs(root: Path) -> list[tuple[str, str]]:
    if not root.is_dir():
        return []
    return [
        (resolution.name, stem.name)
        for resolution in sorted(root.iterdir())
        if resolution.is_dir() and resolution.name.lower() != INDIVIDUAL_PICTURES.lower()
        for stem in sorted(resolution.iterdir())
        if stem.is_dir()
    ]


def find_videos(ctx: ReportContext) -> list[VideoPaths]:
    """Every video any tree of the run knows, sorted by `<WxH>/<stem>`."""
    layout = ctx.layout
    workspace, raw, converted = layout.workspace, layout.raw, layout.converted
    keys: set[tuple[str, str]] = set()
    for root in (
        workspace.videos,
        raw.colmap_img_root / "Videos",
        workspace.video_reconstructions,
        raw.models,
        converted.dataset,
    ):
        keys.update(_pairs(root))
    videos = []
    for resolution, stem in sorted(keys):
        frames = raw.video_folder(resolution, stem)
        if not frames.metadata.is_file():
            frames = workspace.video_folder(resolution, stem)
        models = raw.video_models(resolution, stem)
        if not models.final_model.is_dir():
            models = workspace.video_workspace(resolution, stem)
        videos.append(
            VideoPaths(
                resolution,
                stem,
                frames,
                models,
                raw.video_depth(stem),
                converted.video_dataset(resolution, stem),
                converted.video_visualization(resolution, stem),
            )
        )
    return videos


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file ([] when absent)."""
    if not path.is_file():
        return []
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def _flag(value: str | None) -> bool:
    return str(value).strip().lower() in ("1", "true", "1.0")


@dataclass(frozen=True)
class FrameStates:
    """Every frame of a video with its state: localized, interpolated or not registered."""

    frames: NDArray[np.int64]
    states: NDArray[np.int8]
    image_paths: list[str]
    source: str
    """Which file said so, for the caption."""

    def count(self, state: int) -> int:
        return int((self.states == state).sum())


def frame_states(video: VideoPaths) -> FrameStates | None:
    """From the dataset's `metadata.csv` (step 11), else from the video's frames list and its
    final model (step 6); None when neither exists."""
    rows = read_rows(video.dataset / "metadata.csv")
    if rows and {"frame", "registered", "interpolated"} <= set(rows[0]):
        states = [
            INTERPOLATED
            if _flag(r["interpolated"])
            else LOCALIZED
            if _flag(r["registered"])
            else NOT_REGISTERED
            for r in rows
        ]
        return FrameStates(
            np.array([int(float(r["frame"])) for r in rows], dtype=np.int64),
            np.array(states, dtype=np.int8),
            [r.get("image_path", "") for r in rows],
            "the dataset's metadata.csv",
        )
    rows = read_rows(video.frames.metadata)
    if not rows or not video.models.final_model.is_dir():
        return None
    localized = set(localized_centres(video))
    interpolated: set[str] = set()
    if video.models.interpolated_frames.is_file():
        interpolated = set(video.models.interpolated_frames.read_text().split())
    paths = [r["image_path"] for r in rows]
    states = [
        INTERPOLATED if p in interpolated else LOCALIZED if p in localized else NOT_REGISTERED
        for p in paths
    ]
    frames = [int(float(r.get("frame") or i + 1)) for i, r in enumerate(rows)]
    return FrameStates(
        np.array(frames, dtype=np.int64),
        np.array(states, dtype=np.int8),
        paths,
        "the video's metadata.csv and final model",
    )


def localized_centres(video: VideoPaths) -> dict[str, F64]:
    """Camera centre of every posed image of the final model (reconstruction frame)."""
    from rdc.dataset.io import read_final_model

    if not video.models.final_model.is_dir():
        return {}
    centres = {}
    for name, image in read_final_model(video.models.final_model).items():
        rotation, translation = image.cam_from_world[:, :3], image.cam_from_world[:, 3]
        centres[name] = -rotation.T @ translation
    return centres


@dataclass(frozen=True)
class Trajectory:
    """Positions of one video in the lidar's frame (metres), each with its frame number."""

    telemetry_frames: NDArray[np.int64]
    telemetry: F64
    localized_frames: NDArray[np.int64]
    localized: F64

    def distances_m(self) -> F64:
        """Per frame with both, the distance of the localized position to the telemetry's."""
        common, i, j = np.intersect1d(
            self.telemetry_frames, self.localized_frames, return_indices=True
        )
        if common.size == 0:
            return np.zeros(0)
        return np.asarray(np.linalg.norm(self.telemetry[i] - self.localized[j], axis=1))


def trajectory(ctx: ReportContext, video: VideoPaths) -> Trajectory | None:
    """Telemetry positions (`metadata.csv`'s x, y, z where valid) and localized camera
    centres moved by `matrix_thorough.txt` (identity without one); None with neither."""
    rows = read_rows(video.frames.metadata)
    frame_of = {r["image_path"]: int(float(r.get("frame") or 0)) for r in rows}
    telemetry_frames, telemetry = [], []
    for row in rows:
        try:
            xyz = [float(row[axis]) for axis in "xyz"]
        except (KeyError, TypeError, ValueError):
            continue
        if np.isfinite(xyz).all() and row.get("location_valid", "1") not in ("0", "False"):
            telemetry_frames.append(int(float(row.get("frame") or 0)))
            telemetry.append(xyz)
    centres = localized_centres(video)
    matrix = ctx.registration()
    names = sorted(centres, key=lambda n: frame_of.get(n, 0))
    localized = np.array([centres[n] for n in names], dtype=np.float64).reshape(-1, 3)
    if matrix is not None:
        localized = transformed(localized, matrix)
    if not telemetry and not len(localized):
        return None
    return Trajectory(
        np.array(telemetry_frames, dtype=np.int64),
        np.array(telemetry, dtype=np.float64).reshape(-1, 3),
        np.array([frame_of.get(n, 0) for n in names], dtype=np.int64),
        localized,
    )
