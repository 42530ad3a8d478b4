"""Points sorted into voxel blocks, so a frame only touches the points in its frustum.

The cloud is sorted once by block (a cube of `block_size_m`); each block keeps
the bounding box of its points. For a frame, the blocks are culled against
the camera frustum (near and far depth planes, and the four side planes of
the camera rays' normalized bounds) with an exact box-versus-plane test, and
only the points of the surviving blocks are gathered. The work per frame is
then proportional to the points in (or just around) the frustum, not to the
whole cloud.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)

DEFAULT_POINTS_PER_BLOCK = 4096


@dataclass(frozen=True)
class Frustum:
    """A camera's viewing volume in its own frame: `near <= z <= far`, `x/z`, `y/z` within bounds.

    Attributes:
        rotation: (3, 3) R of the pose `x_cam = R x_world + t` (cam_from_world).
        translation: (3,) t, metres.
        near_m, far_m: depth range, metres.
        bounds: (x_min, x_max, y_min, y_max) of normalized coordinates, or None (no side planes).
    """

    rotation: np.ndarray
    translation: np.ndarray
    near_m: float
    far_m: float
    bounds: tuple[float, float, float, float] | None

    def planes(self) -> np.ndarray:
        """(K, 4) half-spaces `n . x_cam + d <= 0` bounding the frustum, in the camera frame."""
        planes = [[0.0, 0.0, -1.0, self.near_m], [0.0, 0.0, 1.0, -self.far_m]]
        if self.bounds is not None:
            x_min, x_max, y_min, y_max = self.bounds
            planes += [
                [1.0, 0.0, -x_max, 0.0],
                [-1.0, 0.0, x_min, 0.0],
                [0.0, 1.0, -y_max, 0.0],
                [0.0, -1.0, y_min, 0.0],
            ]
        return np.array(planes, dtype=np.float64)

    def boxes_visible(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """(B,) bool: the world-frame axis-aligned box [lower, upper] may meet the frustum.

        Conservative: a box is dropped only when it lies wholly outside one plane.
        """
        centre = (lower + upper) / 2
        half = (upper - lower) / 2
        planes = self.planes()
        normals_world = planes[:, :3] @ self.rotation  # n_cam . (R x + t) = (R^T n_cam) . x + ...
        offsets = planes[:, :3] @ self.translation + planes[:, 3]
        signed = centre @ normals_world.T + offsets
        reach = half @ np.abs(normals_world).T
        return ~np.any(signed - reach > 0, axis=1)


class BlockIndex:
    """A point cloud (world frame, metres) sorted into blocks with bounding boxes.

    Args:
        xyz: (N, 3) positions; kept (only) as a float32 copy in block order.
        points_per_block: the aimed mean number of points per occupied block.
        block_size_m: the block side; chosen from `points_per_block` when None.
    """

    def __init__(
        self,
        xyz: np.ndarray,
        points_per_block: int = DEFAULT_POINTS_PER_BLOCK,
        block_size_m: float | None = None,
    ):
        xyz = np.asarray(xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"{xyz.shape=} but expected (N, 3).")
        n = len(xyz)
        if n == 0:
            self.xyz = np.empty((0, 3), np.float32)
            self.starts = np.zeros(0, np.int64)
            self.counts = np.zeros(0, np.int64)
            self.lower = self.upper = np.empty((0, 3))
            self.block_size_m = block_size_m or 1.0
            return
        origin = xyz.min(axis=0).astype(np.float64)
        span = float(np.ptp(xyz, axis=0).max()) or 1.0
        if block_size_m is None:
            block_size_m = _choose_block_size(xyz, origin, span, points_per_block)
        self.block_size_m = float(block_size_m)
        keys = _block_keys(xyz, origin, self.block_size_m)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        self.xyz = np.ascontiguousarray(xyz[order], dtype=np.float32)
        del order, keys
        boundaries = np.flatnonzero(np.diff(sorted_keys)) + 1
        self.starts = np.concatenate([[0], boundaries]).astype(np.int64)
        self.counts = np.diff(np.concatenate([self.starts, [n]])).astype(np.int64)
        self.lower = np.minimum.reduceat(self.xyz, self.starts, axis=0).astype(np.float64)
        self.upper = np.maximum.reduceat(self.xyz, self.starts, axis=0).astype(np.float64)
        logger.debug(
            "%d points in %d blocks of %.2f m (%.0f points per block)",
            n,
            len(self.starts),
            self.block_size_m,
            n / len(self.starts),
        )

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def num_blocks(self) -> int:
        return len(self.starts)

    def select(self, frustum: Frustum) -> np.ndarray:
        """(M,) int64 indices into `self.xyz` of the points of the blocks meeting `frustum`."""
        visible = np.flatnonzero(frustum.boxes_visible(self.lower, self.upper))
        if len(visible) == 0:
            return np.empty(0, dtype=np.int64)
        counts = self.counts[visible]
        out_starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return np.repeat(self.starts[visible] - out_starts, counts) + np.arange(counts.sum())

    def points_in(self, frustum: Frustum, *more: Frustum) -> np.ndarray:
        """(M, 3) float32 world positions of the points of the blocks meeting `frustum` (or
        any of `more`: each block once).

        Blocks are contiguous in `xyz`, so runs of consecutive visible blocks are
        copied as slices.
        """
        meets = frustum.boxes_visible(self.lower, self.upper)
        for other in more:
            meets |= other.boxes_visible(self.lower, self.upper)
        visible = np.flatnonzero(meets)
        if len(visible) == 0:
            return np.empty((0, 3), dtype=np.float32)
        breaks = np.flatnonzero(np.diff(visible) != 1) + 1
        first = visible[np.concatenate([[0], breaks])]
        last = visible[np.concatenate([breaks - 1, [len(visible) - 1]])]
        starts = self.starts[first]
        stops = self.starts[last] + self.counts[last]
        return np.concatenate([self.xyz[a:b] for a, b in zip(starts, stops, strict=True)])


def _block_keys(xyz: np.ndarray, origin: np.ndarray, size: float) -> np.ndarray:
    cells = np.floor((xyz - origin) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def _choose_block_size(xyz: np.ndarray, origin: np.ndarray, span: float, target: int) -> float:
    """A block side giving about `target` points per occupied block (two refinement passes)."""
    n = len(xyz)
    sample = xyz if n <= 200_000 else xyz[:: n // 200_000]
    scale = n / len(sample)
    size = span / max(1.0, (n / target) ** (1 / 2))  # clouds are mostly surfaces: ~ 2-D
    for _ in range(3):
        occupied = len(np.unique(_block_keys(sample, origin, size)))
        mean = scale * len(sample) / occupied
        size *= (target / mean) ** 0.5
    return float(max(size, 1e-3))
