"""Fixtures of the ground-truth tests: the demo scene and its occluders, built once."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from rdc.gt.demo_scene import DemoScene, make_scene
from rdc.gt.mesh_io import TriangleMesh
from rdc.gt.occlusion_mesh import poisson_occlusion_mesh
from rdc.gt.splats import create_splats
from rdc.gt.vis import voxel_subsample

MESH_RESOLUTION_M = 0.25
SPLAT_THRESHOLD_M = 0.05


@dataclass
class SceneWithOccluders:
    scene: DemoScene
    mesh: TriangleMesh
    splats: TriangleMesh


@pytest.fixture(scope="session")
def demo() -> SceneWithOccluders:
    """The demo scene (1.5 cm lidar noise), its trimmed Poisson mesh and its splats."""
    scene = make_scene(noise_m=0.015)
    xyz, normals = voxel_subsample(scene.lidar_xyz, MESH_RESOLUTION_M, scene.lidar_normals)
    assert normals is not None
    mesh = poisson_occlusion_mesh(xyz, normals, MESH_RESOLUTION_M)
    splats = create_splats(
        scene.lidar_xyz,
        scene.lidar_normals,
        mesh,
        SPLAT_THRESHOLD_M,
        2.5 * SPLAT_THRESHOLD_M,
        corner_test=True,
    )
    return SceneWithOccluders(scene, mesh, splats)
