"""Depth map files: ETH3D's raw float32 layout, gzip written with ISA-L and read by any gzip."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from rdc.errors import RdcError
from rdc.formats.depth_maps import read_depth_map, truncate_mantissa, write_depth_gz


@pytest.fixture
def depth() -> np.ndarray:
    rng = np.random.default_rng(0)
    d = rng.uniform(1.0, 80.0, (48, 64)).astype(np.float32)
    d[rng.random(d.shape) < 0.3] = np.inf
    return d


def test_round_trip_and_standard_gzip(depth: np.ndarray, tmp_path: Path) -> None:
    path = write_depth_gz(tmp_path / "frame.jpg.gz", depth)
    np.testing.assert_array_equal(read_depth_map(path, 64, 48), depth)
    # what Python's own gzip (and ETH3D's readers) see: the raw little-endian float32 rows
    raw = np.frombuffer(gzip.decompress(path.read_bytes()), dtype="<f4").reshape(48, 64)
    np.testing.assert_array_equal(raw, depth)
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_raw_files_and_invalid_values(tmp_path: Path) -> None:
    values = np.array([[1.5, 0.0, -2.0], [np.nan, np.inf, 7.25]], dtype="<f4")
    path = tmp_path / "frame.raw"
    path.write_bytes(values.tobytes())
    read = read_depth_map(path, 3, 2)
    assert read.dtype == np.float32
    np.testing.assert_array_equal(read, [[1.5, np.inf, np.inf], [np.inf, np.inf, 7.25]])


def test_size_mismatch_names_the_file_and_the_fix(depth: np.ndarray, tmp_path: Path) -> None:
    path = write_depth_gz(tmp_path / "frame.jpg.gz", depth)
    with pytest.raises(RdcError) as raised:
        read_depth_map(path, 32, 24, fix="pass the right camera")
    assert raised.value.path == path
    assert "3072 float32 values but a 32x24 camera has 768" in str(raised.value)
    assert "pass the right camera" in str(raised.value)


@pytest.mark.parametrize("damage", ["cut", "flip", "garbage"])
def test_damaged_files_give_a_clear_error(depth: np.ndarray, tmp_path: Path, damage: str) -> None:
    path = write_depth_gz(tmp_path / "frame.jpg.gz", depth)
    data = bytearray(path.read_bytes())
    if damage == "cut":
        data = data[: len(data) // 2]
    elif damage == "flip":
        for k in range(20, len(data) - 8, 97):
            data[k] ^= 0x5A
    else:
        data = bytearray(b"not a gzip stream at all")
    path.write_bytes(bytes(data))
    with pytest.raises(RdcError, match="cannot read this depth map") as raised:
        read_depth_map(path, 64, 48)
    assert raised.value.path == path


def test_truncate_mantissa_bounds_the_change(depth: np.ndarray) -> None:
    truncated = truncate_mantissa(depth, 12)
    finite = np.isfinite(depth)
    assert np.isinf(truncated[~finite]).all()
    relative = (depth[finite] - truncated[finite]) / depth[finite]
    assert (relative >= 0).all() and relative.max() < 2.0 ** (12 - 23)
    np.testing.assert_array_equal(truncate_mantissa(depth, 0), depth)
