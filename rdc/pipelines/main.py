"""`main_pipeline.py` and `main_pipeline_no_lidar.py`'s driver: validate, then run the steps
(the `main` and `no_lidar` pipelines of `rdc.pipelines.tables`)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace

from rdc.errors import RdcError
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.pipelines.driver import open_run, run_steps
from rdc.pipelines.tables import MAIN, NO_LIDAR
from rdc.steps import Step, StepReport, StepRunner
from rdc.validate import check_video_metadata, estimate_space, warn_free_space

logger = logging.getLogger(__name__)


def run_pipeline(options: PipelineOptions, *, lidar: bool = True) -> list[StepReport]:
    """Run the pipeline's steps on `options`; raises `RdcError` on bad input."""
    pipeline = MAIN if lidar else NO_LIDAR
    steps = pipeline.steps
    layout = open_run(options, steps, lidar=lidar)
    if layout is None:
        return []
    kept: frozenset[int] = frozenset()
    if options.add_new_videos:
        kept = steps_kept_when_adding_videos(layout, steps)
        if not options.resume_work:
            logger.info("--add_new_videos: what is done is kept, as with --resume_work")
            options = replace(options, resume_work=True)
    warn_free_space(layout, estimate_space(options.input_folder, options.vid_ext))
    check_video_metadata(options.input_folder, options.vid_ext, str(options.metadata_source))
    state = pipeline.state_folder(layout.workspace)
    runner = StepRunner(steps, state, kept=kept, pipeline=pipeline.name)
    return run_steps(runner, options, layout)


def steps_kept_when_adding_videos(layout: Layout, steps: Sequence[Step]) -> frozenset[int]:
    """`--add_new_videos`: the steps kept as done (`Step.kept_when_adding_videos`), after
    checking the workspace has what they made. The lidar registration (step 8) is kept only
    when there is one; otherwise it runs."""
    from rdc.formats.colmap_model import model_format

    workspace = layout.workspace
    fix = (
        "--add_new_videos adds videos to a workspace whose thorough model is made (steps 1 "
        "to 5): run the pipeline without it first (or finish that run with --resume_work)"
    )
    if not workspace.thorough_db.is_file():
        raise RdcError(
            "--add_new_videos: the workspace has no database", path=workspace.thorough_db, fix=fix
        )
    for model, what in ((workspace.georef, "georeferenced"), (workspace.georef_full, "full")):
        if model_format(model) is None:
            raise RdcError(f"--add_new_videos: no {what} model (step 5)", path=model, fix=fix)
    kept = {step.number for step in steps if step.kept_when_adding_videos}
    registered = workspace.matrix_thorough.is_file() and workspace.aligned_mlp.is_file()
    for step in steps:
        if step.key == "lidar_registration" and step.number in kept and not registered:
            logger.info("--add_new_videos: no lidar registration yet, step 8 will run")
            kept.discard(step.number)
    logger.info(
        "--add_new_videos: steps %s kept as done; step 3 adds the new videos only",
        ", ".join(map(str, sorted(kept))),
    )
    return frozenset(kept)
