"""Reading LAS/LAZ (every version and point format) and PLY; writing PLY; bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lidar_scene import write_las
from plyfile import PlyData, PlyElement

from rdc.errors import RdcError
from rdc.formats import cloud_io as lidar_io
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import (
    cloud_ply_dtype,
    ply_dtype,
    read_cloud,
    read_las,
    read_ply,
    write_ply,
    write_ply_record,
)

VALID_FORMATS = {
    "1.1": (0, 1),
    "1.2": (0, 1, 2, 3),
    "1.3": (0, 1, 2, 3, 4, 5),
    "1.4": tuple(range(11)),
}
COLOR_FORMATS = {2, 3, 5, 7, 8, 10}


def _points(n: int = 50) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform([650_000, 6_800_000, 10], [650_100, 6_800_100, 60], (n, 3)).round(3)


@pytest.mark.parametrize(
    ("version", "point_format"),
    [(v, f) for v, formats in VALID_FORMATS.items() for f in formats],
)
def test_every_version_and_point_format_reads_back(
    tmp_path: Path, version: str, point_format: int
) -> None:
    xyz = _points()
    path = write_las(tmp_path / "cloud.las", xyz, version=version, point_format=point_format)
    las = read_las(path)
    assert las.version == version and las.point_format == point_format
    np.testing.assert_allclose(las.xyz(), xyz, atol=1e-6)
    np.testing.assert_allclose(las.centroid(), xyz.mean(axis=0), rtol=0, atol=1e-6)
    assert (las.colors is not None) == (point_format in COLOR_FORMATS)
    if las.colors is not None:
        assert las.colors.dtype == np.uint16 and las.colors[3, 0] == 3 * 257
    assert las.intensity is not None and las.intensity[7] == 7


def test_las_1_0_is_read(tmp_path: Path) -> None:
    """laspy cannot write LAS 1.0; 1.0 shares 1.1's layout, so a 1.1 file relabelled is one."""
    xyz = _points()
    path = write_las(tmp_path / "old.las", xyz, version="1.1", point_format=1)
    data = bytearray(path.read_bytes())
    data[25] = 0  # version minor
    path.write_bytes(bytes(data))
    las = read_las(path)
    assert las.version == "1.0"
    np.testing.assert_allclose(las.xyz(), xyz, atol=1e-6)


def test_laz_reads_through_lazrs(tmp_path: Path) -> None:
    xyz = _points(500)
    path = write_las(tmp_path / "cloud.laz", xyz, version="1.4", point_format=7)
    np.testing.assert_allclose(read_las(path).xyz(), xyz, atol=1e-6)
    assert read_cloud(path).xyz.dtype == np.float64


def test_laz_without_backend_names_the_fix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_las(tmp_path / "cloud.laz", _points(), version="1.4", point_format=6)
    monkeypatch.setattr(lidar_io, "laz_backends", lambda: ())
    with pytest.raises(RdcError, match=r"laspy\[lazrs\]") as caught:
        read_las(path)
    assert "cloud.laz" in str(caught.value)


@pytest.mark.parametrize("damage", ["empty", "truncated", "one_record_short", "garbage", "header"])
def test_bad_las_files_raise_a_clear_error(tmp_path: Path, damage: str) -> None:
    good = write_las(tmp_path / "good.las", _points(), version="1.2", point_format=3).read_bytes()
    bad = tmp_path / "bad.las"
    record = 34  # point format 3
    bad.write_bytes(
        {
            "empty": b"",
            "truncated": good[:-40],
            "one_record_short": good[:-record],
            "garbage": b"LASF" + bytes(range(256)) * 4,
            "header": good[:100],
        }[damage]
    )
    with pytest.raises(RdcError) as caught:
        read_las(bad)
    message = str(caught.value)
    assert "bad.las" in message and "Fix:" in message


def test_truncated_laz_raises(tmp_path: Path) -> None:
    good = write_las(tmp_path / "good.laz", _points(2000), version="1.4", point_format=7)
    bad = tmp_path / "bad.laz"
    bad.write_bytes(good.read_bytes()[:-500])
    with pytest.raises(RdcError, match=r"bad\.laz"):
        read_las(bad)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RdcError, match="no such file"):
        read_las(tmp_path / "nothing.las")


