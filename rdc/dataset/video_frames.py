"""Converting one frame: resized image, block-minimum depth `.npy`, 4-panel visualization.

A frame is a `ConversionJob` (plain, picklable values) so that frames can be processed in
worker processes (`convert_frames`); this module imports nothing heavy.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from rdc.dataset.visualization import UInt8Image, four_panels
from rdc.errors import RdcError
from rdc.formats.depth_maps import read_depth_map
from rdc.gt.boundary import sliding_extreme

logger = logging.getLogger(__name__)

SIZE_FIX = (
    "depth maps must be at the camera resolution of the final model: pass the --final_model "
    "the ground truth was made with, or regenerate the ground truth (step 10)"
)


@dataclass(frozen=True)
class ConversionJob:
    """What converting one frame needs."""

    image_path: Path
    output_name: str
    """File name stem in the dataset folder, e.g. `vid1_00001`."""
    output_dir: Path
    camera_size: tuple[int, int] | None
    """(width, height) of the frame's camera in the final model (the raw depth's size);
    None for a frame without camera: its image size is used."""
    downscale: int
    depth_path: Path | None = None
    occlusion_path: Path | None = None
    occlusion_check: bool = True
    """With an occlusion map: empty the output pixels whose block the occluders show nearer
    (`checked_block_min`)."""
    save_depth: bool = True
    """False for interpolated frames: their depth is not trusted, no `.npy` is written."""
    interpolated: bool = False
    visualization: bool = False
    png_dir: Path | None = None
    """Where to write `<output_name>.png`; None returns the visualization instead."""
    jpeg_quality: int = 95


@dataclass(frozen=True)
class FrameResult:
    output_name: str
    image_written: bool
    depth_written: bool
    visualization: UInt8Image | None = None


@dataclass(frozen=True)
class _Failure:
    """An `RdcError` raised in a worker, carried back as plain values."""

    what: str
    path: str | None
    fix: str | None


def block_min_depth(depth_m: NDArray[np.float32], downscale: int) -> NDArray[np.float32]:
    """Depth shrunk by `downscale`: each output pixel is the minimum of the finite depths of
    its `downscale` x `downscale` block, `inf` if the block has none.

    The map is first cropped to a multiple of `downscale` (last rows and columns), the
    same crop as the image and intrinsics (`CameraInfo.downscaled`).
    """
    h, w = depth_m.shape
    hs, ws = h // downscale, w // downscale
    cropped = depth_m[: hs * downscale, : ws * downscale]
    cropped = np.where(np.isfinite(cropped) & (cropped > 0), cropped, np.inf)
    blocks = cropped.reshape(hs, downscale, ws, downscale)
    return blocks.min(axis=(1, 3)).astype(np.float32)


OCCLUSION_RIM_PX = 1
"""Full-resolution pixels around a block where a nearer occluder also empties it."""
OCCLUSION_SLACK = 0.03
"""Relative depth by which an occluder must be nearer than a block's depth to empty it."""
OCCLUSION_TOLERANCE_M = 0.01
"""Absolute part of that slack (about the lidar's noise), metres."""


def checked_block_min(
    depth_m: NDArray[np.float32],
    occlusion_m: NDArray[np.float32],
    downscale: int,
    rim_px: int = OCCLUSION_RIM_PX,
    slack: float = OCCLUSION_SLACK,
    tolerance_m: float = OCCLUSION_TOLERANCE_M,
) -> NDArray[np.float32]:
    """`block_min_depth`, emptied where the occlusion geometry shows a nearer surface.

    A downscaled pixel stands for the nearest surface in its block (the
    minimum). Lidar points are sparse: a block that a foreground edge, a pole
    or a wire only partly covers may hold points of the background alone, and
    its minimum is then the background. The occlusion depth is dense: when its
    minimum over the block (and a rim of `rim_px` full-resolution pixels, where
    the occluders' outline is uncertain) is nearer than the block's depth by
    more than `slack` relative plus `tolerance_m`, the nearest surface left no
    point in the block and the pixel is emptied (`inf`). With `downscale` 1 this
    empties the pixels next to a nearer occluder's edge.
    """
    small = block_min_depth(depth_m, downscale)
    occlusion = np.where(np.isfinite(occlusion_m) & (occlusion_m > 0), occlusion_m, np.inf)
    nearest = block_min_depth(
        sliding_extreme(occlusion.astype(np.float32), rim_px, take_min=True), downscale
    )
    hidden = nearest * np.float32(1 + slack) + np.float32(tolerance_m) < small
    return np.where(hidden, np.float32(np.inf), small).astype(np.float32)


