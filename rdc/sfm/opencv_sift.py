"""SIFT features by OpenCV, written into a COLMAP database as COLMAP's own would be.

OpenCV's SIFT with COLMAP's settings (3 levels an octave, peak threshold 0.02 / 3
levels, edge threshold 10, sigma 1.6, the image doubled first) was 2.5 to 2.7 times as
fast as COLMAP's CPU extractor (VLFeat's SIFT) on a 640x360 frame doubled and on a
1024x768 picture (CPU time, the same images in one process), for 85 to 95 percent as many
features (the others COLMAP's alone finds; docs/sfm_profile.md, "Fresh memory on this
machine, and OpenCV's SIFT for the frames"). Its features are made COLMAP's:

- positions in COLMAP's convention (a pixel's centre at +0.5). With OpenCV's precise
  doubling (`enable_precise_upscale`) 96 percent of its keypoints on the small scene's
  frames lie within 0.1 pixel of one of COLMAP's; with its default bilinear doubling
  65 percent, 0.25 pixel off on average;
- scale (sigma) half OpenCV's keypoint size, orientation in radians;
- descriptors RootSIFT (`Normalization.L1_ROOT`: L1-normalised, square root) times 512 as
  bytes. OpenCV's descriptor layout is COLMAP's: the descriptors of keypoints found by
  both at the same place have a median cosine of 0.99 (0.78 with the bins reversed), so
  both kinds of features match each other and COLMAP's vocabulary trees.

COLMAP's first octave 0 (`--video_sift_doubling_below`) is OpenCV's doubled octave of the
image halved (area-averaged): the same scale space, from the image's own pixels. An image
larger than `max_image_size` is resized first and its keypoints scaled back, as COLMAP
does; keypoints on black pixels of its mask are dropped, as COLMAP does.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pycolmap

logger = logging.getLogger(__name__)

CONTRAST_THRESHOLD = 0.02
"""OpenCV's threshold on the DoG over its 3 levels an octave: 0.0067, COLMAP's peak
threshold (OpenCV's default, 0.04, finds a third fewer features)."""
DOUBLED_OFFSET = 0.5
"""OpenCV's keypoints (a pixel's centre at 0) to COLMAP's positions (at 0.5), with its
precise doubling."""


@dataclass(frozen=True, kw_only=True)
class SiftSettings:
    max_num_features: int = 8192
    first_octave: int = -1
    """-1: the image doubled (COLMAP's default); 0: at its own size."""
    max_image_size: int = 3200


@dataclass(frozen=True)
class Features:
    keypoints: np.ndarray
    """(N, 6) float32 COLMAP keypoints: x, y and the affine shape a11, a12, a21, a22."""
    descriptors: np.ndarray
    """(N, 128) uint8 RootSIFT descriptors."""

    def __len__(self) -> int:
        return len(self.keypoints)


def root_sift_bytes(descriptors: np.ndarray) -> np.ndarray:
    """OpenCV's SIFT descriptors (float, 512 x the L2-normalised, clipped histogram) as
    COLMAP's L1_ROOT bytes."""
    histogram = np.asarray(descriptors, dtype=np.float32)
    total = histogram.sum(axis=1, keepdims=True)
    root = np.sqrt(histogram / np.maximum(total, np.float32(1e-12)))
    return np.minimum(np.rint(512 * root), 255).astype(np.uint8)


def _detector(max_num_features: int) -> cv2.SIFT:
    return cv2.SIFT.create(
        nfeatures=max_num_features,
        nOctaveLayers=3,
        contrastThreshold=CONTRAST_THRESHOLD,
        edgeThreshold=10,
        sigma=1.6,
        enable_precise_upscale=True,
    )


def sift_features(
    gray: np.ndarray, settings: SiftSettings, mask: np.ndarray | None = None
) -> Features:
    """The features of an 8-bit grayscale image (H, W) (module docstring); `mask` (H, W):
    no keypoint where it is 0."""
    height, width = gray.shape
    scale = 1.0
    if max(height, width) > settings.max_image_size:
        scale = max(height, width) / settings.max_image_size
        size = (round(width / scale), round(height / scale))
        gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
    halved = settings.first_octave >= 0
    if halved:
        gray = cv2.resize(gray, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    points, descriptors = _detector(settings.max_num_features).detectAndCompute(gray, None)
    if not points:
        return Features(np.zeros((0, 6), np.float32), np.zeros((0, 128), np.uint8))
    xy = np.array([p.pt for p in points], dtype=np.float64)
    sigma = np.array([p.size for p in points], dtype=np.float64) / 2
    angle = np.radians([p.angle for p in points])
    if halved:  # a pixel u of the halved image covers 2u and 2u + 1
        xy, sigma = 2 * (xy + DOUBLED_OFFSET), 2 * sigma
    else:
        xy = xy + DOUBLED_OFFSET
    xy *= scale
    sigma *= scale
    keep = np.ones(len(xy), dtype=bool)
    if mask is not None:
        column = np.clip(np.floor(xy[:, 0]).astype(np.int64), 0, mask.shape[1] - 1)
        row = np.clip(np.floor(xy[:, 1]).astype(np.int64), 0, mask.shape[0] - 1)
        keep = mask[row, column] > 0
    cos, sin = np.cos(angle) * sigma, np.sin(angle) * sigma
    keypoints = np.column_stack([xy, cos, -sin, sin, cos]).astype(np.float32)
    return Features(keypoints[keep], root_sift_bytes(descriptors)[keep])


def _read(image_root: Path, mask_root: Path | None, name: str) -> tuple[np.ndarray | None, ...]:
    flags = cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION  # as COLMAP: no EXIF turn
    gray = cv2.imread(str(image_root / name), flags)
    mask = None
    if mask_root is not None and (mask_root / f"{name}.png").is_file():
        mask = cv2.imread(str(mask_root / f"{name}.png"), flags)
    return gray, mask


def image_features(
    image_root: Path, mask_root: Path | None, name: str, settings: SiftSettings
) -> Features | None:
    """The features of the image `name` (relative to `image_root`) with its mask; None where
    the image cannot be read."""
    gray, mask = _read(image_root, mask_root, name)
    if gray is None:
        return None
    if mask is not None and mask.shape != gray.shape:
        mask = cv2.resize(mask, gray.shape[::-1], interpolation=cv2.INTER_NEAREST)
    return sift_features(gray, settings, mask)


# ------------------------------------------------------------------ features made ahead

_AheadKey = tuple[str, str, SiftSettings]
_ahead: dict[_AheadKey, Future[Path | None]] = {}
_ahead_lock = threading.Lock()
_ahead_count = itertools.count()


def _ahead_key(
    image_root: Path, mask_root: Path | None, name: str, settings: SiftSettings
) -> _AheadKey:
    return (str(Path(image_root) / name), str(mask_root), settings)


def features_to_file(
    image_root: Path, mask_root: Path | None, name: str, settings: SiftSettings, path: Path
) -> Path | None:
    """`image_features` written to `path` (`.npz`), for another process to read: a small
    result to send back, where the arrays would wait on the main process's busy lock."""
    features = image_features(image_root, mask_root, name, settings)
    if features is None:
        return None
    np.savez(path, keypoints=features.keypoints, descriptors=features.descriptors)
    return path


def compute_ahead(
    pool: Executor,
    image_root: Path,
    names: Sequence[str],
    settings: SiftSettings,
    folder: Path,
    *,
    mask_root: Path | None = None,
) -> int:
    """Queue the features of `names` on `pool` (another process: `rdc.sfm.look_ahead`), in
    order, into files in `folder`, for a later `extract_into_database` of the same images,
    masks and settings to take instead of computing them. The number queued (names queued
    already are not)."""
    queued = 0
    for name in names:
        key = _ahead_key(image_root, mask_root, name, settings)
        with _ahead_lock:
            if key in _ahead:
                continue
            path = Path(folder) / f"{next(_ahead_count)}.npz"
            _ahead[key] = pool.submit(features_to_file, image_root, mask_root, name, settings, path)
        queued += 1
    return queued


def forget_ahead() -> int:
    """Drop the features queued ahead and not taken (those not started are cancelled);
    the number dropped. Their files go with the folder given to `compute_ahead`."""
    with _ahead_lock:
        futures = list(_ahead.values())
        _ahead.clear()
    for future in futures:
        future.cancel()
    return len(futures)


_NOT_AHEAD = object()


def _take_ahead(
    image_root: Path, mask_root: Path | None, name: str, settings: SiftSettings
) -> object:
    """The features made ahead for this image (waiting for them if they are being made;
    None where it could not be read), or `_NOT_AHEAD`: none queued, not started yet (then
    cancelled), or failed."""
    with _ahead_lock:
        future = _ahead.pop(_ahead_key(image_root, mask_root, name, settings), None)
    if future is None or future.cancel():
        return _NOT_AHEAD
    try:
        path = future.result()
        if path is None:
            return None
        with np.load(path) as arrays:
            features = Features(arrays["keypoints"], arrays["descriptors"])
        path.unlink()
    except Exception as error:  # the worker's failure: made here again, as without it
        logger.debug("features of %s made ahead failed (%s): made again", name, error)
        return _NOT_AHEAD
    return features


_threads_lock = threading.Lock()
_threads_users = 0
_threads_before = 0


@contextlib.contextmanager
def _one_opencv_thread() -> Iterator[None]:
    """OpenCV on one thread inside (the images are the parallelism), its setting back after
    the last user leaves (extractions in several threads at once share it)."""
    global _threads_users, _threads_before
    with _threads_lock:
        if _threads_users == 0:
            _threads_before = cv2.getNumThreads()
            cv2.setNumThreads(1)
        _threads_users += 1
    try:
        yield
    finally:
        with _threads_lock:
            _threads_users -= 1
            if _threads_users == 0:
                cv2.setNumThreads(_threads_before)


def extract_into_database(
    database: Path,
    image_root: Path,
    names: Sequence[str],
    settings: SiftSettings,
    *,
    mask_root: Path | None = None,
    num_threads: int = -1,
) -> None:
    """Features of the images `names` (relative to `image_root`, with rows in `database`)
    that have none yet, written into it; an image per thread (`num_threads`, -1: one per
    CPU), OpenCV itself on one. An image it cannot read gets none (the caller warns)."""
    threads = num_threads if num_threads > 0 else max(1, len(os.sched_getaffinity(0)))
    with pycolmap.Database.open(database) as db:
        ids = {}
        for name in names:
            image = db.read_image_with_name(name)
            if image is not None and not (
                db.exists_keypoints(image.image_id) and db.num_keypoints_for_image(image.image_id)
            ):
                ids[name] = image.image_id
    todo = [name for name in names if name in ids]

    def work(name: str) -> tuple[Features | None, bool]:
        """The image's features, and whether they were made ahead."""
        features = _take_ahead(image_root, mask_root, name, settings)
        if features is not _NOT_AHEAD:
            return features, True  # type: ignore[return-value]
        return image_features(image_root, mask_root, name, settings), False

    ahead = 0
    with _one_opencv_thread(), ThreadPoolExecutor(threads) as pool:
        with pycolmap.Database.open(database) as db:
            for name, (features, made_ahead) in zip(todo, pool.map(work, todo), strict=True):
                ahead += made_ahead
                if features is None:
                    continue
                db.write_keypoints(ids[name], features.keypoints)
                db.write_descriptors(
                    ids[name],
                    pycolmap.FeatureDescriptors(
                        pycolmap.FeatureExtractorType.SIFT, features.descriptors
                    ),
                )
    logger.debug(
        "OpenCV SIFT: %d images (%d made ahead), first octave %d, %d threads",
        len(todo),
        ahead,
        settings.first_octave,
        threads,
    )
