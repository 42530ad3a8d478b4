"""Which frames go where: the optimal subset for the thorough scan, low-fps frames, chunks.

Optimal sampling (the original's): frames are points of the 6-D space
`[x, y, z, w * qx, w * qy, w * qz]` (metres; `w` is `--orientation_weight`, the
quaternion body -> NED with `qw >= 0`), weighted by their video's quality
`(width * height / fps) ** resolution_weight`. K-means puts `n` centres where
the weighted frames are dense, and the frame nearest each centre is kept: a
drone hovering for a minute gives one frame, not sixty. Full K-means is used
for small problems, mini-batch K-means for large ones (65k frames into 1000 clusters:
docs/ingestion_benchmark.md, "Results").
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree
from sklearn.cluster import KMeans, MiniBatchKMeans
from threadpoolctl import threadpool_limits

logger = logging.getLogger(__name__)

#: Above `n_points * n_clusters` of this, mini-batch K-means replaces full K-means.
FULL_KMEANS_LIMIT = 20_000_000
MINIBATCH_SIZE = 4096
#: OpenMP threads of the K-means. One: on a busy machine more threads spin against each
#: other (65k frames into 1000 clusters took over four times as long with two threads as
#: with one, at a load of 9 on two cores: docs/ingestion_benchmark.md, "Results"), and on a
#: quiet one they gain little.
KMEANS_THREADS = 1


def canonical_quaternions(q_wxyz: npt.ArrayLike) -> np.ndarray:
    """`(N, 4)` quaternions with `qw >= 0` (q and -q are the same rotation)."""
    q = np.array(q_wxyz, dtype=np.float64, ndmin=2)
    flip = q[:, 0] < 0
    q[flip] = -q[flip]
    return q


def sampling_features(
    xyz_m: npt.ArrayLike, q_wxyz: npt.ArrayLike, orientation_weight: float
) -> np.ndarray:
    """`(N, 6)` points `[x, y, z, w qx, w qy, w qz]`; an unknown orientation counts as 0."""
    xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    q = canonical_quaternions(np.asarray(q_wxyz, dtype=np.float64).reshape(-1, 4))
    vector = np.nan_to_num(q[:, 1:], nan=0.0)
    return np.concatenate([xyz, orientation_weight * vector], axis=1)


def optimal_sample(
    features: npt.ArrayLike,
    n_samples: int,
    weights: npt.ArrayLike | None = None,
    *,
    seed: int = 0,
) -> np.ndarray:
    """Indices (sorted, unique) of at most `n_samples` rows of `features` nearest the
    centres of a weighted K-means. All rows when there are no more than `n_samples`."""
    points = np.asarray(features, dtype=np.float64)
    n = len(points)
    if n_samples <= 0 or n == 0:
        return np.zeros(0, dtype=np.int64)
    if n <= n_samples:
        return np.arange(n, dtype=np.int64)
    if not np.isfinite(points).all():
        raise ValueError(f"{np.count_nonzero(~np.isfinite(points))} non-finite feature values")
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    if w is not None:
        if w.shape != (n,) or not (np.isfinite(w).all() and (w > 0).all()):
            raise ValueError(f"{w.shape=} but expected ({n},) positive finite weights")
        w = w / w.mean()
    started = time.perf_counter()
    model: KMeans | MiniBatchKMeans
    if n * n_samples <= FULL_KMEANS_LIMIT:
        model = KMeans(n_clusters=n_samples, n_init=1, random_state=seed)
    else:
        model = MiniBatchKMeans(
            n_clusters=n_samples, batch_size=MINIBATCH_SIZE, n_init=1, random_state=seed
        )
    with threadpool_limits(KMEANS_THREADS):
        model.fit(points, sample_weight=w)
    _, nearest = cKDTree(points).query(model.cluster_centers_)
    chosen = np.unique(np.asarray(nearest, dtype=np.int64))
    logger.info(
        "optimal sampling: %d of %d frames in %.2f s (%s)",
        len(chosen),
        n,
        time.perf_counter() - started,
        type(model).__name__,
    )
    return chosen


def separate_groups(xyz_m: npt.ArrayLike, groups: npt.ArrayLike) -> np.ndarray:
    """Move each group of points (label >= 1) far from the others and from group 0.

    Videos with only relative positions are sampled "each on its own": placed
    side by side along x, three diameters apart, no K-means cluster can mix two
    of them, and the clusters still share out by each video's extent. Group 0
    (absolute positions) is left where it is.
    """
    xyz = np.array(xyz_m, dtype=np.float64).reshape(-1, 3)
    labels = np.asarray(groups)
    finite = np.isfinite(xyz).all(axis=1)
    relative = [g for g in np.unique(labels[finite]) if g > 0]
    if not relative:
        return xyz
    for label in relative:
        member = finite & (labels == label)
        xyz[member] -= xyz[member].min(axis=0)
    diameter = float(np.ptp(xyz[finite], axis=0).max()) + 1.0
    absolute = finite & (labels == 0)
    offset = (float(xyz[absolute, 0].max()) if absolute.any() else 0.0) + 3.0 * diameter
    for label in relative:
        xyz[finite & (labels == label), 0] += offset
        offset += 3.0 * diameter
    return xyz


def lowfps_mask(time_us: npt.ArrayLike, fps: float) -> np.ndarray:
    """True for the first frame of every `1 / fps` second interval since the first frame."""
    t = np.asarray(time_us, dtype=np.float64)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    if fps <= 0:
        raise ValueError(f"{fps=} but expected a positive frame rate")
    bins = np.floor((t - t[0]) * 1e-6 * fps + 1e-9).astype(np.int64)
    first = np.ones(len(bins), dtype=bool)
    first[1:] = bins[1:] != bins[:-1]
    return first


def chunk_ranges(n_frames: int, max_sequence_length: int, overlap: int) -> list[tuple[int, int]]:
    """`[start, stop)` frame-index ranges of the localization chunks.

    `ceil(n / max_sequence_length)` chunks of near-equal size, each extended by the
    first `overlap` frames of the next one (for the merge).
    """
    if max_sequence_length <= 0:
        raise ValueError(f"{max_sequence_length=} must be positive")
    if n_frames <= 0:
        return []
    n_chunks = -(-n_frames // max_sequence_length)
    bounds = np.linspace(0, n_frames, n_chunks + 1).round().astype(int)
    return [
        (int(start), int(min(stop + max(overlap, 0), n_frames)) if i < n_chunks - 1 else int(stop))
        for i, (start, stop) in enumerate(itertools.pairwise(bounds))
    ]


def chunk_of_frames(ranges: Sequence[tuple[int, int]], n_frames: int) -> np.ndarray:
    """The chunk each frame belongs to: the one whose own part (before the overlap) holds it."""
    starts = np.array([start for start, _ in ranges], dtype=np.int64)
    if starts.size == 0:
        return np.full(n_frames, -1, dtype=np.int64)
    return np.searchsorted(starts, np.arange(n_frames), side="right") - 1
