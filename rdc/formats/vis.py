"""COLMAP's binary `.vis` files and their in-memory visibility (`Visibility`).

A `.vis` file sits beside a PLY cloud (`fused.ply.vis`) and lists, for each of
its points in order, the images that see it. Little-endian, as COLMAP's
`mvs::WritePointsVisibility` writes it:

    uint64  number of points N
    N times: uint32 count, then count x uint32 image indices

The image indices are those of the model the cloud was fused from (for a
COLMAP dense workspace: the position of the image among the registered images
of `dense/sparse`). This module never interprets them; it carries them.

In memory, visibility is compressed rows (`Visibility`): `offsets` (N + 1,)
and `image_indices`, the images of point i being
`image_indices[offsets[i]:offsets[i + 1]]`.
"""

from __future__ import annotations

import itertools
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Visibility:
    """Per-point image lists as compressed rows (see the module docstring)."""

    offsets: np.ndarray
    image_indices: np.ndarray

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=np.int64)
        indices = np.asarray(self.image_indices, dtype=np.uint32)
        if offsets.ndim != 1 or len(offsets) < 1 or offsets[0] != 0:
            raise ValueError("offsets must be 1-D and start at 0.")
        if np.any(np.diff(offsets) < 0) or offsets[-1] != len(indices):
            raise ValueError(f"offsets end at {offsets[-1]} but there are {len(indices)} indices.")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "image_indices", indices)

    def __len__(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> np.ndarray:
        """(N,) int64 number of images seeing each point."""
        return np.diff(self.offsets)

    def of(self, point: int) -> np.ndarray:
        """The image indices of one point."""
        return self.image_indices[self.offsets[point] : self.offsets[point + 1]]

    def to_lists(self) -> list[list[int]]:
        return [self.of(i).tolist() for i in range(len(self))]

    @classmethod
    def from_lists(cls, lists: Sequence[Sequence[int]]) -> Visibility:
        counts = np.array([len(v) for v in lists], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        flat = [i for v in lists for i in v]
        return cls(offsets, np.array(flat, dtype=np.uint32))

    def take(self, rows: np.ndarray) -> Visibility:
        """The visibility of points `rows` (an index array, repeats allowed), in that order."""
        rows = np.asarray(rows, dtype=np.int64)
        counts = self.counts[rows]
        offsets = np.concatenate([[0], np.cumsum(counts)])
        # position j of the output takes source entry starts[row] + (j - offsets[row's slot])
        gather = np.repeat(self.offsets[rows] - offsets[:-1], counts) + np.arange(offsets[-1])
        return Visibility(offsets, self.image_indices[gather])


def _count_positions(values: Sequence[int], n: int, path: Path) -> np.ndarray:
    """(n,) int64 position of each point's count among the file's uint32 values.

    Each position depends on every count before it, so this is one pass in Python; the
    values are read through a memoryview (no copy as Python ints) and the positions
    accumulated in C (`itertools.accumulate`): 3 times faster than a loop over a list.
    """
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    try:
        positions = itertools.accumulate(
            itertools.repeat(None, n - 1), lambda at, _: at + 1 + values[at], initial=0
        )
        return np.fromiter(positions, dtype=np.int64, count=n)
    except IndexError:
        raise RdcError(f"truncated: ends before its {n:,} points", path=path) from None


def read_vis(path: Path | str, expected_points: int | None = None) -> Visibility:
    """Read a COLMAP `.vis` file. Raises `RdcError` when it is truncated or does not match."""
    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "no such visibility file", path=path, fix="run the densification step (step 7) first"
        )
    raw = path.read_bytes()
    if len(raw) < 8 or (len(raw) - 8) % 4:
        raise RdcError(f"not a COLMAP .vis file ({len(raw)} bytes)", path=path)
    n = int(np.frombuffer(raw[:8], dtype="<u8")[0])
    if expected_points is not None and n != expected_points:
        raise RdcError(
            f"holds {n:,} points but its cloud has {expected_points:,}",
            path=path,
            fix="write the cloud and its .vis together again",
        )
    data = np.frombuffer(raw[8:], dtype="<u4")
    values = memoryview(raw)[8:].cast("I") if sys.byteorder == "little" else data.tolist()
    count_positions = _count_positions(values, n, path)
    end = 0
    if n:
        last = int(count_positions[-1])
        end = last + 1 + int(data[last]) if last < len(data) else last + 1
        if end > len(data):
            raise RdcError("truncated: the last point's image indices are cut", path=path)
    if end != len(data):
        raise RdcError(f"{len(data) - end} values after the last point", path=path)
    counts = data[count_positions].astype(np.int64)
    is_index = np.ones(len(data), dtype=bool)
    is_index[count_positions] = False
    offsets = np.concatenate([[0], np.cumsum(counts)])
    return Visibility(offsets, data[is_index].astype(np.uint32))


WRITE_POINTS = 1 << 20
"""Points a `.vis` file is written by at a time: memory for a chunk, not the whole file."""


def write_vis(path: Path | str, visibility: Visibility) -> Path:
    """Write `visibility` as a COLMAP `.vis` file, atomically (`WRITE_POINTS` at a time)."""
    path = Path(path)
    n = len(visibility)
    counts, offsets = visibility.counts, visibility.offsets
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        stream.write(np.array([n], dtype="<u8").tobytes())
        for start in range(0, n, WRITE_POINTS):
            stop = min(n, start + WRITE_POINTS)
            first, last = int(offsets[start]), int(offsets[stop])
            out = np.empty(stop - start + last - first, dtype="<u4")
            count_positions = offsets[start:stop] - first + np.arange(stop - start)
            is_index = np.ones(len(out), dtype=bool)
            is_index[count_positions] = False
            out[count_positions] = counts[start:stop]
            out[is_index] = visibility.image_indices[first:last]
            stream.write(out.tobytes())
    logger.debug("wrote visibility of %d points to %s", n, path)
    return path
