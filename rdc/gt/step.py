"""The ground truth's steps: adapters between the step runner (`rdc.steps`) and `rdc.gt`.

Each takes the step's `Context` and calls the library with the workspace's paths and the
step's options:

- step 8, `run_lidar_registration`: the reconstruction registered onto the lidar,
  `matrix_thorough.txt` and `aligned.mlp` (`rdc.lidar.registration`), here and not in
  `rdc.lidar.step` because its `--inspect_dataset` renders the ground truth's inspection
  images (`rdc.gt.inspection`);
- step 9, `run_occlusion_mesh`: the lidar's normals and visibility, the occlusion mesh and
  the splats (`rdc.gt.occluders.occlusion_mesh`, its substeps there);
- step 10, `run_ground_truth`: depth and occlusion depth of every video (and with
  `--gt_images` picture folder), a unit per video (`rdc.gt.depth.ground_truth`);
- `picture_localization.py`'s step 3, `run_new_pictures_occlusion_mesh`: with
  `--rebuild_occlusion_mesh`, steps 7 and 9 again on the extended `georef_full`;
- its step 4, `run_new_pictures_ground_truth`: the new pictures' ground truth
  (`rdc.gt.new_pictures`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from rdc.gt.depth import ground_truth
from rdc.gt.ground_truth import ground_truth_settings
from rdc.gt.new_pictures import new_pictures_ground_truth
from rdc.gt.occluders import occluders, occlusion_mesh
from rdc.lidar.registration import register_reconstruction
from rdc.sfm.densify import densify, mvs_settings

if TYPE_CHECKING:
    from rdc.step_options import (
        GroundTruthStepOptions,
        OcclusionStepOptions,
        PicturesGroundTruthStepOptions,
        RebuildStepOptions,
        RegistrationStepOptions,
    )
    from rdc.steps import Context

logger = logging.getLogger(__name__)


def run_lidar_registration(ctx: Context[RegistrationStepOptions]) -> list[Path]:
    """Step 8 (`rdc.lidar.registration`); with `--inspect_dataset`, its inspection images."""
    opts, layout = ctx.options, ctx.layout
    outputs = register_reconstruction(layout.workspace, opts)
    if opts.inspect_dataset:
        from rdc.gt.inspection import inspect_registration

        settings = ground_truth_settings(opts.max_occlusion_depth, opts.eth3d_splat_radius)
        inspect_registration(layout, settings)
    return outputs


def run_occlusion_mesh(ctx: Context[OcclusionStepOptions]) -> list[Path]:
    """Step 9 (`rdc.gt.occluders`); with `--inspect_dataset`, its inspection images."""
    opts, layout = ctx.options, ctx.layout
    outputs = occlusion_mesh(layout.workspace, opts)
    if opts.inspect_dataset:
        from rdc.gt.inspection import inspect_occlusion_mesh

        meshes = occluders(
            layout.workspace, splats=opts.splats, reconstruction_splats=opts.reconstruction_splats
        )
        settings = ground_truth_settings(opts.max_occlusion_depth, opts.eth3d_splat_radius)
        inspect_occlusion_mesh(layout, meshes, settings)
    return outputs


def run_ground_truth(ctx: Context[GroundTruthStepOptions]) -> list[Path]:
    """Step 10 (`rdc.gt.depth`), a unit (resumable) per video and picture folder."""
    return ground_truth(ctx.layout, ctx.options, ctx.units())


def run_new_pictures_occlusion_mesh(ctx: Context[RebuildStepOptions]) -> list[Path]:
    """`picture_localization.py`'s step 3: with `--rebuild_occlusion_mesh`, the main
    pipeline's steps 7 (`rdc.sfm.densify`) and 9 on the extended `georef_full`."""
    options, workspace = ctx.options, ctx.layout.workspace
    if not options.rebuild_occlusion_mesh:
        logger.info("occlusion mesh kept as it is (no --rebuild_occlusion_mesh)")
        return []
    depth_range = (options.stereo_min_depth, options.stereo_max_depth)
    cloud = densify(
        workspace,
        options.colmap,
        depth_range,
        method=options.dense_method,
        mvs=mvs_settings(options),
    )
    return [*cloud, *occlusion_mesh(workspace, options)]


def run_new_pictures_ground_truth(ctx: Context[PicturesGroundTruthStepOptions]) -> list[Path]:
    """`picture_localization.py`'s step 4 (`rdc.gt.new_pictures`)."""
    return new_pictures_ground_truth(ctx.layout, ctx.options)
