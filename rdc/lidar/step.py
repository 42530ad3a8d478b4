"""Step 1 of the pipeline: `Input/Lidar` -> `Workspace/Lidar` PLY files, centroid, `lidar.mlp`.

A thin adapter between the step runner (`rdc.steps`) and `rdc.lidar.prepare`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rdc.lidar.pcl_util import CLOUD_SOR, check_programs
from rdc.lidar.prepare import PrepareOptions, find_lidar_inputs, prepare_lidar

if TYPE_CHECKING:
    from rdc.step_options import LidarStepOptions
    from rdc.steps import Context


def run(context: Context[LidarStepOptions]) -> list[Path]:
    """Prepare every cloud of the input's `Lidar` folder; return the main paths written."""
    options = context.options
    layout = context.layout
    if options.pcl_util is not None and options.SOR is not None:
        check_programs(options.pcl_util, CLOUD_SOR)  # before any work
    sor = None
    if options.SOR is not None:
        k, std = options.SOR
        sor = (int(k), float(std))
    prepared = prepare_lidar(
        find_lidar_inputs(layout.input.lidar),
        layout.workspace.lidar,
        layout.workspace.lidar_mlp,
        options=PrepareOptions(
            system=options.system,
            sor=sor,
            pointcloud_resolution_m=options.pointcloud_resolution,
            pcl_util=options.pcl_util,
        ),
    )
    return [
        prepared.mlp_path,
        prepared.converted.centroid_path,
        *prepared.converted.ply_paths,
        *prepared.cleaned,
    ]
