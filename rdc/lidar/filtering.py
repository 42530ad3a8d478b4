"""Statistical outlier removal, voxel subsampling and a fixed random sample of rows.

Statistical outlier removal (SOR) follows PCL's `StatisticalOutlierRemoval`
(the original's `CloudSOR --knn K --std S`): for every point, the mean distance to
its `k` nearest neighbours (itself excluded); over the whole cloud, the mean and
the sample standard deviation of those mean distances; a point is kept when its
mean distance is at most `mean + std_ratio * std`. It removes isolated points
and small floating clusters (birds, multipath returns), not points that are
merely noisy on a surface.

Voxel subsampling keeps at most one point per cube of side `voxel_size_m`
(cubes aligned on the cloud's minimum corner), either the real point nearest to
the centroid of its voxel's points (`VoxelMode.NEAREST`, the default: measured
points and their colours stay untouched) or that centroid itself
(`VoxelMode.CENTROID`: averages noise away, used for the ICP pyramids).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from rdc.formats.cloud import PointCloud
from rdc.lidar.neighbours import build_sorted_tree, iter_self_knn

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SorResult:
    """The outcome of statistical outlier removal.

    Attributes:
        inliers: (N,) bool, True for the points kept.
        mean_distances_m: (N,) float32 mean distance of each point to its k neighbours.
        threshold_m: the largest mean distance kept.
    """

    inliers: np.ndarray
    mean_distances_m: np.ndarray
    threshold_m: float

    @property
    def removed(self) -> int:
        """How many points were removed."""
        return int(len(self.inliers) - np.count_nonzero(self.inliers))


def mean_neighbour_distances(points: np.ndarray, k: int) -> np.ndarray:
    """(N,) float32 mean distance (metres) of each point to its `k` nearest other points."""
    points = np.asarray(points)
    if len(points) < 2:
        return np.zeros(len(points), dtype=np.float32)
    k = int(min(k, len(points) - 1))
    if k < 1:
        raise ValueError(f"{k=} but expected at least 1 neighbour.")
    tree, order = build_sorted_tree(points)
    in_tree_order = np.empty(len(points), dtype=np.float32)
    # column 0 is the point itself (distance 0), as in PCL's search for k + 1
    for ids, distances, _ in iter_self_knn(tree, k + 1):
        in_tree_order[ids] = distances[:, 1:].mean(axis=1)
    means = np.empty_like(in_tree_order)
    means[order] = in_tree_order
    return means


def statistical_outliers(points: np.ndarray, k: int = 10, std_ratio: float = 6.0) -> SorResult:
    """PCL's statistical outlier test (see the module docstring) over (N, 3) points in metres."""
    means = mean_neighbour_distances(points, k)
    if len(means) < 2:
        return SorResult(
            inliers=np.ones(len(means), dtype=bool), mean_distances_m=means, threshold_m=np.inf
        )
    mean = float(np.mean(means, dtype=np.float64))
    std = float(np.std(means, dtype=np.float64, ddof=1))
    threshold = mean + std_ratio * std
    inliers = means <= threshold
    logger.info(
        "SOR k=%d std=%g: mean distance %.4g m, std %.4g m, threshold %.4g m: "
        "%d of %d points removed",
        k,
        std_ratio,
        mean,
        std,
        threshold,
        len(inliers) - np.count_nonzero(inliers),
        len(inliers),
    )
    return SorResult(inliers=inliers, mean_distances_m=means, threshold_m=threshold)


def remove_statistical_outliers(
    cloud: PointCloud, k: int = 10, std_ratio: float = 6.0
) -> tuple[PointCloud, SorResult]:
    """The cloud without its statistical outliers, and the test's result."""
    result = statistical_outliers(cloud.xyz, k, std_ratio)
    return cloud.select(result.inliers), result


class VoxelMode(StrEnum):
    """Which point represents a voxel."""

    NEAREST = "nearest"  # the real point nearest to the centroid of the voxel's points
    CENTROID = "centroid"  # the centroid itself


@dataclass(frozen=True)
class VoxelGroups:
    """Points grouped by voxel.

    Attributes:
        order: (N,) indices sorting the points by voxel.
        starts: (M,) where each voxel's run begins in `order`.
        counts: (M,) points per voxel.
    """

    order: np.ndarray
    starts: np.ndarray
    counts: np.ndarray

    def __len__(self) -> int:
        return len(self.starts)

    def inverse(self) -> np.ndarray:
        """(N,) the voxel of each point (in the points' own order)."""
        out = np.empty(len(self.order), dtype=np.int64)
        out[self.order] = np.repeat(np.arange(len(self.starts)), self.counts)
        return out


