"""Fixtures of the ground-truth tests: the demo scene and its occluders, built once, with
the options a user gets by default (`main_pipeline.py`'s)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from rdc.formats.mesh import TriangleMesh
from rdc.gt.occlusion_mesh import poisson_occlusion_mesh
from rdc.gt.splats import create_splats
from rdc.lidar.filtering import voxel_means
from rdc.options import PipelineOptions
from rdc.step_options import OcclusionStepOptions
from tests.gt.demo_scene import DemoScene, make_scene

DEFAULTS = PipelineOptions()


@dataclass
class SceneWithOccluders:
    scene: DemoScene
    mesh: TriangleMesh
    splats: TriangleMesh


@pytest.fixture(scope="session")
def demo() -> SceneWithOccluders:
    """The demo scene (1.5 cm lidar noise), its trimmed Poisson mesh (`--mesh_resolution`)
    and the splats `--splats` adds (`--splat_threshold`, `--max_splat_size`), as step 9
    makes them."""
    scene = make_scene(noise_m=0.015)
    resolution = DEFAULTS.mesh_resolution
    xyz, normals, _ = voxel_means(scene.lidar_xyz, resolution, scene.lidar_normals)
    assert normals is not None
    mesh = poisson_occlusion_mesh(xyz, normals, resolution)
    splats = create_splats(
        scene.lidar_xyz,
        scene.lidar_normals,
        mesh,
        DEFAULTS.splat_threshold,
        OcclusionStepOptions.of(DEFAULTS).effective_max_splat_size,
        corner_test=True,
    )
    return SceneWithOccluders(scene, mesh, splats)
