"""The ground-truth density of each frame: the share of its pixels that have a depth.

Read from the converted dataset's `.npy` maps (step 11) when there, else from the raw
depth maps (step 10). A long video is sampled: at most `MAX_FRAMES` frames, evenly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rdc.report.video_data import FrameStates, VideoPaths

MAX_FRAMES = 300
"""Frames read per video at most (each a depth map to read: docs/report.md)."""


@dataclass(frozen=True)
class Density:
    """Per sampled frame, the share of pixels with ground truth (NaN: no depth map)."""

    frames: NDArray[np.int64]
    share: NDArray[np.float64]
    source: str

    @property
    def with_depth(self) -> int:
        return int(np.isfinite(self.share).sum())


def depth_share(depth: NDArray[np.floating]) -> float:
    """The share of the map's pixels with a depth (finite, positive); NaN for an empty map."""
    return float((np.isfinite(depth) & (depth > 0)).mean()) if depth.size else float("nan")


def sampled(count: int, at_most: int) -> NDArray[np.int64]:
    """`at_most` indices of `range(count)`, evenly spread, first and last included."""
    if count <= at_most:
        return np.arange(count, dtype=np.int64)
    return np.unique(np.linspace(0, count - 1, at_most).round().astype(np.int64))


def frame_density(video: VideoPaths, states: FrameStates) -> Density | None:
    """The density of the frames of `states` (sampled), or None without any depth map."""
    take = sampled(len(states.frames), MAX_FRAMES)
    paths = [states.image_paths[i] for i in take]
    if video.dataset.is_dir() and any(video.dataset.glob("*.npy")):
        share = [_dataset_share(video, p) for p in paths]
        source = "the converted dataset's depth maps (.npy)"
    elif video.depth.is_dir():
        share = _raw_shares(video, paths)
        source = "the raw depth maps (Raw_output/ground_truth_depth)"
    else:
        return None
    return Density(states.frames[take], np.array(share, dtype=np.float64), source)


def _dataset_share(video: VideoPaths, image_path: str) -> float:
    path = video.dataset_frame(image_path, ".npy")
    if not path.is_file():
        return float("nan")
    return depth_share(np.load(path, mmap_mode="r"))


def _raw_shares(video: VideoPaths, paths: list[str]) -> list[float]:
    from rdc.dataset.io import depth_file, read_final_model
    from rdc.formats.depth_maps import read_depth_map

    cameras = {}
    if video.models.final_model.is_dir():
        cameras = {n: i.camera for n, i in read_final_model(video.models.final_model).items()}
    shares = []
    for image_path in paths:
        path = depth_file(video.depth, image_path)
        camera = cameras.get(image_path)
        if path is None or camera is None:
            shares.append(float("nan"))
            continue
        shares.append(depth_share(read_depth_map(path, camera.width, camera.height)))
    return shares
