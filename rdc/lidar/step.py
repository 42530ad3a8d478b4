"""The lidar's steps: adapters between the step runner (`rdc.steps`) and `rdc.lidar`.

Each takes the step's `Context` and calls the library with the workspace's paths and the
step's options:

- step 1, `run_lidar_preparation`: `Input/Lidar` -> `Workspace/Lidar` PLY files, centroid,
  `lidar.mlp` (`rdc.lidar.prepare`);
- step 8 of `main_pipeline_no_lidar.py`, `run_reconstruction_cloud`: the reconstruction's
  own cloud, cleaned, in place of the lidar (`rdc.lidar.from_reconstruction`).

Step 8 of `main_pipeline.py`, the registration onto the lidar, is `rdc.gt.step`'s
`run_lidar_registration`: its `--inspect_dataset` renders the ground truth's inspection
images, which this floor does not know (the work itself is `rdc.lidar.registration`'s).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rdc.lidar.from_reconstruction import (
    check_georegistration,
    log_scale,
    prepare_reconstruction_cloud,
)
from rdc.lidar.pcl_util import CLOUD_SOR, POINT_CLOUD_SUBSAMPLER, check_programs
from rdc.lidar.prepare import find_lidar_inputs, prepare_lidar

if TYPE_CHECKING:
    from rdc.step_options import (
        LidarStepOptions,
        ReconstructionCloudStepOptions,
    )
    from rdc.steps import Context


def run_lidar_preparation(context: Context[LidarStepOptions]) -> list[Path]:
    """Step 1: prepare every cloud of the input's `Lidar` folder; return the main paths
    written."""
    options = context.options
    layout = context.layout
    if options.pcl_util is not None:  # before any work
        needed = [CLOUD_SOR] if options.SOR is not None else []
        if options.pointcloud_resolution is not None:
            needed.append(POINT_CLOUD_SUBSAMPLER)
        check_programs(options.pcl_util, *needed)
    sor = None
    if options.SOR is not None:
        k, std = options.SOR
        sor = (int(k), float(std))
    prepared = prepare_lidar(
        find_lidar_inputs(layout.input.lidar),
        layout.workspace.lidar,
        layout.workspace.lidar_mlp,
        system=options.system,
        sor=sor,
        pointcloud_resolution=options.pointcloud_resolution,
        pcl_util=options.pcl_util,
    )
    return [
        prepared.mlp_path,
        prepared.converted.centroid_path,
        *prepared.converted.ply_paths,
        *prepared.cleaned,
    ]


def run_reconstruction_cloud(ctx: Context[ReconstructionCloudStepOptions]) -> list[Path]:
    """Step 8 without lidar (`rdc.lidar.from_reconstruction`): clean the reconstruction's
    cloud, identity registration."""
    workspace = ctx.layout.workspace
    prepared = prepare_reconstruction_cloud(
        workspace.georef_dense_ply,
        workspace.reconstruction_cloud,
        workspace.aligned_mlp,
        workspace.matrix_thorough,
        ctx.options.SOR,
    )
    log_scale(check_georegistration(workspace))
    return prepared.outputs
