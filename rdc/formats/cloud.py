"""The in-memory point cloud the stages hand each other (read and written by `cloud_io`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt


@dataclass
class PointCloud:
    """Points and their optional per-point attributes.

    The frame of `xyz` is stated by whoever made the cloud: system coordinates
    (float64, straight from a LAS file) or the world frame (system minus the
    centroid, float32, as in every PLY the pipeline writes). Units are metres.

    Attributes:
        xyz: (N, 3) float32 or float64 positions, metres.
        colors: (N, 3) uint8 or uint16 red, green, blue, or None.
        intensity: (N,) intensity (uint16 for lidar returns, any numeric type), or None.
        normals: (N, 3) float32 unit normals in the frame of `xyz`, or None.
    """

    xyz: np.ndarray
    colors: np.ndarray | None = None
    intensity: np.ndarray | None = None
    normals: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.xyz = np.asarray(self.xyz)
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise ValueError(f"{self.xyz.shape=} but expected (N, 3).")
        if not np.issubdtype(self.xyz.dtype, np.floating):
            raise ValueError(f"{self.xyz.dtype=} but expected float32 or float64.")
        n = len(self.xyz)
        if self.colors is not None:
            self.colors = np.asarray(self.colors)
            if self.colors.shape != (n, 3):
                raise ValueError(f"{self.colors.shape=} but expected ({n}, 3).")
            if self.colors.dtype not in (np.uint8, np.uint16):
                raise ValueError(f"{self.colors.dtype=} but expected uint8 or uint16.")
        if self.intensity is not None:
            self.intensity = np.asarray(self.intensity)
            if self.intensity.shape != (n,):
                raise ValueError(f"{self.intensity.shape=} but expected ({n},).")
        if self.normals is not None:
            self.normals = np.asarray(self.normals)
            if self.normals.shape != (n, 3):
                raise ValueError(f"{self.normals.shape=} but expected ({n}, 3).")
        for name, values in self.extra.items():
            if len(values) != n:
                raise ValueError(
                    f"extra attribute {name!r} has {len(values)} values, expected {n}."
                )

    def __len__(self) -> int:
        return len(self.xyz)

    def select(self, index: npt.ArrayLike) -> PointCloud:
        """A new cloud with the points picked by a boolean mask or an index array."""
        index = np.asarray(index)

        def pick(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else values[index]

        return PointCloud(
            xyz=self.xyz[index],
            colors=pick(self.colors),
            intensity=pick(self.intensity),
            normals=pick(self.normals),
            extra={name: values[index] for name, values in self.extra.items()},
        )

    def with_xyz(self, xyz: np.ndarray, normals: np.ndarray | None = None) -> PointCloud:
        """The same attributes with new positions (and new normals when given)."""
        return replace(self, xyz=xyz, normals=self.normals if normals is None else normals)

    @staticmethod
    def concatenate(clouds: list[PointCloud]) -> PointCloud:
        """Stack clouds; an attribute is kept only when every cloud has it."""
        if not clouds:
            raise ValueError("no cloud to concatenate")

        def stack(values: list[np.ndarray | None]) -> np.ndarray | None:
            if any(v is None for v in values):
                return None
            arrays = [v for v in values if v is not None]
            return np.concatenate(arrays)

        colors = [c.colors for c in clouds]
        if len({None if c is None else c.dtype for c in colors}) != 1:
            colors = [None]
        return PointCloud(
            xyz=np.concatenate([c.xyz for c in clouds]),
            colors=stack(colors),
            intensity=stack([c.intensity for c in clouds]),
            normals=stack([c.normals for c in clouds]),
        )