def voxel_groups(points: np.ndarray, voxel_size_m: float, *, z_major: bool = False) -> VoxelGroups:
    """Group (N, 3) points by the cube of side `voxel_size_m` they fall in (one sort), the
    voxels ordered by x, then y, then z cell; with `z_major`, by z, then y, then x (as PCL's
    voxel grid numbers them, and step 9's `fused.ply` lists them)."""
    if not voxel_size_m > 0:
        raise ValueError(f"{voxel_size_m=} but expected a positive size.")
    points = np.asarray(points)
    if len(points) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return VoxelGroups(order=empty, starts=empty, counts=empty)
    lower = points.min(axis=0).astype(np.float64)
    cells = np.floor((points - lower) / voxel_size_m).astype(np.int64)
    dims = cells.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) < 2.0**62:
        if z_major:
            keys = (cells[:, 2] * dims[1] + cells[:, 1]) * dims[0] + cells[:, 0]
        else:
            keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        new_group = np.empty(len(points), dtype=bool)
        new_group[0] = True
        np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=new_group[1:])
    else:  # too many cells for one int64 key: sort on the three columns
        columns = (cells[:, 0], cells[:, 1], cells[:, 2])
        order = np.lexsort(columns if z_major else columns[::-1])
        sorted_cells = cells[order]
        new_group = np.empty(len(points), dtype=bool)
        new_group[0] = True
        np.any(sorted_cells[1:] != sorted_cells[:-1], axis=1, out=new_group[1:])
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, len(points)))
    return VoxelGroups(order=order, starts=starts, counts=counts)


def voxel_centroids(
    points: np.ndarray, voxel_size_m: float, *, z_major: bool = False
) -> tuple[np.ndarray, VoxelGroups]:
    """(M, 3) float64 centroid of the points of each occupied voxel, and the grouping (in
    `voxel_groups`' order)."""
    groups = voxel_groups(points, voxel_size_m, z_major=z_major)
    if len(groups) == 0:
        return np.zeros((0, 3)), groups
    sorted_points = np.asarray(points, dtype=np.float64)[groups.order]
    sums = np.add.reduceat(sorted_points, groups.starts, axis=0)
    return sums / groups.counts[:, None], groups


def _nearest_per_group(
    points: np.ndarray, centroids: np.ndarray, groups: VoxelGroups
) -> np.ndarray:
    """(M,) index of the point nearest to each voxel's centroid, in voxel order."""
    sorted_points = np.asarray(points, dtype=np.float64)[groups.order]
    offsets = sorted_points - np.repeat(centroids, groups.counts, axis=0)
    d2 = np.einsum("ij,ij->i", offsets, offsets)
    best = np.minimum.reduceat(d2, groups.starts)
    candidates = np.flatnonzero(d2 == np.repeat(best, groups.counts))
    group_of = np.repeat(np.arange(len(groups)), groups.counts)[candidates]
    first = candidates[np.flatnonzero(np.diff(group_of, prepend=-1))]
    return groups.order[first]


def voxel_subsample_indices(points: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """Ascending indices of one real point per voxel: the one nearest its voxel's centroid."""
    centroids, groups = voxel_centroids(points, voxel_size_m)
    if len(groups) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.sort(_nearest_per_group(points, centroids, groups))


def voxel_means(
    points: np.ndarray, voxel_size_m: float, normals: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None, VoxelGroups]:
    """One point per occupied voxel of side `voxel_size_m`, the mean of its points (float64),
    as PCL's voxel grid filter; with (N, 3) `normals`, their per-voxel mean re-normalised
    (float32: oriented normals average well); and the grouping. The voxels are ordered by
    z, then y, then x cell, as PCL's voxel grid numbers them."""
    centroids, groups = voxel_centroids(points, voxel_size_m, z_major=True)
    if normals is None:
        return centroids, None, groups
    if len(groups) == 0:
        return centroids, np.zeros((0, 3), np.float32), groups
    summed = np.add.reduceat(np.asarray(normals, np.float64)[groups.order], groups.starts, axis=0)
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    return centroids, (summed / np.where(length > 0, length, 1.0)).astype(np.float32), groups


def voxel_subsample(
    cloud: PointCloud, voxel_size_m: float, mode: VoxelMode = VoxelMode.NEAREST
) -> PointCloud:
    """At most one point per voxel of side `voxel_size_m` (see the module docstring).

    `CENTROID` mode keeps only positions (and normals, averaged and renormalised);
    colours and intensity are those of the nearest real point.
    """
    if mode == VoxelMode.NEAREST:
        kept = cloud.select(voxel_subsample_indices(cloud.xyz, voxel_size_m))
    else:
        centroids, normals, groups = voxel_means(cloud.xyz, voxel_size_m, cloud.normals)
        representative = cloud.select(_nearest_per_group(cloud.xyz, centroids, groups))
        kept = PointCloud(
            xyz=centroids.astype(cloud.xyz.dtype),
            colors=representative.colors,
            intensity=representative.intensity,
            normals=normals,
        )
    logger.info(
        "voxel subsampling at %g m (%s): %d -> %d points", voxel_size_m, mode, len(cloud), len(kept)
    )
    return kept


def sample_rows(count: int, most: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most `most` of `count` rows, the same for the same arguments: all
    of them when there are no more, else a uniform random choice (a dense cloud thinned for
    work whose cost grows with its points and whose result does not need them all)."""
    if count <= most:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, size=most, replace=False))
