"""The media's steps: adapters between the step runner (`rdc.steps`) and `rdc.media`.

Each takes the step's `Context` and calls the library with the input's and the workspace's
paths and the step's options:

- step 2, `run_pictures`: the pictures into the image root and a new database, their GPS,
  sky masks (`rdc.media.pictures.prepare_pictures`);
- step 3, `run_videos`: the videos' frames and metadata, those for the thorough scan
  selected (`rdc.media.videos.videos_to_colmap`).

`picture_localization.py`'s step 1, the new pictures' preparation
(`rdc.media.new_pictures.add_new_pictures`), is `rdc.sfm.step`'s `run_new_pictures`: it
extracts their features with the photogrammetry's backend, which this floor does not know.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rdc.media.centroid import workspace_centroid
from rdc.media.pictures import prepare_pictures
from rdc.media.videos import videos_to_colmap
from rdc.step_options import PicturesStepOptions, VideosStepOptions
from rdc.steps import Context


def run_pictures(ctx: Context[PicturesStepOptions]) -> list[Path]:
    """Step 2 (`rdc.media.pictures.prepare_pictures`)."""
    source = ctx.layout.input
    return prepare_pictures(source.pictures, source.videos, ctx.layout.workspace, ctx.options)


def run_videos(ctx: Context[VideosStepOptions]) -> list[Path]:
    """Step 3: `videos_to_colmap` on `Input/Videos` into the workspace (with
    `--add_new_videos`, only the videos not there yet are added); each video's frames
    and sky masks a unit of work on `--workers`/`--scheduler`'s cluster, or in this
    process. Every video's metadata goes to the workspace's `full_metadata` (`--full_metadata`
    where given)."""
    from rdc.cluster import executor_for

    workspace, source = ctx.layout.workspace, ctx.layout.input
    options = dataclasses.replace(ctx.options, full_metadata=workspace.full_metadata)
    result = videos_to_colmap(
        source.videos,
        workspace.colmap_img_root,
        workspace.thorough_db,
        options,
        lambda first: workspace_centroid(workspace, first),
        no_groundtruth=source.no_groundtruth,
        add_new=options.add_new_videos,
        executor=executor_for(options.workers, options.scheduler),
        mask_root=workspace.masks,
    )
    return result.outputs
