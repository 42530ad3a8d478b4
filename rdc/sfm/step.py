"""The photogrammetry's steps: adapters between the step runner (`rdc.steps`) and `rdc.sfm`.

Each takes the step's `Context` and calls the library with the workspace's paths and the
step's options:

- step 4, `run_thorough_photogrammetry`: the thorough model of the pictures and the
  videos' sampled frames (`rdc.sfm.thorough.thorough_photogrammetry`);
- step 5, `run_georegistration`: that model aligned onto the GPS
  (`rdc.sfm.thorough.georegister_thorough`);
- step 6, `run_video_localization`: every video's frames localized in it, a unit per
  video (`rdc.sfm.localization.localize_videos`);
- step 7, `run_densification`: the reconstruction's cloud that places the lidar
  (`rdc.sfm.densify.densify`); `main_pipeline_no_lidar.py`'s step 7,
  `run_no_lidar_densification`: the same cloud, which will be the ground truth;
- `picture_localization.py`'s step 1, `run_new_pictures`: the input's new pictures into
  the finished workspace (`rdc.media.new_pictures.add_new_pictures`), their features
  extracted by `--colmap`'s backend;
- its step 2, `run_new_pictures_registration`: the new pictures
  registered in the georeferenced model (`rdc.sfm.new_pictures.register_new_pictures`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rdc.media.new_pictures import add_new_pictures
from rdc.sfm.backend import ExtractionOptions
from rdc.sfm.densify import densify, mvs_settings
from rdc.sfm.localization import localize_videos
from rdc.sfm.new_pictures import read_new_pictures, register_new_pictures
from rdc.sfm.quality import gate_of
from rdc.sfm.thorough import backend_for, georegister_thorough, thorough_photogrammetry

if TYPE_CHECKING:
    from rdc.step_options import (
        DensificationStepOptions,
        GeoregistrationStepOptions,
        LocalizationStepOptions,
        NewPicturesRegistrationStepOptions,
        NewPicturesStepOptions,
        ThoroughStepOptions,
    )
    from rdc.steps import Context


def run_thorough_photogrammetry(ctx: Context[ThoroughStepOptions]) -> list[Path]:
    """Step 4 (`rdc.sfm.thorough`)."""
    return [thorough_photogrammetry(ctx.layout.workspace, ctx.options)]


def run_georegistration(ctx: Context[GeoregistrationStepOptions]) -> list[Path]:
    """Step 5 (`rdc.sfm.thorough`)."""
    return georegister_thorough(ctx.layout.workspace, gate_of(ctx.options))


def run_video_localization(ctx: Context[LocalizationStepOptions]) -> list[Path]:
    """Step 6 (`rdc.sfm.localization`), a unit (resumable) per video."""
    return localize_videos(ctx.layout.workspace, ctx.layout.raw, ctx.options, ctx.units())


def run_densification(ctx: Context[DensificationStepOptions]) -> list[Path]:
    """Step 7 of `main_pipeline.py` (`rdc.sfm.densify`): the cloud that places the lidar."""
    return _densify(ctx, ground_truth=False)


def run_no_lidar_densification(ctx: Context[DensificationStepOptions]) -> list[Path]:
    """Step 7 of `main_pipeline_no_lidar.py`: the cloud that will be the ground truth
    (`--dense_fusion_stride` and the other settings of `mvs_settings(ground_truth=True)`)."""
    return _densify(ctx, ground_truth=True)


def _densify(ctx: Context[DensificationStepOptions], *, ground_truth: bool) -> list[Path]:
    options = ctx.options
    return densify(
        ctx.layout.workspace,
        options.colmap,
        (options.stereo_min_depth, options.stereo_max_depth),
        method=options.dense_method,
        mvs=mvs_settings(options, ground_truth=ground_truth),
    )


def run_new_pictures(ctx: Context[NewPicturesStepOptions]) -> list[Path]:
    """`picture_localization.py`'s step 1 (`rdc.media.new_pictures`), the features by
    `--colmap`'s backend (pycolmap without it) with `--generic_model`'s cameras."""
    options, workspace = ctx.options, ctx.layout.workspace
    extraction = ExtractionOptions(
        camera_model=options.generic_model,
        mask_root=workspace.masks,
        more_features=options.more_sift_features,
    )
    backend = backend_for(options.colmap)

    def extract(database: Path, image_root: Path, names: list[str]) -> None:
        backend.extract_features(database, image_root, names, extraction)

    return add_new_pictures(workspace, ctx.layout.input.pictures, options, extract)


def run_new_pictures_registration(
    ctx: Context[NewPicturesRegistrationStepOptions],
) -> list[Path]:
    """`picture_localization.py`'s step 2 (`rdc.sfm.new_pictures`)."""
    workspace = ctx.layout.workspace
    register_new_pictures(
        ctx.options, workspace, backend_for(ctx.options.colmap), read_new_pictures(workspace)
    )
    return [workspace.georef_extended, workspace.georef_full]
