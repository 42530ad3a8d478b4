"""The pipelines' step tables: the steps each of the three scripts runs, in their order.

Data only. A row names its step's function by dotted path
(`"rdc.lidar.step:run_lidar_preparation"`: `rdc/<package>/step.py:run_<key>`, named as
docs/architecture.md says), which the engine (`rdc.steps`) imports when the step runs: this
module imports no stage package
and none of the drivers (`rdc.pipelines.main`, `rdc.pipelines.pictures`), so that the
report, `--show_steps` and a step looking up another step's marker can read it at no cost.

A pipeline has a name, recorded in the workspace when it runs (`StepRunner.pipeline`,
`RunState.pipeline_record`) and read by the report:

- `main`: `main_pipeline.py`, steps 1 to 11 (`PIPELINE_STEPS`);
- `no_lidar`: `main_pipeline_no_lidar.py`, the same without the lidar (`NO_LIDAR_STEPS`);
- `pictures`: `picture_localization.py`, new pictures added to a finished workspace
  (`PICTURE_LOCALIZATION_STEPS`), with markers of its own.

A new step: its function in its stage package's `step.py`, its row here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from rdc import step_options as so
from rdc.layout import Layout, Workspace
from rdc.options import PipelineOptions
from rdc.step_options import StepOptions
from rdc.steps import Context, Step, StepRunner, context_for

# ------------------------------------------------------------------------ main_pipeline.py

PIPELINE_STEPS: tuple[Step, ...] = (
    Step(
        1,
        "lidar_preparation",
        "Lidar point cloud preparation",
        "rdc.lidar.step:run_lidar_preparation",
        options=so.LidarStepOptions,
        reads_input=("Lidar",),
        kept_when_adding_videos=True,
    ),
    Step(
        2,
        "pictures",
        "Pictures preparation",
        "rdc.media.step:run_pictures",
        options=so.PicturesStepOptions,
        reads_input=("Pictures",),
        kept_when_adding_videos=True,
    ),
    Step(
        3,
        "videos",
        "Extracting videos and selecting optimal frames for a thorough scan",
        "rdc.media.step:run_videos",
        options=so.VideosStepOptions,
        reads_input=("Videos",),
    ),
    Step(
        4,
        "thorough_photogrammetry",
        "First thorough photogrammetry",
        "rdc.sfm.step:run_thorough_photogrammetry",
        options=so.ThoroughStepOptions,
        kept_when_adding_videos=True,
    ),
    Step(
        5,
        "georegistration",
        "Alignment of the photogrammetric reconstruction with GPS",
        "rdc.sfm.step:run_georegistration",
        options=so.GeoregistrationStepOptions,
        kept_when_adding_videos=True,
    ),
    Step(
        6,
        "video_localization",
        "Video localization with respect to the reconstruction",
        "rdc.sfm.step:run_video_localization",
        options=so.LocalizationStepOptions,
        substeps=(
            "Full video extraction",
            "Sky mask generation",
            "Complete photogrammetry with video at low fps",
            "Localizing remaining frames",
            "Extracting the video's frames from the model, trajectory filtering",
        ),
    ),
    Step(
        7,
        "densification",
        "Full reconstruction point cloud densification",
        "rdc.sfm.step:run_densification",
        options=so.DensificationStepOptions,
    ),
    Step(
        8,
        "lidar_registration",
        "Alignment of the photogrammetric reconstruction with the lidar point cloud",
        "rdc.gt.step:run_lidar_registration",
        options=so.RegistrationStepOptions,
        kept_when_adding_videos=True,
    ),
    Step(
        9,
        "occlusion_mesh",
        "Occlusion mesh and splats",
        "rdc.gt.step:run_occlusion_mesh",
        options=so.OcclusionStepOptions,
    ),
    Step(
        10,
        "ground_truth",
        "Ground truth creation",
        "rdc.gt.step:run_ground_truth",
        options=so.GroundTruthStepOptions,
        substeps=("Creating ground-truth depth and occlusion depth",),
    ),
    Step(
        11,
        "conversion",
        "Dataset conversion, visualization and evaluation list",
        "rdc.dataset.step:run_conversion",
        options=so.ConversionStepOptions,
        substeps=("Convert to the KITTI-like dataset", "Visualization video"),
    ),
)


def _no_lidar_step(step: Step) -> Step:
    """`step` as `main_pipeline_no_lidar.py` runs it."""
    if step.number == 7:  # its cloud will be the ground truth (`--dense_fusion_stride`)
        return dataclasses.replace(step, implementation="rdc.sfm.step:run_no_lidar_densification")
    if step.number != 8:
        return step
    return Step(
        8,
        "reconstruction_cloud",
        "Reconstruction point cloud cleaning, as the ground truth in place of a lidar scan",
        "rdc.lidar.step:run_reconstruction_cloud",
        options=so.ReconstructionCloudStepOptions,
        substeps=(
            "Statistical outlier removal (--SOR) of the dense (CUDA) or sparse cloud",
            "Identity registration: aligned.mlp and matrix_thorough.txt",
        ),
    )


NO_LIDAR_STEPS: tuple[Step, ...] = tuple(
    _no_lidar_step(step) for step in PIPELINE_STEPS if step.number != 1
)
"""`main_pipeline_no_lidar.py`'s steps: no lidar preparation (1); step 8 cleans the
reconstruction's own cloud instead of registering a lidar. The other steps keep the main
pipeline's numbers, so that `--skip_step`, `--begin_step` and the messages that name a step
mean the same step in both scripts."""


# ----------------------------------------------------------------- picture_localization.py

PICTURE_LOCALIZATION_STEPS: tuple[Step, ...] = (
    Step(
        1,
        "new_pictures",
        "New pictures preparation: copy, cameras, GPS, database rows, sky masks, features",
        "rdc.sfm.step:run_new_pictures",
        options=so.NewPicturesStepOptions,
        reads_input=("Pictures",),
    ),
    Step(
        2,
        "registration",
        "Registration of the new pictures in the georeferenced model, bundle adjustment",
        "rdc.sfm.step:run_new_pictures_registration",
        options=so.NewPicturesRegistrationStepOptions,
    ),
    Step(
        3,
        "occlusion_mesh",
        "Densification and occlusion mesh rebuilt with the new pictures (--rebuild_occlusion_mesh)",
        "rdc.gt.step:run_new_pictures_occlusion_mesh",
        options=so.RebuildStepOptions,
    ),
    Step(
        4,
        "ground_truth",
        "Ground truth of the new pictures",
        "rdc.gt.step:run_new_pictures_ground_truth",
        options=so.PicturesGroundTruthStepOptions,
    ),
    Step(
        5,
        "conversion",
        "Conversion of the new pictures' folders into the dataset",
        "rdc.dataset.step:run_new_pictures_conversion",
        options=so.ConversionStepOptions,
    ),
)


# --------------------------------------------------------------------------- the pipelines


@dataclass(frozen=True)
class Pipeline:
    """One of the three pipelines: its name (recorded in the workspace when it runs), the
    script that runs it and its steps."""

    name: str
    script: str
    steps: tuple[Step, ...]
    own_state: bool = False
    """Its markers in a folder of their own (`Workspace.picture_localization_state`), not in
    `Workspace.state`, which the main pipeline and the no-lidar one share (a step keeps its
    number, and its marker's name, in both)."""

    def state_folder(self, workspace: Workspace) -> Path:
        """Where its runner keeps its markers and its record (`rdc.layout.RunState`)."""
        return workspace.picture_localization_state if self.own_state else workspace.state


MAIN = Pipeline("main", "main_pipeline.py", PIPELINE_STEPS)
NO_LIDAR = Pipeline("no_lidar", "main_pipeline_no_lidar.py", NO_LIDAR_STEPS)
PICTURES = Pipeline(
    "pictures", "picture_localization.py", PICTURE_LOCALIZATION_STEPS, own_state=True
)

PIPELINES: dict[str, Pipeline] = {p.name: p for p in (MAIN, NO_LIDAR, PICTURES)}
"""The pipelines by name."""


def pipeline_steps(*, lidar: bool = True) -> tuple[Step, ...]:
    """The main pipeline's steps, or without lidar `main_pipeline_no_lidar.py`'s."""
    return PIPELINE_STEPS if lidar else NO_LIDAR_STEPS


def pipeline_of(steps: tuple[Step, ...] | list[Step]) -> Pipeline | None:
    """The pipeline whose steps are `steps`, if any (a test's own steps are no pipeline's)."""
    return next((p for p in PIPELINES.values() if p.steps == tuple(steps)), None)


def step_named(key: str) -> Step:
    """The main pipeline step whose key is `key` (e.g. `"video_localization"`)."""
    for step in PIPELINE_STEPS:
        if step.key == key:
            return step
    raise KeyError(key)


def step_context(
    step: Step | str, options: PipelineOptions, layout: Layout, runner: StepRunner | None = None
) -> Context[StepOptions]:
    """What `step` (or the main pipeline step named `step`) is handed in a run with
    `options`: for calling one step on its own, as a script or a test does."""
    return context_for(step_named(step) if isinstance(step, str) else step, options, layout, runner)
