"""A few of a video's 4-panel frames (image, depth, both, occlusion depth), at full size.

Taken from the visualization video step 11 writes (decoded with PyAV) when it is there,
else made from the dataset's frame and depth map (`rdc.dataset.visualization`), without
the occlusion panel, which the dataset does not keep.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rdc.report.density import sampled
from rdc.report.plots import safe_name
from rdc.report.video_data import INTERPOLATED, LOCALIZED, STATE_NAMES, FrameStates, VideoPaths

COUNT = 3
"""Frames shown per video."""
MIN_WIDTH_PX = 480
"""Smaller frames (a tiny scene's) are shown enlarged by a whole factor, pixels kept sharp."""


@dataclass(frozen=True)
class PanelFrame:
    """One 4-panel frame written in the report folder."""

    frame: int
    file: str
    state: str
    source: str
    width: int
    """Pixels."""

    @property
    def zoom(self) -> int:
        """How many times larger the page shows it: 1 unless narrower than `MIN_WIDTH_PX`."""
        return max(1, -(-MIN_WIDTH_PX // max(self.width, 1)))


def _chosen(states: FrameStates, has_image: list[bool], count: int) -> list[int]:
    """Indices of `count` frames with an image spread over the video, localized ones first."""
    with_image = [i for i, ok in enumerate(has_image) if ok]
    localized = [i for i in with_image if states.states[i] == LOCALIZED]
    pool = localized or with_image
    return [pool[k] for k in sampled(len(pool), count)]


def panel_frames(out: Path, video: VideoPaths, states: FrameStates) -> list[PanelFrame]:
    """Write up to `COUNT` 4-panel frames of `video` in `out`; [] without a dataset folder."""
    if not video.dataset.is_dir():
        return []
    images = [video.dataset_frame(p) for p in states.image_paths]
    has_image = [p.is_file() for p in images]
    chosen = _chosen(states, has_image, COUNT)
    if not chosen:
        return []
    prefix = safe_name(video.key)
    if video.visualization.is_file():
        rank = {index: k for k, index in enumerate(i for i, ok in enumerate(has_image) if ok)}
        decoded = _decode(video.visualization, {rank[i]: i for i in chosen})
        written = []
        for index, bgr in decoded.items():
            name = f"{prefix}_frame_{states.frames[index]:05d}.png"
            cv2.imwrite(str(out / name), bgr)
            written.append(_panel(states, index, name, "the visualization video", bgr))
        if written:
            return written
    from rdc.dataset.visualization import four_panels

    written = []
    for index in chosen:
        read = cv2.imread(str(images[index]), cv2.IMREAD_COLOR)
        if read is None:
            continue
        image = np.asarray(read, dtype=np.uint8)
        depth_path = images[index].with_suffix(".npy")
        depth = np.load(depth_path).astype(np.float32) if depth_path.is_file() else None
        panels = four_panels(
            image, depth, None, interpolated=bool(states.states[index] == INTERPOLATED)
        )
        name = f"{prefix}_frame_{states.frames[index]:05d}.png"
        cv2.imwrite(str(out / name), panels)
        written.append(_panel(states, index, name, "the dataset's frame and depth", panels))
    return written


def _panel(
    states: FrameStates, index: int, name: str, source: str, image: np.ndarray
) -> PanelFrame:
    state = STATE_NAMES[states.states[index]]
    return PanelFrame(int(states.frames[index]), name, state, source, int(image.shape[1]))


def _decode(path: Path, wanted: dict[int, int]) -> dict[int, np.ndarray]:
    """Frames of the video at `path` by their position: {frame index: BGR image} for
    `wanted` (position -> index); decoding stops after the last one."""
    import av

    found: dict[int, np.ndarray] = {}
    last = max(wanted)
    with av.open(str(path)) as container:
        for position, frame in enumerate(container.decode(video=0)):
            if position in wanted:
                found[wanted[position]] = frame.to_ndarray(format="bgr24")
            if position >= last:
                break
    return found
