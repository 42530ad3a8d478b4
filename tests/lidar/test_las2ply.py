"""las2ply: real LAS/LAZ files, CRS checks, the shared centroid, float32 precision, the CLI."""

from __future__ import annotations

import logging
from pathlib import Path

import laspy
import numpy as np
import pytest
from lidar_scene import write_las

from rdc.cli import EXIT_USER_ERROR
from rdc.cli.las2ply import main as las2ply_main
from rdc.errors import RdcError
from rdc.formats.centroid import check_centred_precision, read_centroid
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.lidar.las2ply import las_to_ply


def _outputs(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_append_bug_laz_converts_with_its_crs_and_centroid(
    real_data_dir: Path, tmp_path: Path
) -> None:
    source = real_data_dir / "lidar" / "append-bug.laz"
    result = las_to_ply([source], tmp_path, system="epsg:2154")
    las = laspy.read(source)
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    assert result.crs is not None and result.crs.to_epsg() == 2154
    np.testing.assert_allclose(result.centroid, xyz.mean(axis=0), rtol=0, atol=1e-6)
    assert 698_000 < result.centroid[0] < 699_000 and 6_259_000 < result.centroid[1] < 6_260_000
    (cloud,) = result.clouds
    assert cloud.ply_path == tmp_path / "append-bug.ply" and cloud.point_count == 37_805
    # the centroid file reads back to the same float64, bit for bit
    lines = (tmp_path / "append-bug_centroid.txt").read_text().splitlines()
    assert len(lines) == 3
    np.testing.assert_array_equal(read_centroid(cloud.centroid_path), result.centroid)
    ply = read_ply(cloud.ply_path)
    assert ply.xyz.dtype == np.float32 and ply.colors is not None and ply.intensity is not None
    error = np.abs(ply.xyz.astype(np.float64) + result.centroid - xyz).max()
    assert error < 1e-3 and cloud.max_error_m < 1e-3


def test_append_bug_crs_is_taken_when_no_system_is_given(
    real_data_dir: Path, tmp_path: Path
) -> None:
    result = las_to_ply([real_data_dir / "lidar" / "append-bug.laz"], tmp_path)
    assert result.crs is not None and result.crs.to_epsg() == 2154


def test_geographic_file_is_refused_and_nothing_is_written(
    real_data_dir: Path, tmp_path: Path
) -> None:
    with pytest.raises(RdcError, match="geographic") as caught:
        las_to_ply(
            [real_data_dir / "lidar" / "epsg_4326.las"], tmp_path / "out", system="epsg:2154"
        )
    message = str(caught.value)
    assert "EPSG:4326" in message and "reproject" in message
    assert _outputs(tmp_path / "out") == []


def test_crs_that_does_not_fit_its_coordinates_is_reported(
    real_data_dir: Path, tmp_path: Path
) -> None:
    source = real_data_dir / "lidar" / "simple1_4.las"
    with pytest.raises(RdcError, match="does not fit its coordinates") as caught:
        las_to_ply([source], tmp_path)
    assert "EPSG:4326" in str(caught.value) and "--ignore_file_crs" in str(caught.value)
    assert _outputs(tmp_path) == []
    # told to ignore the file's CRS, it converts (with a warning)
    result = las_to_ply([source], tmp_path, ignore_file_crs=True)
    assert result.clouds[0].point_count == 22_600
    assert any("ignoring its CRS" in w for w in result.warnings)


def test_file_without_crs_converts_with_a_warning(
    real_data_dir: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="rdc.lidar"):
        result = las_to_ply([real_data_dir / "lidar" / "simple.las"], tmp_path)
    assert result.clouds[0].point_count == 1_065
    assert any("no CRS" in r.getMessage() for r in caplog.records)
    assert (tmp_path / "simple.ply").is_file() and (tmp_path / "simple_centroid.txt").is_file()


def test_no_crs_far_from_system_is_reported(real_data_dir: Path, tmp_path: Path) -> None:
    result = las_to_ply([real_data_dir / "lidar" / "simple.las"], tmp_path, system="epsg:2154")
    assert any("far outside" in w and "EPSG:2154" in w for w in result.warnings)


def test_crs_disagreeing_with_system_names_both(real_data_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(RdcError) as caught:
        las_to_ply([real_data_dir / "lidar" / "autzen-utm.las"], tmp_path, system="epsg:2154")
    message = str(caught.value)
    assert "EPSG:26910" in message and "EPSG:2154" in message and "--system epsg:26910" in message
    result = las_to_ply([real_data_dir / "lidar" / "autzen-utm.las"], tmp_path, system="EPSG:26910")
    assert result.clouds[0].point_count == 1_065


def test_compound_crs_matches_its_horizontal_system(tmp_path: Path) -> None:
    xyz = np.array([[700_000.0, 6_600_000.0, 100.0], [700_010.0, 6_600_020.0, 105.0]] * 5)
    source = write_las(tmp_path / "c.las", xyz, version="1.4", point_format=6, crs="EPSG:2154+5720")
    result = las_to_ply([source], tmp_path / "out", system="epsg:2154")
    assert result.clouds[0].crs is not None


def test_system_must_be_projected_metres(tmp_path: Path) -> None:
    source = write_las(tmp_path / "a.las", np.ones((3, 3)))
    with pytest.raises(RdcError, match="not a projected CRS"):
        las_to_ply([source], tmp_path / "out", system="epsg:4326")
    with pytest.raises(RdcError, match="foot"):
        las_to_ply([source], tmp_path / "out", system="epsg:2264")
    with pytest.raises(RdcError, match="not a CRS pyproj knows"):
        las_to_ply([source], tmp_path / "out", system="epsg:999999")


def test_feet_crs_in_file_is_refused(tmp_path: Path) -> None:
    xyz = np.array([[2_000_000.0, 700_000.0, 100.0], [2_000_100.0, 700_100.0, 110.0]])
    source = write_las(tmp_path / "feet.las", xyz, version="1.4", point_format=6, crs="EPSG:2264")
    with pytest.raises(RdcError, match="foot"):
        las_to_ply([source], tmp_path / "out")


def test_several_clouds_share_the_first_las_centroid(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform([700_000, 6_600_000, 0], [700_500, 6_600_500, 50], (1000, 3))
    b = a[:500] + np.array([300.0, 200.0, 1.0])
    inputs = tmp_path / "in"
    inputs.mkdir()
    world = PointCloud(xyz=rng.normal(size=(20, 3)).astype(np.float32))
    ply_in = write_ply(inputs / "recon.ply", world)
    las_a = write_las(inputs / "a.las", a, crs="EPSG:2154")
    las_b = write_las(inputs / "b.laz", b, version="1.4", point_format=7, crs="EPSG:2154")
    out = tmp_path / "out"
    result = las_to_ply([ply_in, las_a, las_b], out, system="epsg:2154")
    quantised = np.round(a, 3)
    np.testing.assert_allclose(result.centroid, quantised.mean(axis=0), atol=1e-6)
    for name in ("a", "b", "recon"):
        np.testing.assert_array_equal(read_centroid(out / f"{name}_centroid.txt"), result.centroid)
    back_b = read_ply(out / "b.ply").xyz.astype(np.float64) + result.centroid
    assert np.abs(back_b - np.round(b, 3)).max() < 1e-3
    # PLY input passes through unchanged (it is already in the world frame)
    np.testing.assert_array_equal(read_ply(out / "recon.ply").xyz, world.xyz)


def test_ply_alone_has_a_zero_centroid_unless_given(tmp_path: Path) -> None:
    ply = write_ply(tmp_path / "in" / "scan.ply", PointCloud(xyz=np.ones((5, 3), dtype=np.float32)))
    result = las_to_ply([ply], tmp_path / "out")
    np.testing.assert_array_equal(
        read_centroid(tmp_path / "out" / "scan_centroid.txt"), np.zeros(3)
    )
    given = np.array([1.5, 2.5, 3.5])
    result = las_to_ply([ply], tmp_path / "out2", centroid=given)
    np.testing.assert_array_equal(result.centroid, given)
    np.testing.assert_array_equal(read_ply(tmp_path / "out2" / "scan.ply").xyz, np.ones((5, 3)))


def test_output_never_overwrites_the_input(tmp_path: Path) -> None:
    ply = write_ply(tmp_path / "scan.ply", PointCloud(xyz=np.ones((5, 3), dtype=np.float32)))
    with pytest.raises(RdcError, match="overwrite the input"):
        las_to_ply([ply], tmp_path)


def test_ten_km_scene_keeps_every_point_within_a_millimetre(tmp_path: Path) -> None:
    """Lambert-93 coordinates, 10 km across, every corner included, millimetre LAS records."""
    rng = np.random.default_rng(3)
    lower = np.array([650_000.0, 6_860_000.0, -50.0])
    span = np.array([10_000.0, 10_000.0, 2_000.0])
    corners = lower + span * np.array(np.meshgrid([0, 1], [0, 1], [0, 1])).reshape(3, -1).T
    xyz = np.vstack([corners, lower + span * rng.uniform(0, 1, (200_000, 3))])
    source = write_las(tmp_path / "big.las", xyz, scale=0.001, crs="EPSG:2154")
    exact = np.round(xyz, 3)
    result = las_to_ply([source], tmp_path / "out", system="epsg:2154")
    # the centroid at one corner: the worst case, 10 km on each axis from it
    result_corner = las_to_ply([source], tmp_path / "corner", centroid=lower)
    for run, folder in ((result, "out"), (result_corner, "corner")):
        back = read_ply(tmp_path / folder / "big.ply").xyz.astype(np.float64) + run.centroid
        assert np.abs(back - exact).max() <= 1e-3
        assert run.clouds[0].max_error_m <= 1e-3


def test_scene_too_large_for_float32_is_refused(tmp_path: Path) -> None:
    xyz = np.array([[600_000.0, 6_800_000.0, 0.0], [700_000.0, 6_900_000.0, 10.0]])
    source = write_las(tmp_path / "huge.las", xyz, crs="EPSG:2154")
    with pytest.raises(RdcError, match=r"50\.0 km from the centroid") as caught:
        las_to_ply([source], tmp_path / "out", system="epsg:2154")
    assert "crop" in str(caught.value)
    assert _outputs(tmp_path / "out") == []


def test_precision_bound() -> None:
    assert check_centred_precision([-32_000.0] * 3, [32_000.0] * 3, [0.0] * 3, "x") < 1e-3
    with pytest.raises(RdcError):
        check_centred_precision([0.0] * 3, [33_000.0] * 3, [0.0] * 3, "x")


def test_corrupt_input_leaves_nothing(tmp_path: Path) -> None:
    good = write_las(tmp_path / "good.las", np.random.default_rng(0).uniform(0, 10, (100, 3)))
    bad = tmp_path / "bad.las"
    bad.write_bytes(good.read_bytes()[:-50])
    with pytest.raises(RdcError, match="truncated"):
        las_to_ply([bad], tmp_path / "out")
    assert _outputs(tmp_path / "out") == []


def test_cli_converts_and_filters(
    real_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = real_data_dir / "lidar" / "append-bug.laz"
    code = las2ply_main(
        [str(source), "--output_folder", str(tmp_path), "--system", "epsg:2154", "--SOR", "10", "6"]
    )
    assert code == 0
    assert _outputs(tmp_path) == [
        "append-bug.ply",
        "append-bug_centroid.txt",
        "append-bug_filtered.ply",
    ]
    assert "append-bug.ply" in capsys.readouterr().out
    centroid_file = tmp_path / "append-bug_centroid.txt"
    again = tmp_path / "again"
    code = las2ply_main(
        [str(source), "--output_folder", str(again), "--centroid_path", str(centroid_file)]
    )
    assert code == 0
    np.testing.assert_array_equal(
        read_centroid(again / "append-bug_centroid.txt"), read_centroid(centroid_file)
    )


def test_cli_refusal_exits_with_a_message(
    real_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = las2ply_main(
        [str(real_data_dir / "lidar" / "epsg_4326.las"), "--output_folder", str(tmp_path)]
    )
    assert code == EXIT_USER_ERROR
    assert "geographic" in capsys.readouterr().err
