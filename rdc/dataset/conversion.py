"""Step 11's work: convert every video with ground truth, then write the evaluation list
(`convert_workspace`; the step's function is `rdc.dataset.step.run_conversion`).

How the videos are found (`find_conversion_units`): every `<WxH>/<stem>/final` model
under `Raw_output/models` (the clone of the video reconstructions), or else under
`Workspace/Video_reconstructions`, whose ground truth `Raw_output/ground_truth_depth/<stem>`
exists (videos without it, e.g. `no_groundtruth`, are skipped with a message). For each:

- frames: `Raw_output/COLMAP_img_root` when it holds the video's folder, else the
  workspace's image root; metadata: that video folder's `metadata.csv`;
- interpolated frames: `interpolated_frames.txt` beside the final model;
- occlusion depth: `Raw_output/occlusion_depth/<stem>` when present;
- scale: `Workspace/matrix_thorough.txt` when present (else poses keep the model's unit);
- outputs: `Converted_output/dataset/<WxH>/<stem>/` and
  `Converted_output/visualization/<WxH>/<stem>.mp4`.

With `--gt_images`, each `Raw_output/models/Individual_pictures/<folder>/final` with
ground truth in `Raw_output/ground_truth_depth/<folder>` is converted like a video
(no metadata: its frames are the model's images), with one PNG per picture in
`Converted_output/visualization/individual_pictures/<folder>/`.

Each video is one resume unit. Images and depth maps are downscaled by the run's
`--downscale` (default 4, as the original's pipeline code and its guide; recorded in the
step's marker and in each video's unit, so that a change converts again); the evaluation
list uses `EvaluationListOptions`' defaults.

`picture_localization.py`'s step 5 converts the new pictures' folders alone
(`convert_picture_folders`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rdc.dataset.convert import ConversionOptions, VideoSources, convert_video
from rdc.dataset.evaluation_list import EvaluationListOptions, construct_evaluation_metadata
from rdc.errors import RdcError
from rdc.layout import INDIVIDUAL_PICTURES, Layout
from rdc.options import default_of
from rdc.video_status import read_not_localized

if TYPE_CHECKING:
    from rdc.markers import UnitTracker
    from rdc.step_options import ConversionStepOptions

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConversionUnit:
    """One video (or picture folder) to convert, and where its outputs go."""

    key: str
    """`<WxH>/<stem>` or `Individual_pictures/<folder>`: the resume unit's name."""
    sources: VideoSources
    dataset_folder: Path
    visualization: Path
    video: bool
    """True: the visualization is an mp4; False: a folder of PNGs."""


