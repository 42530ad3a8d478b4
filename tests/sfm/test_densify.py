from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from rdc.gt.vis import read_vis
from rdc.layout import Layout
from rdc.lidar.io import read_ply
from rdc.options import PipelineOptions
from rdc.sfm.densify import run_densification, sparse_cloud
from rdc.sfm.models import write_model
from rdc.steps import Context


def test_sparse_cloud_with_visibility_and_normals_towards_the_cameras(tmp_path: Path) -> None:
    rec = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_frames_per_rig=8, num_points3D=200)
    )
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    write_model(rec, layout.workspace.georef_full)
    outputs = run_densification(Context(PipelineOptions(), layout))
    cloud = read_ply(outputs[0])
    visibility = read_vis(outputs[1], expected_points=len(cloud.xyz))
    assert len(cloud.xyz) == rec.num_points3D()
    registered = sorted(rec.reg_image_ids())
    expected, _ = sparse_cloud(rec)
    np.testing.assert_allclose(cloud.xyz, expected.xyz, atol=1e-5)
    for n, point in enumerate(rec.points3D.values()):
        seen = visibility.image_indices[visibility.offsets[n] : visibility.offsets[n + 1]]
        assert sorted(registered[i] for i in seen) == sorted(
            {e.image_id for e in point.track.elements}
        )
        centre = np.mean([rec.images[registered[i]].projection_center() for i in seen], axis=0)
        assert np.dot(cloud.normals[n], centre - point.xyz) > 0