def resize_image(image: UInt8Image, camera_size: tuple[int, int], downscale: int) -> UInt8Image:
    """The image at its camera's size, cropped to a multiple of `downscale`, then shrunk."""
    width, height = camera_size
    if (image.shape[1], image.shape[0]) != (width, height):
        shrink = image.shape[1] > width
        method = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        image = np.asarray(cv2.resize(image, (width, height), interpolation=method), np.uint8)
    ws, hs = width // downscale, height // downscale
    image = image[: hs * downscale, : ws * downscale]
    if downscale > 1:
        image = np.asarray(cv2.resize(image, (ws, hs), interpolation=cv2.INTER_AREA), np.uint8)
    return np.ascontiguousarray(image)


def convert_frame(job: ConversionJob) -> FrameResult:
    """Write `<output_name>.jpg` (and `.npy`, `.png`) for one frame; see `ConversionJob`."""
    read = cv2.imread(str(job.image_path), cv2.IMREAD_COLOR)
    if read is None:
        raise RdcError(
            "cannot read this frame image",
            path=job.image_path,
            fix="check --images_root_folder: the frame must exist there at its metadata image_path",
        )
    image = np.asarray(read, dtype=np.uint8)
    camera_size = job.camera_size or (image.shape[1], image.shape[0])
    small = resize_image(image, camera_size, job.downscale)
    if not cv2.imwrite(
        str(job.output_dir / f"{job.output_name}.jpg"),
        small,
        [cv2.IMWRITE_JPEG_QUALITY, job.jpeg_quality],
    ):
        raise OSError(f"could not write {job.output_dir / job.output_name}.jpg")

    occlusion: NDArray[np.float32] | None = None
    if job.occlusion_path is not None and (job.visualization or job.occlusion_check):
        occlusion = read_depth_map(job.occlusion_path, *camera_size, fix=SIZE_FIX)

    depth_small: NDArray[np.float32] | None = None
    max_depth: float | None = None
    depth_written = False
    if job.depth_path is not None:
        depth = read_depth_map(job.depth_path, *camera_size, fix=SIZE_FIX)
        finite = np.isfinite(depth)
        max_depth = float(depth[finite].max()) if finite.any() else None
        if occlusion is not None and job.occlusion_check:
            depth_small = checked_block_min(depth, occlusion, job.downscale)
        else:
            depth_small = block_min_depth(depth, job.downscale)
        if job.save_depth:
            np.save(job.output_dir / f"{job.output_name}.npy", depth_small)
            depth_written = True

    visualization: UInt8Image | None = None
    if job.visualization:
        occlusion_small: NDArray[np.float32] | None = None
        max_occlusion: float | None = None
        if occlusion is not None:
            finite = np.isfinite(occlusion)
            max_occlusion = float(occlusion[finite].max()) if finite.any() else None
            occlusion_small = block_min_depth(occlusion, job.downscale)
        visualization = four_panels(
            small,
            depth_small,
            occlusion_small,
            interpolated=job.interpolated,
            max_depth_m=max_depth,
            max_occlusion_m=max_occlusion,
        )
        if job.png_dir is not None:
            if not cv2.imwrite(str(job.png_dir / f"{job.output_name}.png"), visualization):
                raise OSError(f"could not write {job.png_dir / job.output_name}.png")
            visualization = None
    return FrameResult(job.output_name, True, depth_written, visualization)


def _convert_frame_in_worker(job: ConversionJob) -> FrameResult | _Failure:
    try:
        return convert_frame(job)
    except RdcError as error:
        return _Failure(error.what, None if error.path is None else str(error.path), error.fix)


def _init_worker() -> None:
    cv2.setNumThreads(1)


def convert_frames(jobs: Iterable[ConversionJob], threads: int = 1) -> Iterator[FrameResult]:
    """`convert_frame` of every job, results in the jobs' order.

    With `threads` > 1 the frames are converted by a pool of worker processes, with at
    most 2 x `threads` frames in flight (bounded memory for visualizations waiting to be
    encoded). An `RdcError` in a worker is raised here, with its path and fix.
    """
    if threads <= 1:
        for job in jobs:
            yield convert_frame(job)
        return
    pending: deque[Future[FrameResult | _Failure]] = deque()
    todo = iter(jobs)
    with ProcessPoolExecutor(
        max_workers=threads, mp_context=get_context("spawn"), initializer=_init_worker
    ) as pool:
        try:
            for job in todo:
                pending.append(pool.submit(_convert_frame_in_worker, job))
                if len(pending) >= 2 * threads:
                    break
            while pending:
                outcome = pending.popleft().result()
                next_job = next(todo, None)
                if next_job is not None:
                    pending.append(pool.submit(_convert_frame_in_worker, next_job))
                if isinstance(outcome, _Failure):
                    raise RdcError(outcome.what, path=outcome.path, fix=outcome.fix)
                yield outcome
        finally:
            for future in pending:
                future.cancel()
