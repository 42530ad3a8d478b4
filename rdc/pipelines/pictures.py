"""`picture_localization.py`'s driver and its steps 3 to 5: new pictures added to a finished
workspace, with their ground truth.

The original's guide ("In case you already have constructed a dataset and you still have the
workspace"): the new pictures are localized in the thorough model and the lidar
registration already computed gives their depth. Its own steps (the `pictures` pipeline,
`rdc.pipelines.tables.PICTURE_LOCALIZATION_STEPS`), run by `StepRunner` with markers in
`Workspace/.rdc/picture_localization/` (so `--show_steps`, `--skip_step`, `--begin_step`
and `--resume_work` work as in the main pipeline):

1. new pictures preparation (`rdc.media.new_pictures`): the pictures of
   `Input/Pictures` not yet in the workspace, into the image root and the database,
   with their features;
2. their registration in the georeferenced model (`rdc.sfm.new_pictures`), merged into
   `Thorough/georef_full`, the model's frame unchanged;
3. with `--rebuild_occlusion_mesh`, the main pipeline's steps 7 and 9 again: the dense
   (without CUDA, sparse) cloud of `georef_full`, and from it the lidar's visibility,
   the occlusion mesh and the splats; useful when the new pictures see parts no
   earlier image saw (the mesh would hold them as inside the model);
4. ground truth (`rdc.gt.step`, as step 10 with `--gt_images`): per folder of new
   pictures (its leaf folder's name), a model of its pictures added by this and earlier
   runs, `Raw_output/models/Individual_pictures/<folder>/final`; their images copied to
   `Raw_output/COLMAP_img_root`; depth and occlusion depth of the new ones in
   `Raw_output/ground_truth_depth/<folder>/`, `occlusion_depth/<folder>/`;
5. conversion of those folders (`rdc.dataset.step`, as step 11 does for pictures) into
   `Converted_output/dataset/individual_pictures/<folder>/`, one visualization PNG a
   picture in `visualization/individual_pictures/<folder>/`. The evaluation list is
   left as it is (run `construct_evaluation_metadata.py` to include the pictures).

Steps 1 and 2 are in their stage packages; steps 3 to 5, which put the main pipeline's
stages together again for the new pictures, are here.
"""

from __future__ import annotations

import logging
import shutil
from collections import defaultdict
from pathlib import Path

from rdc.errors import RdcError
from rdc.fsutil import atomic_path
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.pipelines.driver import open_run, run_steps
from rdc.pipelines.tables import PICTURES
from rdc.sfm.models import images_by_name, model_format, poses_only_model, read_model, write_model
from rdc.step_options import (
    ConversionStepOptions,
    PicturesGroundTruthStepOptions,
    RebuildStepOptions,
    StepOptions,
)
from rdc.steps import Context, StepReport, StepRunner

logger = logging.getLogger(__name__)


def check_finished_workspace(layout: Layout, options: PipelineOptions) -> None:
    """The workspace holds what adding pictures needs: a finished main pipeline run."""
    workspace = layout.workspace
    fix = (
        "give --workspace the workspace of a main_pipeline.py run finished at least until "
        "step 9 (occlusion mesh), or finish that run (--resume_work)"
    )
    if not workspace.root.is_dir():
        raise RdcError("the workspace does not exist", path=workspace.root, fix=fix)
    needed = [
        (workspace.thorough_db, "database (step 2)"),
        (workspace.matrix_thorough, "lidar registration matrix (step 8)"),
        (workspace.aligned_mlp, "aligned lidar project (step 8)"),
    ]
    for path, what in needed:
        if not path.is_file():
            raise RdcError(f"the workspace is not finished: no {what}", path=path, fix=fix)
    for path, what in (
        (workspace.georef, "georeferenced model (step 5)"),
        (workspace.georef_full, "full georeferenced model (step 6)"),
    ):
        if model_format(path) is None:
            raise RdcError(f"the workspace is not finished: no {what}", path=path, fix=fix)
    if not options.rebuild_occlusion_mesh:
        meshes = [(workspace.occlusion_mesh, "occlusion mesh")]
        if options.splats:
            meshes.append(
                (
                    workspace.splats,
                    "splats (--splats, the default: --no_splats if the main pipeline ran with it)",
                )
            )
        for path, what in meshes:
            if not path.is_file():
                raise RdcError(
                    f"the workspace is not finished: no {what} (step 9)",
                    path=path,
                    fix=fix + "; or pass --rebuild_occlusion_mesh",
                )


# --------------------------------------------------------------------------- step 3


def run_rebuild(ctx: Context[RebuildStepOptions]) -> list[Path]:
    """Step 3: the main pipeline's steps 7 and 9 on the extended `georef_full`."""
    from rdc.gt.step import occlusion_mesh
    from rdc.sfm.densify import densify, mvs_settings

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


# --------------------------------------------------------------------------- step 4


def registered_new_pictures(ctx: Context[StepOptions]) -> dict[str, list[str]]:
    """The new pictures registered in `georef_full`, by output folder."""
    from rdc.gt.step import picture_folder
    from rdc.sfm.new_pictures import read_new_pictures

    workspace = ctx.layout.workspace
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


def run_ground_truth(ctx: Context[PicturesGroundTruthStepOptions]) -> list[Path]:
    """Step 4 (module docstring)."""
    from rdc.gt.ground_truth import frame_jobs
    from rdc.gt.step import metric_renderer, write_ground_truth

    options, workspace, raw = ctx.options, ctx.layout.workspace, ctx.layout.raw
    grouped = registered_new_pictures(ctx)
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
                ctx.layout, folder, jobs, renderer, scale, inspect=options.inspect_dataset
            ),
        ]
    return outputs


# --------------------------------------------------------------------------- step 5


def run_conversion(ctx: Context[ConversionStepOptions]) -> list[Path]:
    """Step 5 (module docstring)."""
    from rdc.dataset.step import convert_unit, picture_units, registration_matrix

    layout = ctx.layout
    folders = set(registered_new_pictures(ctx))
    units = picture_units(layout, registration_matrix(layout), folders)
    missing = folders - {unit.sources.final_model.parent.name for unit in units}
    if missing:
        raise RdcError(
            f"no model or no ground truth for the new pictures of {', '.join(sorted(missing))}",
            path=layout.raw.ground_truth_depth,
            fix="run step 4 (ground truth) again",
        )
    outputs: list[Path] = []
    for unit in units:
        convert_unit(unit)
        outputs += [unit.dataset_folder, unit.visualization]
    return outputs


# --------------------------------------------------------------------------- the script


def run_picture_localization(options: PipelineOptions) -> list[StepReport]:
    """`picture_localization.py` on `options`; raises `RdcError` on bad input."""
    layout = open_run(options, PICTURES.steps, lidar=False)
    if layout is None:
        return []
    check_finished_workspace(layout, options)
    runner = StepRunner(
        PICTURES.steps, PICTURES.state_folder(layout.workspace), pipeline=PICTURES.name
    )
    return run_steps(runner, options, layout)