def test_ply_round_trip_keeps_every_attribute(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    n = 100
    normals = rng.normal(size=(n, 3)).astype(np.float32)
    cloud = PointCloud(
        xyz=rng.normal(size=(n, 3)).astype(np.float32),
        colors=rng.integers(0, 255, (n, 3)).astype(np.uint8),
        intensity=rng.integers(0, 60000, n).astype(np.uint16),
        normals=normals / np.linalg.norm(normals, axis=1, keepdims=True),
    )
    path = write_ply(tmp_path / "out.ply", cloud)
    ply = PlyData.read(str(path))
    assert ply.text is False and ply.byte_order == "<"
    assert [p.name for p in ply["vertex"].properties] == [
        "x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "intensity"
    ]  # fmt: skip
    assert ply["vertex"]["x"].dtype == np.float32
    back = read_ply(path)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_array_equal(back.intensity, cloud.intensity)
    np.testing.assert_array_equal(back.normals, cloud.normals)


def test_ply_uint16_colours_stay_uint16(tmp_path: Path) -> None:
    cloud = PointCloud(xyz=np.zeros((3, 3)), colors=np.full((3, 3), 60000, dtype=np.uint16))
    back = read_ply(write_ply(tmp_path / "c.ply", cloud))
    assert back.colors is not None and back.colors.dtype == np.uint16 and back.colors[0, 0] == 60000


def test_write_ply_refuses_positions_float32_cannot_hold(tmp_path: Path) -> None:
    cloud = PointCloud(xyz=np.array([[700_000.0, 6_600_000.0, 100.0]] * 3))
    with pytest.raises(ValueError, match="centre them first"):
        write_ply(tmp_path / "big.ply", cloud)
    assert list(tmp_path.iterdir()) == []


def test_ply_without_xyz_is_refused(tmp_path: Path) -> None:
    data = np.zeros(4, dtype=[("a", "f4"), ("b", "f4"), ("c", "f4")])
    path = tmp_path / "noxyz.ply"
    PlyData([PlyElement.describe(data, "vertex")]).write(str(path))
    with pytest.raises(RdcError, match=r"no x, y, z property"):
        read_ply(path)
    faces_only = tmp_path / "faces.ply"
    PlyData([PlyElement.describe(np.zeros(2, dtype=[("v", "i4")]), "face")]).write(str(faces_only))
    with pytest.raises(RdcError, match="no 'vertex' element"):
        read_ply(faces_only)


def test_truncated_ply_is_refused(tmp_path: Path) -> None:
    path = write_ply(tmp_path / "ok.ply", PointCloud(xyz=np.ones((1000, 3), dtype=np.float32)))
    bad = tmp_path / "bad.ply"
    bad.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(RdcError, match=r"bad\.ply"):
        read_ply(bad)


def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def explode(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(PlyData, "write", explode)
    with pytest.raises(OSError, match="disk full"):
        write_ply_record(tmp_path / "out.ply", np.zeros(3, dtype=ply_dtype()))
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(lidar_io, "ply_header", explode)  # fails with its file open
    with pytest.raises(OSError, match="disk full"):
        write_ply(tmp_path / "out.ply", PointCloud(xyz=np.zeros((3, 3), dtype=np.float32)))
    assert list(tmp_path.iterdir()) == []


def test_written_in_chunks_the_bytes_plyfile_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(0)
    n = 11
    cloud = PointCloud(
        xyz=rng.normal(size=(n, 3)),
        colors=rng.integers(0, 65535, (n, 3)).astype(np.uint16),
        intensity=rng.integers(0, 255, n).astype(np.uint8),
        normals=rng.normal(size=(n, 3)).astype(np.float32),
        extra={"gps_time": rng.normal(size=n), "class": rng.integers(0, 9, n).astype(np.int32)},
    )
    monkeypatch.setattr(lidar_io, "WRITE_ROWS", 4)
    write_ply(tmp_path / "ours.ply", cloud, comments=["made by a test"])
    record = np.empty(n, dtype=cloud_ply_dtype(cloud))
    for name in record.dtype.names or ():
        record[name] = PlyData.read(str(tmp_path / "ours.ply"))["vertex"][name]
    write_ply_record(tmp_path / "plyfile.ply", record, comments=["made by a test"])
    assert (tmp_path / "ours.ply").read_bytes() == (tmp_path / "plyfile.ply").read_bytes()
    back = read_ply(tmp_path / "ours.ply")
    assert np.allclose(back.xyz, cloud.xyz.astype(np.float32))
    assert np.array_equal(back.colors, cloud.colors)


def test_unknown_suffix(tmp_path: Path) -> None:
    (tmp_path / "cloud.xyz").write_text("0 0 0\n")
    with pytest.raises(RdcError, match="unknown point cloud type"):
        read_cloud(tmp_path / "cloud.xyz")


def test_las_with_extra_bytes_is_read(tmp_path: Path) -> None:
    import laspy

    xyz = _points(200)
    header = laspy.LasHeader(version="1.4", point_format=6)
    header.scales = np.array([0.001] * 3)
    header.offsets = np.floor(xyz.min(axis=0))
    header.add_extra_dim(laspy.ExtraBytesParams(name="deviation", type=np.float32))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.deviation = np.arange(200, dtype=np.float32)
    las.write(tmp_path / "extra.las")
    np.testing.assert_allclose(read_las(tmp_path / "extra.las").xyz(), xyz, atol=1e-6)
