"""Pipeline steps 2 (pictures) and 3 (videos): `run_pictures(ctx)` and `run_videos(ctx)`."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from rdc.database import ImageRow, write_rows
from rdc.fsutil import atomic_path
from rdc.media.centroid import first_valid, workspace_centroid
from rdc.media.gps import check_system
from rdc.media.lists import georef_lines, list_text
from rdc.media.pictures import (
    check_enough_pictures,
    copy_pictures,
    folder_cameras,
    gps_positions,
    pictures_table,
    write_skipped_list,
)
from rdc.media.sky import generate_sky_masks
from rdc.media.videos import VideoOptions, videos_to_colmap
from rdc.step_options import PicturesStepOptions, VideosStepOptions
from rdc.steps import Context

logger = logging.getLogger(__name__)


def run_pictures(ctx: Context[PicturesStepOptions]) -> list[Path]:
    """Step 2: pictures into the image root, their cameras and rows in a new
    `scan_thorough.db`, their GPS in `georef.txt` and `pictures_metadata.csv`, sky masks.

    Pictures that cannot be decoded are skipped with a warning and listed in
    `unreadable_pictures.txt` (the summary counts them); the step stops only when they
    leave fewer than 2 images and no video."""
    options, workspace, source = ctx.options, ctx.layout.workspace, ctx.layout.input
    check_system(options.system)
    with ExitStack() as stack:
        folder = stack.enter_context(atomic_path(workspace.individual_pictures))
        folder.mkdir()
        pictures, skipped = copy_pictures(
            source.pictures, folder, pic_ext=options.pic_ext, raw_ext=options.raw_ext
        )
        check_enough_pictures(
            pictures, skipped, other_images=_has_videos(source.videos, options.vid_ext)
        )
        cameras, _ = folder_cameras(pictures, options.generic_model)
        xyz = gps_positions(pictures, options.system)
        centroid = workspace_centroid(workspace, first_valid(xyz))
        camera_ids = {name: i + 1 for i, name in enumerate(sorted(cameras))}
        table = pictures_table(pictures, cameras, xyz, centroid, camera_ids)

        database = stack.enter_context(atomic_path(workspace.thorough_db))
        positions = table[["x", "y", "z"]].to_numpy(dtype=np.float64)
        rows = [
            ImageRow(int(i), str(name), int(c), tuple(p) if np.isfinite(p).all() else None)
            for i, name, c, p in zip(
                table["db_id"], table["image_path"], table["camera_id"], positions, strict=True
            )
        ]
        write_rows(database, {camera_ids[k]: v for k, v in cameras.items()}, rows)

        georef = stack.enter_context(atomic_path(workspace.georef_txt))
        georef.write_text(list_text(georef_lines(table["image_path"].tolist(), positions)))
        listing = stack.enter_context(atomic_path(workspace.pictures_metadata))
        table.to_csv(listing, index=False, float_format="%.10g")
    logger.info(
        "%d pictures in %d cameras, %d georeferenced",
        len(pictures),
        len(cameras),
        int(table["location_valid"].sum()),
    )
    images = [workspace.colmap_img_root / name for name in table["image_path"]]
    generate_sky_masks(images, workspace.colmap_img_root, workspace.masks, overwrite=True)
    listed = write_skipped_list(workspace.unreadable_pictures, skipped)
    return [
        workspace.individual_pictures,
        workspace.thorough_db,
        workspace.georef_txt,
        workspace.pictures_metadata,
        *([listed] if listed is not None else []),
    ]


def _has_videos(folder: Path, vid_ext: Sequence[str]) -> bool:
    """Whether `folder` holds a video (whose frames join the pictures in step 4)."""
    wanted = {e.lower() for e in vid_ext}
    return folder.is_dir() and any(
        p.suffix.lower() in wanted and p.is_file() for p in folder.rglob("*")
    )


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
