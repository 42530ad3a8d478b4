"""MeshLab projects: the file format, each operation, and the meshlab_xml_writer CLI."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli.meshlab_xml_writer import main as mxw_main
from rdc.errors import RdcError
from rdc.formats.meshlab import (
    add_meshes,
    create_project,
    read_project,
    read_transform,
    remove_mesh,
    transform_project,
    write_project,
)

MESHLAB_FILE = """<!DOCTYPE MeshLabDocument>
<MeshLabProject>
 <MeshGroup>
  <MLMesh label="scan1" filename="Lidar/scan1.ply" visible="1">
   <MLMatrix44>
1 0 0 10.5
0 1 0 -2
0 0 1 0.25
0 0 0 1
</MLMatrix44>
   <RenderingOption pointSize="3"/>
  </MLMesh>
  <MLMesh label="scan2.ply" filename="/abs/scan2.ply" visible="0">
   <MLMatrix44>
0 -1 0 0
1 0 0 0
0 0 1 0
0 0 0 1
</MLMatrix44>
  </MLMesh>
 </MeshGroup>
 <RasterGroup>
  <MLRaster label="img"/>
 </RasterGroup>
</MeshLabProject>
"""


def _random_rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * np.sign(np.linalg.det(q))
    m[:3, 3] = rng.normal(size=3) * 100
    return m


def test_reads_a_meshlab_file(tmp_path: Path) -> None:
    mlp = tmp_path / "project.mlp"
    mlp.write_text(MESHLAB_FILE)
    project = read_project(mlp)
    assert [m.label for m in project.meshes] == ["scan1", "scan2.ply"]
    assert project.meshes[0].path == tmp_path / "Lidar" / "scan1.ply"
    assert project.meshes[1].path == Path("/abs/scan2.ply")
    np.testing.assert_array_equal(project.meshes[0].project_from_mesh[:3, 3], [10.5, -2, 0.25])
    assert project.meshes[1].project_from_mesh[0, 1] == -1  # row-major
    assert project.meshes[1].attributes == {"visible": "0"}


def test_round_trip_is_exact_and_paths_stay_relative(tmp_path: Path) -> None:
    mlp = tmp_path / "project.mlp"
    mlp.write_text(MESHLAB_FILE)
    project = read_project(mlp)
    project = transform_project(project, _random_rigid(0))
    out = tmp_path / "sub" / "copy.mlp"
    write_project(project, out)
    text = out.read_text()
    assert text.startswith("<!DOCTYPE MeshLabDocument>")
    root = ET.fromstring(text.split("\n", 1)[1])
    assert root.find("MeshGroup/MLMesh").get("filename") == "../Lidar/scan1.ply"  # type: ignore[union-attr]
    assert root.find("RasterGroup/MLRaster") is not None
    back = read_project(out)
    for a, b in zip(project.meshes, back.meshes, strict=True):
        assert a.path == b.path and a.label == b.label
        np.testing.assert_array_equal(a.project_from_mesh, b.project_from_mesh)


def test_operations(tmp_path: Path) -> None:
    models = [tmp_path / "Lidar" / f"scan{i}.ply" for i in range(3)]
    mlp = tmp_path / "lidar.mlp"
    project = create_project(mlp, models[:2])
    assert all(np.array_equal(m.project_from_mesh, np.eye(4)) for m in project.meshes)
    assert read_project(mlp).meshes[1].path == models[1]
    added = add_meshes(project, [models[2]], start_index=0)
    assert [m.path.name for m in added.meshes] == ["scan2.ply", "scan0.ply", "scan1.ply"]
    assert [m.path.name for m in add_meshes(project, [models[2]]).meshes][-1] == "scan2.ply"
    assert [m.path.name for m in remove_mesh(added, 0).meshes] == ["scan0.ply", "scan1.ply"]
    assert [m.path.name for m in remove_mesh(added, -1).meshes] == ["scan2.ply", "scan0.ply"]
    with pytest.raises(RdcError, match="no mesh 3"):
        remove_mesh(added, 3)
    with pytest.raises(RdcError, match="start index"):
        add_meshes(project, [models[2]], start_index=5)
    t = _random_rigid(1)
    moved = transform_project(project, t)
    np.testing.assert_allclose(moved.meshes[0].project_from_mesh, t)
    restored = transform_project(moved, t, inverse=True)
    np.testing.assert_allclose(restored.meshes[1].project_from_mesh, np.eye(4), atol=1e-12)


def test_transform_files(tmp_path: Path) -> None:
    t = _random_rigid(2)
    path = tmp_path / "m.txt"
    np.savetxt(path, t)
    np.testing.assert_array_equal(read_transform(path), t)
    np.savetxt(path, t[:3])
    np.testing.assert_array_equal(read_transform(path), t)
    path.write_text("1 2 3\n")
    with pytest.raises(RdcError, match="not a 4x4 transform"):
        read_transform(path)
    np.savetxt(path, np.ones((4, 4)))
    with pytest.raises(RdcError, match="last row"):
        read_transform(path)


def test_malformed_project(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mlp"
    bad.write_text("<MeshLabProject><MeshGroup><MLMesh label='a'")
    with pytest.raises(RdcError, match="not a valid MeshLab project"):
        read_project(bad)
    bad.write_text("<Other/>")
    with pytest.raises(RdcError, match="MeshLabProject"):
        read_project(bad)
    bad.write_text(
        "<MeshLabProject><MeshGroup><MLMesh filename='a.ply'>"
        "<MLMatrix44>1 2 3</MLMatrix44></MLMesh></MeshGroup></MeshLabProject>"
    )
    with pytest.raises(RdcError, match="bad MLMatrix44"):
        read_project(bad)


def test_cli_subcommands_as_the_guide_uses_them(tmp_path: Path) -> None:
    lidar = tmp_path / "Lidar"
    clouds = [str(lidar / "cloud1_filtered.ply"), str(lidar / "cloud2_filtered.ply")]
    lidar_mlp = tmp_path / "lidar.mlp"
    aligned = tmp_path / "aligned.mlp"
    assert mxw_main(["create", "--input_models", *clouds, "--output_meshlab", str(lidar_mlp)]) == 0
    assert len(read_project(lidar_mlp)) == 2
    dense = str(tmp_path / "Thorough" / "georef_dense.ply")
    argv = ["add", "--input_models", dense, "--start_index", "0"]
    argv += ["--input_meshlab", str(lidar_mlp), "--output_meshlab", str(aligned)]
    assert mxw_main(argv) == 0
    assert read_project(aligned).meshes[0].path.name == "georef_dense.ply"
    matrix = tmp_path / "matrix_thorough.txt"
    t = _random_rigid(3)
    np.savetxt(matrix, t)
    argv = ["transform", "--input_meshlab", str(lidar_mlp), "--output_meshlab", str(aligned)]
    assert mxw_main([*argv, "--transform", str(matrix), "--inverse"]) == 0
    np.testing.assert_allclose(read_project(aligned).meshes[1].project_from_mesh, np.linalg.inv(t))
    argv = ["remove", "--input_meshlab", str(aligned), "--output_meshlab", str(aligned)]
    assert mxw_main([*argv, "--index", "0", "-v"]) == 0
    assert [m.path.name for m in read_project(aligned).meshes] == ["cloud2_filtered.ply"]


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["remove", "--input_meshlab", str(tmp_path / "missing.mlp"), "--output_meshlab", "x.mlp"]
    assert mxw_main(argv) == EXIT_USER_ERROR
    assert "option --input_meshlab: no such file: " in capsys.readouterr().err


def test_cli_transforms_and_labels_place_and_name_the_models(tmp_path: Path) -> None:
    clouds = [str(tmp_path / "a.ply"), str(tmp_path / "b.ply")]
    t1, t2 = _random_rigid(1), _random_rigid(2)
    m1, m2 = tmp_path / "m1.txt", tmp_path / "m2.txt"
    np.savetxt(m1, t1)
    np.savetxt(m2, t2)
    lidar = tmp_path / "lidar.mlp"
    argv = ["create", "--input_models", *clouds, "--output_meshlab", str(lidar)]
    assert mxw_main([*argv, "--transforms", str(m1), str(m2), "--labels", "A", "B"]) == 0
    project = read_project(lidar)
    assert [m.label for m in project.meshes] == ["A", "B"]
    np.testing.assert_allclose(project.meshes[0].project_from_mesh, t1)
    np.testing.assert_allclose(project.meshes[1].project_from_mesh, t2)
    # add: one transform file places every added model; --labels names them
    aligned = tmp_path / "aligned.mlp"
    added = [str(tmp_path / "dense.ply"), str(tmp_path / "other.ply")]
    argv = ["add", "--input_models", *added, "--start_index", "0"]
    argv += ["--input_meshlab", str(lidar), "--output_meshlab", str(aligned)]
    assert mxw_main([*argv, "--transforms", str(m2), "--labels", "dense", "other"]) == 0
    project = read_project(aligned)
    assert [m.label for m in project.meshes] == ["dense", "other", "A", "B"]
    for placed in project.meshes[:2]:
        np.testing.assert_allclose(placed.project_from_mesh, t2)
    np.testing.assert_allclose(project.meshes[2].project_from_mesh, t1)


def test_cli_transforms_and_labels_that_do_not_match_the_models(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clouds = [str(tmp_path / f"{n}.ply") for n in "abc"]
    matrices = [tmp_path / "m1.txt", tmp_path / "m2.txt"]
    for m in matrices:
        np.savetxt(m, np.eye(4))
    out = tmp_path / "out.mlp"
    argv = ["create", "--input_models", *clouds, "--output_meshlab", str(out)]
    assert mxw_main([*argv, "--transforms", *map(str, matrices)]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert "2 transform files for 3 models" in err and "m1.txt" in err
    assert mxw_main([*argv, "--labels", "x", "y"]) == EXIT_USER_ERROR
    assert "2 labels for 3 models" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    assert mxw_main([*argv, "--transforms", str(bad)]) == EXIT_USER_ERROR
    assert "bad.txt" in capsys.readouterr().err
    assert not out.exists()
