"""Steps 9 and 10 end to end on a small workspace: files in, occlusion mesh, splats, depth maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
import pytest

from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.depth_maps import read_depth_map
from rdc.formats.mesh import read_mesh
from rdc.formats.meshlab import create_project
from rdc.formats.vis import Visibility, read_vis, write_vis
from rdc.gt.step import run_ground_truth, run_occlusion_mesh
from rdc.layout import Layout
from rdc.options import NormalsMethod, PipelineOptions
from rdc.pipelines import step_context
from tests.gt.demo_scene import make_scene, render_truth

SHIFT = np.array([5.0, -3.0, 1.0])


@pytest.mark.slow
def test_occlusion_mesh_and_ground_truth_steps(tmp_path: Path) -> None:
    scene = make_scene(density_per_m2=200.0)
    layout = Layout.from_folders(
        tmp_path / "Input", tmp_path / "Workspace", tmp_path / "Raw", tmp_path / "Converted"
    )
    workspace, raw = layout.workspace, layout.raw
    # the scan stored shifted; aligned.mlp maps it back into the reconstruction's frame
    scan = workspace.lidar / "scan.ply"
    write_ply(scan, PointCloud(xyz=(scene.lidar_xyz - SHIFT).astype(np.float32)))
    transform = np.eye(4)
    transform[:3, 3] = SHIFT
    create_project(workspace.aligned_mlp, [scan], transforms=[transform])
    # a "dense" cloud seen by the three cameras, and the model it comes from
    reconstruction = pycolmap.Reconstruction()
    for i, (camera, pose) in enumerate(scene.cameras, start=1):
        if not reconstruction.exists_camera(camera.camera_id):
            reconstruction.add_camera_with_trivial_rig(camera)
        image = pycolmap.Image(
            name=f"Videos/320x240/demo/demo_{i:05d}.jpg", camera_id=camera.camera_id, image_id=i
        )
        reconstruction.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pose))
    for folder in (workspace.georef_full, raw.video_models("320x240", "demo").final_model):
        folder.mkdir(parents=True)
        reconstruction.write(folder)
    dense = scene.lidar_xyz[::50]
    write_ply(workspace.georef_dense_ply, PointCloud(xyz=dense.astype(np.float32)))
    write_vis(
        Path(f"{workspace.georef_dense_ply}.vis"), Visibility.from_lists([[0, 1, 2]] * len(dense))
    )

    options = PipelineOptions(
        input_folder=layout.input.root,
        workspace=workspace.root,
        raw_output_folder=raw.root,
        converted_output_folder=layout.converted.root,
        normals_method=NormalsMethod.NEIGHBOURS,
        normals_neighbours=12,
        mesh_resolution=0.25,
        splats=True,
        splat_threshold=0.05,
        eth3d_splat_radius=0.05,
    )
    outputs = run_occlusion_mesh(step_context("occlusion_mesh", options, layout))
    for path in outputs:
        assert path.exists(), path
    fused = workspace.dense / "fused.ply"
    assert len(read_vis(Path(f"{fused}.vis"))) > 1000
    assert len(read_mesh(workspace.occlusion_mesh)) > 1000
    assert len(read_mesh(workspace.splats)) > 0
    # the "dense" cloud is the lidar's own points: nothing for reconstruction splats to add
    assert len(read_mesh(workspace.reconstruction_splats)) == 0

    run_ground_truth(step_context("ground_truth", options, layout))
    for i, (camera, pose) in enumerate(scene.cameras, start=1):
        name = f"demo_{i:05d}.jpg.gz"
        depth = read_depth_map(raw.video_depth("demo") / name, camera.width, camera.height)
        occlusion = read_depth_map(
            raw.video_occlusion_depth("demo") / name, camera.width, camera.height
        )
        true_depth, _ = render_truth(scene, camera, pose)
        has = np.isfinite(depth)
        assert has.mean() > 0.05
        with np.errstate(invalid="ignore"):
            relative = np.abs(depth[has] - true_depth[has]) / true_depth[has]
        assert (relative < 0.05).mean() > 0.98
        assert np.isfinite(occlusion).mean() > 0.3
