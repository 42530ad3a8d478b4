"""`picture_localization.py`'s driver: new pictures added to a finished workspace, with their
ground truth.

The original's guide ("In case you already have constructed a dataset and you still have the
workspace"): the new pictures are localized in the thorough model and the lidar
registration already computed gives their depth. Its own steps (the `pictures` pipeline,
`rdc.pipelines.tables.PICTURE_LOCALIZATION_STEPS`), run by `StepRunner` with markers in
`Workspace/.rdc/picture_localization/` (so `--show_steps`, `--skip_step`, `--begin_step`
and `--resume_work` work as in the main pipeline):

1. new pictures preparation (`rdc/sfm/step.py:run_new_pictures`,
   `rdc.media.new_pictures`): the pictures of `Input/Pictures` not yet in the workspace,
   into the image root and the database, with their features;
2. their registration in the georeferenced model
   (`rdc/sfm/step.py:run_new_pictures_registration`, `rdc.sfm.new_pictures`), merged into
   `Thorough/georef_full`, the model's frame unchanged;
3. with `--rebuild_occlusion_mesh`, the main pipeline's steps 7 and 9 again
   (`rdc/gt/step.py:run_new_pictures_occlusion_mesh`): the dense (without CUDA, sparse)
   cloud of `georef_full`, and from it the lidar's visibility, the occlusion mesh and the
   splats; useful when the new pictures see parts no earlier image saw (the mesh would
   hold them as inside the model);
4. ground truth (`rdc/gt/step.py:run_new_pictures_ground_truth`, `rdc.gt.new_pictures`,
   as step 10 with `--gt_images`): per folder of new pictures (its leaf folder's name), a
   model of its pictures added by this and earlier runs,
   `Raw_output/models/Individual_pictures/<folder>/final`; their images copied to
   `Raw_output/COLMAP_img_root`; depth and occlusion depth of the new ones in
   `Raw_output/ground_truth_depth/<folder>/`, `occlusion_depth/<folder>/`;
5. conversion of those folders (`rdc/dataset/step.py:run_new_pictures_conversion`, as
   step 11 does for pictures) into `Converted_output/dataset/individual_pictures/<folder>/`,
   one visualization PNG a picture in `visualization/individual_pictures/<folder>/`. The
   evaluation list is left as it is (run `construct_evaluation_metadata.py` to include the
   pictures).
"""

from __future__ import annotations

import logging

from rdc.errors import RdcError
from rdc.formats.colmap_model import model_format
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.pipelines.driver import open_run, run_steps
from rdc.pipelines.tables import PICTURES
from rdc.steps import StepReport, StepRunner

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
