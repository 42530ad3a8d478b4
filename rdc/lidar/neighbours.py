"""k-nearest-neighbour queries over big clouds, in chunks, on every core.

Built on scipy's `cKDTree`. Three things make it fast on millions of points:

- the tree is built with sliding-midpoint splits and compact nodes (faster to
  build than a balanced tree, faster to query), over the points sorted along a
  Morton (Z-order) curve of x, y (`build_sorted_tree`): building on spatially
  coherent memory is twice as fast;
- the cloud's own points are queried in the tree's leaf order (`tree.indices`),
  so consecutive queries touch the same part of the tree and the same memory:
  three to four times faster than querying in file order;
- an exact k-nearest query is run with a distance bound (the 99th percentile
  of the k-th neighbour distance, measured on a random sample), which lets the
  tree prune early; the few points whose k-th neighbour lies beyond the bound
  are queried again without it, so the result is still exact.

Results come in chunks sized to a memory budget, so a 10-million-point query
never holds all its (N, k) arrays at once.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_MEMORY_BUDGET_BYTES = 256 * 2**20
LEAF_SIZE = 16
BOUND_SAMPLE = 20_000
BOUND_PERCENTILE = 99.0


def build_tree(points: np.ndarray) -> cKDTree:
    """A cKDTree over (N, 3) points (copied to float64 by scipy), tuned for big clouds."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{points.shape=} but expected (N, 3).")
    return cKDTree(points, leafsize=LEAF_SIZE, balanced_tree=False, compact_nodes=True)


def spatial_order(points: np.ndarray, bits: int = 16) -> np.ndarray:
    """(N,) indices sorting (N, 3) points along a Morton curve of their x, y.

    x and y are quantised to `bits` bits over the bounding box, their bits
    interleaved into one key, and the keys sorted: neighbours in space become
    neighbours in memory.
    """
    points = np.asarray(points)
    lower = points[:, :2].min(axis=0).astype(np.float64)
    extent = float((points[:, :2].max(axis=0) - lower).max())
    scale = (2**bits - 1) / extent if extent > 0 else 0.0
    key = np.zeros(len(points), dtype=np.uint64)
    for axis in range(2):
        v = ((points[:, axis] - lower[axis]) * scale).astype(np.uint64)
        for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        key |= v << np.uint64(axis)
    return np.argsort(key)


def build_sorted_tree(points: np.ndarray) -> tuple[cKDTree, np.ndarray]:
    """A tree over the points in Morton order, and `order` (tree position -> point index).

    Query results are in tree positions; `out[order] = result` puts them back.
    """
    order = spatial_order(points)
    return build_tree(np.asarray(points)[order]), order


def chunk_length(
    k: int, bytes_per_neighbour: int = 64, budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES
) -> int:
    """How many query points fit the budget when each holds `k` neighbours of that size."""
    return max(1024, budget_bytes // max(1, k * bytes_per_neighbour))


def knn_bound(tree: cKDTree, k: int, seed: int = 0) -> float:
    """A distance that most points' k-th nearest neighbour lies within (sampled estimate)."""
    if tree.n <= BOUND_SAMPLE:
        return np.inf
    rng = np.random.default_rng(seed)
    sample = tree.data[rng.choice(tree.n, size=BOUND_SAMPLE, replace=False)]
    distances, _ = tree.query(sample, k=k, workers=-1)
    kth = distances[:, -1] if distances.ndim == 2 else distances
    bound = float(np.percentile(kth, BOUND_PERCENTILE))
    return bound * 1.05 if bound > 0 else np.inf


def iter_self_knn(
    tree: cKDTree,
    k: int,
    *,
    distance_upper_bound: float = np.inf,
    budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
    bytes_per_neighbour: int = 64,
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Yield `(ids, distances, neighbours)` for every point of the tree, in chunks.

    `ids` (C,) are indices into the tree's points, in leaf order; `distances`
    (C, k) float64 metres, ascending, the first being the point itself (or a
    duplicate of it, distance 0); `neighbours` (C, k) int64 indices. Beyond
    `distance_upper_bound` a neighbour is missing: distance `inf`, index `tree.n`.
    Without a bound, every point gets its exact k nearest.
    """
    k = min(k, tree.n)
    step = chunk_length(k, bytes_per_neighbour, budget_bytes)
    order = tree.indices
    data = tree.data
    exact = not np.isfinite(distance_upper_bound)
    bound = knn_bound(tree, k) if exact else distance_upper_bound
    for start in range(0, tree.n, step):
        ids = order[start : start + step]
        distances, neighbours = tree.query(data[ids], k=k, workers=-1, distance_upper_bound=bound)
        if k == 1:
            distances, neighbours = distances[:, None], neighbours[:, None]
        if exact and np.isfinite(bound):
            short = np.flatnonzero(~np.isfinite(distances[:, -1]))
            if len(short):
                d, n = tree.query(data[ids[short]], k=k, workers=-1)
                if k == 1:
                    d, n = d[:, None], n[:, None]
                distances[short], neighbours[short] = d, n
        yield ids, distances, neighbours
