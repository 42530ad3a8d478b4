"""Mesh PLY files, the Poisson occlusion mesh and its trimming, ray casting."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from rdc.errors import RdcError
from rdc.formats.mesh import TriangleMesh, read_mesh, write_mesh
from rdc.gt.occlusion_mesh import poisson_depth, poisson_occlusion_mesh, trim_unsupported
from rdc.gt.raycast import OcclusionScene


def test_mesh_round_trip_and_polygons(tmp_path: Path) -> None:
    mesh = TriangleMesh(np.random.default_rng(0).normal(size=(6, 3)), [[0, 1, 2], [3, 4, 5]])
    read = read_mesh(write_mesh(tmp_path / "m.ply", mesh))
    np.testing.assert_array_equal(read.faces, mesh.faces)
    np.testing.assert_array_equal(read.vertices, mesh.vertices)
    # a quad is read as two triangles
    vertex = np.zeros(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    face = np.empty(1, dtype=[("vertex_indices", "O")])
    face["vertex_indices"][0] = np.array([0, 1, 2, 3], dtype=np.int32)
    path = tmp_path / "quad.ply"
    PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")]).write(path)
    assert read_mesh(path).faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert len(read_mesh(write_mesh(tmp_path / "e.ply", TriangleMesh.empty()))) == 0
    with pytest.raises(RdcError):
        read_mesh(tmp_path / "missing.ply")


def test_a_mesh_is_written_as_plyfile_writes_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    mesh = TriangleMesh(rng.normal(size=(50, 3)), rng.integers(0, 50, (70, 3)))
    ours = write_mesh(tmp_path / "ours.ply", mesh, comments=("made by a test",))
    vertex = np.empty(50, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    vertex["x"], vertex["y"], vertex["z"] = mesh.vertices.T
    face = np.empty(70, dtype=[("vertex_indices", "<i4", (3,))])
    face["vertex_indices"] = mesh.faces
    elements = [
        PlyElement.describe(vertex, "vertex"),
        PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"}),
    ]
    PlyData(elements, text=False, byte_order="<", comments=["made by a test"]).write(
        tmp_path / "plyfile.ply"
    )
    assert ours.read_bytes() == (tmp_path / "plyfile.ply").read_bytes()


def test_poisson_depth_meets_the_resolution() -> None:
    assert poisson_depth(100.0, 0.2) == 10  # 110 m / 2^10 = 0.107 m <= 0.2 < 0.215
    assert 110.0 / 2 ** poisson_depth(100.0, 0.2) <= 0.2
    assert poisson_depth(10.0, 5.0) == 5  # at least the minimum depth


def test_trim_drops_triangles_far_from_the_lidar() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [11, 0, 0], [10, 1, 0.0]])
    mesh = TriangleMesh(vertices, [[0, 1, 2], [3, 4, 5]])
    trimmed = trim_unsupported(mesh, np.array([[0.3, 0.3, 0.0]]), max_distance_m=0.5)
    assert len(trimmed) == 1 and len(trimmed.vertices) == 3
    assert trimmed.vertices[:, 0].max() == 1


def test_poisson_mesh_of_a_noisy_plane_lies_on_it() -> None:
    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(-5, 5, (20000, 2)), rng.normal(0, 0.01, 20000)])
    normals = np.tile([0.0, 0.0, 1.0], (len(xyz), 1))
    mesh = poisson_occlusion_mesh(xyz, normals, resolution_m=0.5)
    vertices = mesh.vertices
    assert len(mesh) > 100
    # trimmed to the lidar's support (Poisson alone fills its whole bounding cube)
    assert np.abs(vertices[:, :2]).max() < 5 + 2 * 0.5 + 0.5
    inner = np.abs(vertices[:, :2]).max(axis=1) < 4
    assert np.abs(vertices[inner, 2]).max() < 0.05


def test_raycast_depth_and_max_depth() -> None:
    mesh = TriangleMesh([[-10, -10, 5], [10, -10, 5], [0, 10, 5]], [[0, 1, 2]])
    scene = OcclusionScene([mesh, TriangleMesh.empty()])
    directions = np.array([[0, 0, 1.0], [0.1, 0.1, 1.0], [0, 0, -1.0]])
    # float32 ray parameters from Embree, whose kernels depend on the CPU: ~2 ulps at 5 m
    np.testing.assert_allclose(scene.cast(np.zeros(3), directions), [5, 5, np.inf], atol=1e-6)
    np.testing.assert_allclose(scene.cast(np.zeros(3), directions, max_t=4.0), [np.inf] * 3)
    assert np.isinf(OcclusionScene([]).cast(np.zeros(3), directions)).all()


_FORKED: dict[str, OcclusionScene] = {}


def _cast_in_child(directions: np.ndarray) -> tuple[bool, np.ndarray]:
    scene = _FORKED["scene"]
    return scene.built, scene.cast(np.zeros(3), directions)


def test_the_tree_is_built_once_before_processes_fork() -> None:
    """Built at construction, so forked processes share the tree and need not build it."""
    mesh = TriangleMesh([[-10, -10, 5], [10, -10, 5], [0, 10, 5]], [[0, 1, 2]])
    scene = OcclusionScene([mesh])
    assert scene.built and OcclusionScene([]).built
    directions = np.array([[0, 0, 1.0], [0.2, 0.1, 1.0]])
    _FORKED["scene"] = scene
    try:
        with multiprocessing.get_context("fork").Pool(1) as pool:
            built, depths = pool.apply(_cast_in_child, (directions,))
    finally:
        _FORKED.clear()
    assert built
    np.testing.assert_array_equal(depths, scene.cast(np.zeros(3), directions))


def test_delaunay_mesher_is_run_through_colmap(tmp_path: Path) -> None:
    from rdc.gt.occlusion_mesh import delaunay_occlusion_mesh

    source = write_mesh(
        tmp_path / "source.ply", TriangleMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    )
    colmap = tmp_path / "colmap"
    log = tmp_path / "args.txt"
    colmap.write_text(
        "#!/bin/sh\n"
        f'echo "$@" > {log}\n'
        'while [ "$1" != "--output_path" ]; do shift; done\n'
        f'cp {source} "$2"\n'
    )
    colmap.chmod(0o755)
    dense = tmp_path / "dense"
    dense.mkdir()
    with pytest.raises(RdcError, match=r"fused\.ply missing"):
        delaunay_occlusion_mesh(colmap, dense, tmp_path / "mesh.ply")
    (dense / "fused.ply").write_bytes(b"")
    (dense / "fused.ply.vis").write_bytes(b"")
    mesh = delaunay_occlusion_mesh(colmap, dense, tmp_path / "mesh.ply")
    assert len(mesh) == 1 and (tmp_path / "mesh.ply").exists()
    args = log.read_text().split()
    assert args[:5] == ["delaunay_mesher", "--input_type", "dense", "--input_path", str(dense)]
