"""`picture_localization.py`, step 4's work: the ground truth of the new pictures.

Per folder of new pictures registered in `Thorough/georef_full` (its leaf folder's name,
`rdc.gt.depth.picture_folder`): a model of its pictures added by this and earlier runs,
`Raw_output/models/Individual_pictures/<folder>/final`; their images copied to
`Raw_output/COLMAP_img_root`; depth and occlusion depth of the new ones (and of earlier
ones without) in `Raw_output/ground_truth_depth/<folder>/`, `occlusion_depth/<folder>/`,
as step 10 makes them with `--gt_images`. The step's function is
`rdc.gt.step.run_new_pictures_ground_truth`.
"""

from __future__ import annotations

import logging
import shutil
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING

from rdc.errors import RdcError
from rdc.formats.colmap_model import (
    images_by_name,
    model_format,
    poses_only_model,
    read_model,
    write_model,
)
from rdc.fsutil import atomic_path
from rdc.gt.depth import metric_renderer, picture_folder, write_ground_truth
from rdc.gt.ground_truth import frame_jobs
from rdc.layout import Layout, Workspace
from rdc.sfm.new_pictures import read_new_pictures

if TYPE_CHECKING:
    from rdc.step_options import PicturesGroundTruthStepOptions

logger = logging.getLogger(__name__)


def registered_new_pictures(workspace: Workspace) -> dict[str, list[str]]:
    """The new pictures registered in `georef_full`, by output folder."""
    new = read_new_pictures(workspace)
    rec = read_model(workspace.georef_full)
    by_name = images_by_name(rec)
    grouped: dict[str, list[str]] = defaultdict(list)
    for name in new:
        if name in by_name and rec.images[by_name[name]].has_pose:
            grouped[picture_folder(name)].append(name)
    if not grouped:
        raise RdcError(
            f"none of the {len(new)} new pictures is registered in the full model",
            path=workspace.georef_full,
            fix="run step 2 (registration) again, e.g. with --map_new_images",
        )
    return dict(grouped)


def _copy_image(source: Path, target: Path) -> None:
    if target.is_file() and target.stat().st_size == source.stat().st_size:
        return
    with atomic_path(target) as tmp:
        shutil.copy2(source, tmp)


def new_pictures_ground_truth(
    layout: Layout, options: PicturesGroundTruthStepOptions
) -> list[Path]:
    """The new pictures' models, images and ground truth (module docstring); the paths
    written."""
    workspace, raw = layout.workspace, layout.raw
    grouped = registered_new_pictures(workspace)
    rec = read_model(workspace.georef_full)
    by_name = images_by_name(rec)
    renderer, scale = metric_renderer(workspace, options)
    outputs: list[Path] = []
    for folder, new in sorted(grouped.items()):
        models = raw.pictures_models(folder)
        earlier: list[str] = []
        if model_format(models.final_model) is not None:
            earlier = [n for n in images_by_name(read_model(models.final_model)) if n in by_name]
        names = sorted(set(earlier) | set(new))
        final = poses_only_model(rec, [by_name[n] for n in names])
        for name in new:
            _copy_image(workspace.colmap_img_root / name, raw.colmap_img_root / name)
        write_model(final, models.final_model, "txt")
        depth_dir = raw.video_depth(folder)
        todo = set(new) | {n for n in earlier if not (depth_dir / f"{Path(n).name}.gz").is_file()}
        jobs = frame_jobs(
            final, options.output_rescale, options.output_width, include=todo.__contains__
        )
        logger.info("%s: ground truth of %d pictures", folder, len(jobs))
        outputs += [
            models.final_model,
            *write_ground_truth(
                layout, folder, jobs, renderer, scale, inspect=options.inspect_dataset
            ),
        ]
    return outputs