def _subfolders(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []


def _video_units(layout: Layout, registration: Path | None) -> list[ConversionUnit]:
    raw, workspace, converted = layout.raw, layout.workspace, layout.converted
    keys: dict[tuple[str, str], None] = {}
    for root in (raw.models, workspace.video_reconstructions):
        for resolution_dir in _subfolders(root):
            if resolution_dir.name == INDIVIDUAL_PICTURES:
                continue
            for stem_dir in _subfolders(resolution_dir):
                keys[(resolution_dir.name, stem_dir.name)] = None
    not_localized = read_not_localized(workspace.videos_not_localized)
    units = []
    for resolution, stem in keys:
        if f"{resolution}/{stem}" in not_localized:
            logger.info("%s/%s: not localized (step 6), not converted", resolution, stem)
            continue
        final = raw.video_models(resolution, stem).final_model
        models = raw.video_models(resolution, stem)
        if not final.is_dir():
            models = workspace.video_workspace(resolution, stem)
            final = models.final_model
        if not final.is_dir():
            continue
        depth = raw.video_depth(stem)
        if not depth.is_dir():
            logger.warning("%s/%s: no ground truth in %s, not converted", resolution, stem, depth)
            continue
        frames = raw.video_folder(resolution, stem)
        images_root = raw.colmap_img_root
        if not frames.root.is_dir():
            frames = workspace.video_folder(resolution, stem)
            images_root = workspace.colmap_img_root
        metadata = frames.metadata if frames.metadata.is_file() else None
        if metadata is None:
            logger.warning("%s/%s: no metadata.csv, frames taken from the model", resolution, stem)
        interpolated = models.interpolated_frames
        occlusion = raw.video_occlusion_depth(stem)
        units.append(
            ConversionUnit(
                key=f"{resolution}/{stem}",
                sources=VideoSources(
                    final_model=final,
                    depth_dir=depth,
                    images_root=images_root,
                    metadata_path=metadata,
                    occlusion_dir=occlusion if occlusion.is_dir() else None,
                    interpolated_frames_list=interpolated if interpolated.is_file() else None,
                    registration_matrix=registration,
                ),
                dataset_folder=converted.video_dataset(resolution, stem),
                visualization=converted.video_visualization(resolution, stem),
                video=True,
            )
        )
    return units


def picture_units(
    layout: Layout, registration: Path | None, folders: Collection[str] | None = None
) -> list[ConversionUnit]:
    """The picture folders (`Raw_output/models/Individual_pictures/<folder>/final` with
    ground truth) to convert; only `folders` when given."""
    raw, workspace, converted = layout.raw, layout.workspace, layout.converted
    units = []
    for folder in _subfolders(raw.models / INDIVIDUAL_PICTURES):
        if folders is not None and folder.name not in folders:
            continue
        models = raw.pictures_models(folder.name)
        depth = raw.video_depth(folder.name)
        if not models.final_model.is_dir() or not depth.is_dir():
            continue
        in_raw = (raw.colmap_img_root / INDIVIDUAL_PICTURES).is_dir()
        occlusion = raw.video_occlusion_depth(folder.name)
        units.append(
            ConversionUnit(
                key=f"{INDIVIDUAL_PICTURES}/{folder.name}",
                sources=VideoSources(
                    final_model=models.final_model,
                    depth_dir=depth,
                    images_root=raw.colmap_img_root if in_raw else workspace.colmap_img_root,
                    occlusion_dir=occlusion if occlusion.is_dir() else None,
                    registration_matrix=registration,
                ),
                dataset_folder=converted.pictures_dataset(folder.name),
                visualization=converted.pictures_visualization(folder.name),
                video=False,
            )
        )
    return units


def registration_matrix(layout: Layout) -> Path | None:
    """`matrix_thorough.txt` when it is there (it makes the poses metric), else None."""
    matrix = layout.workspace.matrix_thorough
    if not matrix.is_file():
        logger.warning("no registration matrix at %s: poses keep the model's scale", matrix)
        return None
    return matrix


def find_conversion_units(layout: Layout, *, pictures: bool = False) -> list[ConversionUnit]:
    """The videos (and with `pictures`, picture folders) step 11 converts; see the docstring."""
    registration = registration_matrix(layout)
    units = _video_units(layout, registration)
    if pictures:
        units += picture_units(layout, registration)
    return units


def convert_unit(
    unit: ConversionUnit, threads: int | None = None, downscale: int = default_of("downscale")
) -> None:
    """Convert one video or picture folder as step 11 does (shrunk by `downscale`)."""
    logger.info("converting %s", unit.key)
    convert_video(
        unit.sources,
        unit.dataset_folder,
        unit.visualization,
        ConversionOptions(
            downscale=downscale, threads=threads or os.cpu_count() or 1, video=unit.video
        ),
    )


def convert_unit_task(argument: tuple[ConversionUnit, int | None, int]) -> None:
    """`convert_unit` as a unit of work (`rdc.cluster`): one video's dataset folder and
    visualization, each written atomically. Memory: one frame's image and depth map at a
    time per thread (and the video's poses)."""
    unit, threads, downscale = argument
    convert_unit(unit, threads, downscale)


def convert_workspace(
    layout: Layout, options: ConversionStepOptions, tracker: UnitTracker | None = None
) -> list[Path]:
    """Step 11: convert every unit (`tracker` skips and records those done, one per video),
    on `--workers`/`--scheduler`'s cluster or in this process, then the evaluation list. A
    video that fails leaves the others converted and the step fails naming it (and its
    worker)."""
    from rdc.cluster import executor_for, unit_threads

    units = find_conversion_units(layout, pictures=options.gt_images)
    if not units:
        raise RdcError(
            "no video with ground truth to convert",
            path=layout.raw.ground_truth_depth,
            fix="create the ground truth first (step 10)",
        )
    extra = {"downscale": options.downscale}
    executor = executor_for(options.workers, options.scheduler)
    threads = unit_threads(executor)
    outputs: list[Path] = []
    todo: list[ConversionUnit] = []
    for unit in units:
        outputs += [unit.dataset_folder, unit.visualization]
        if tracker is not None and tracker.is_done(unit.key, extra_options=extra):
            continue
        todo.append(unit)
    outcomes = executor.map(
        convert_unit_task,
        [(unit.key, (unit, threads, options.downscale)) for unit in todo],
        desc="converting videos",
        unit="video",
    )
    failed = []
    for unit, outcome in zip(todo, outcomes, strict=True):
        if not outcome.ok:
            failed.append(outcome.describe_failure())
        elif tracker is not None:
            tracker.mark_done(
                unit.key,
                outputs=[unit.dataset_folder, unit.visualization],
                extra_options=extra,
                started=outcome.started,
            )
    if failed:
        raise RdcError(
            "conversion failed: " + "; ".join(failed),
            fix="see the log; --resume_work redoes only the videos that failed",
        )
    outputs += construct_evaluation_metadata(layout.converted.dataset, EvaluationListOptions())
    return outputs


def convert_picture_folders(
    layout: Layout, folders: Collection[str], downscale: int = default_of("downscale")
) -> list[Path]:
    """`picture_localization.py`'s step 5: the picture folders `folders` (those of the new
    pictures) converted as step 11 converts pictures (shrunk by `downscale`), in this
    process; the evaluation list is left as it is."""
    units = picture_units(layout, registration_matrix(layout), folders)
    missing = set(folders) - {unit.sources.final_model.parent.name for unit in units}
    if missing:
        raise RdcError(
            f"no model or no ground truth for the new pictures of {', '.join(sorted(missing))}",
            path=layout.raw.ground_truth_depth,
            fix="run step 4 (ground truth) again",
        )
    outputs: list[Path] = []
    for unit in units:
        convert_unit(unit, downscale=downscale)
        outputs += [unit.dataset_folder, unit.visualization]
    return outputs
