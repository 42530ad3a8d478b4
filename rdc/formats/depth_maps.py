"""Depth map files as ETH3D writes them: a frame's float32 z-depths, row-major, gzip or raw.

`inf` means no depth; when read, 0, NaN and negative values mean it too. The
maps are compressed and decompressed with ISA-L (`isal`): standard gzip streams
that any gzip reader reads, about 4x faster to write and 2x faster to read than
zlib's level 1 (a 1920x1080 map: docs/gt_benchmark.md, "On the medium synthetic scene"),
and smaller.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np
from isal import igzip, isal_zlib
from numpy.typing import NDArray

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

# what a damaged file raises: gzip's BadGzipFile (an OSError), EOFError when cut
# short, ISA-L's own error for a broken deflate stream
_READ_ERRORS: tuple[type[Exception], ...] = (
    OSError,
    EOFError,
    cast("type[Exception]", isal_zlib.error),
)
REGENERATE = "regenerate the ground truth (step 10)"


def truncate_mantissa(depth: np.ndarray, dropped_bits: int) -> NDArray[np.float32]:
    """float32 `depth` with its `dropped_bits` lowest mantissa bits zeroed (towards zero; inf kept).

    The relative change is below 2^(dropped_bits - 23); the map compresses far better.
    """
    if dropped_bits <= 0:
        return np.asarray(depth, dtype=np.float32)
    mask = np.uint32((0xFFFFFFFF << dropped_bits) & 0xFFFFFFFF)
    return (np.ascontiguousarray(depth, dtype="<f4").view("<u4") & mask).view("<f4")


def write_depth_gz(path: Path, depth: np.ndarray, level: int = 1) -> Path:
    """Write an (H, W) map as the gzip of its float32 row-major bytes; `level` 0 to 3 (ISA-L's:
    1 is as fast as 0 and smaller). Atomic: the file appears complete or not at all."""
    data = np.ascontiguousarray(depth, dtype="<f4").tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(igzip.compress(data, compresslevel=level, mtime=0))
    return Path(path)


def read_depth_map(
    path: Path | str, width: int, height: int, *, fix: str = REGENERATE
) -> NDArray[np.float32]:
    """The (H, W) float32 map of `path` (`.gz`: gzip, else raw bytes), `inf` where there is no
    depth. `RdcError` naming the file when it cannot be read or does not hold W x H values;
    `fix` says what to do about a size mismatch."""
    path = Path(path)
    try:
        data = path.read_bytes()
        if path.suffix == ".gz":
            data = igzip.decompress(data)
    except _READ_ERRORS as error:
        message = f"cannot read this depth map ({error})"
        raise RdcError(message, path=path, fix=REGENERATE) from error
    if len(data) != 4 * width * height:
        raise RdcError(
            f"depth map holds {len(data) / 4:.0f} float32 values but a {width}x{height} "
            f"camera has {width * height}",
            path=path,
            fix=fix,
        )
    depth = np.frombuffer(data, dtype="<f4").reshape(height, width).astype(np.float32)
    depth[~(np.isfinite(depth) & (depth > 0))] = np.inf
    return depth
