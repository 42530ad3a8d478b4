"""The media's steps: adapters between the step runner (`rdc.steps`) and `rdc.media`.

Each takes the step's `Context` and calls the library with the input's and the workspace's
paths and the step's options:

- step 2, `run_pictures`: the pictures into the image root and a new database, their GPS,
  sky masks (`rdc.media.pictures.prepare_pictures`);
- step 3, `run_videos`: the videos' frames and metadata, those for the thorough scan
  selected (`rdc.media.videos.videos_to_colmap`);
- `picture_localization.py`'s step 1, `run_new_pictures`: the input's new pictures into
  the finished workspace (`rdc.media.new_pictures.add_new_pictures`).
"""

from __future__ import annotations

from pathlib import Path

from rdc.media.centroid import workspace_centroid
from rdc.media.new_pictures import add_new_pictures
from rdc.media.pictures import prepare_pictures
from rdc.media.videos import VideoOptions, videos_to_colmap
from rdc.step_options import NewPicturesStepOptions, PicturesStepOptions, VideosStepOptions
from rdc.steps import Context


def run_pictures(ctx: Context[PicturesStepOptions]) -> list[Path]:
    """Step 2 (`rdc.media.pictures.prepare_pictures`)."""
    source = ctx.layout.input
    return prepare_pictures(source.pictures, source.videos, ctx.layout.workspace, ctx.options)


def video_options_of(ctx: Context[VideosStepOptions]) -> VideoOptions:
    """The step-3 options of a pipeline run."""
    o = ctx.options
    workspace = ctx.layout.workspace
    return VideoOptions(
        system=o.system,
        total_frames=o.total_frames,
        orientation_weight=o.orientation_weight,
        resolution_weight=o.resolution_weight,
        lowfps=float(o.lowfps),
        max_sequence_length=o.max_sequence_length,
        num_neighbours=o.num_neighbours,
        include_lowfps_thorough=o.include_lowfps_thorough,
        generic_model=o.generic_model,
        save_space=o.save_space,
        vid_ext=tuple(o.vid_ext),
        pic_ext=tuple(o.pic_ext),
        nw=o.nw,
        metadata_source=str(o.metadata_source),
        ffmpeg=o.ffmpeg,
        full_metadata=ctx.layout.workspace.full_metadata,
        mask_root=workspace.masks,
    )


def run_videos(ctx: Context[VideosStepOptions]) -> list[Path]:
    """Step 3: `videos_to_colmap` on `Input/Videos` into the workspace (with
    `--add_new_videos`, only the videos not there yet are added); each video's frames
    and sky masks a unit of work on `--workers`/`--scheduler`'s cluster, or in this
    process."""
    from rdc.cluster import executor_for

    workspace, source = ctx.layout.workspace, ctx.layout.input
    result = videos_to_colmap(
        source.videos,
        workspace.colmap_img_root,
        workspace.thorough_db,
        video_options_of(ctx),
        lambda first: workspace_centroid(workspace, first),
        no_groundtruth=source.no_groundtruth,
        add_new=ctx.options.add_new_videos,
        executor=executor_for(ctx.options.workers, ctx.options.scheduler),
    )
    return result.outputs


def run_new_pictures(ctx: Context[NewPicturesStepOptions]) -> list[Path]:
    """`picture_localization.py`'s step 1 (`rdc.media.new_pictures`)."""
    return add_new_pictures(ctx.layout.workspace, ctx.layout.input.pictures, ctx.options)
