"""The three pipelines: their step tables and the drivers that run them.

- `tables`: the steps of each pipeline (`main`, `no_lidar`, `pictures`), data only; the
  names below are its own, re-exported;
- `driver`: what the drivers share (the folders checked first, the summary, the report);
- `main`: `main_pipeline.py` and `main_pipeline_no_lidar.py` (`run_pipeline`);
- `pictures`: `picture_localization.py` (`run_picture_localization`).

The engine that runs a table's steps is `rdc.steps`. This package imports its tables only:
importing it (or `rdc.pipelines.tables`, as the report does) imports no driver.
"""

from rdc.pipelines.tables import (
    MAIN,
    NO_LIDAR,
    NO_LIDAR_STEPS,
    PICTURE_LOCALIZATION_STEPS,
    PICTURES,
    PIPELINE_STEPS,
    PIPELINES,
    Pipeline,
    pipeline_of,
    pipeline_steps,
    step_context,
    step_named,
)

__all__ = [
    "MAIN",
    "NO_LIDAR",
    "NO_LIDAR_STEPS",
    "PICTURES",
    "PICTURE_LOCALIZATION_STEPS",
    "PIPELINES",
    "PIPELINE_STEPS",
    "Pipeline",
    "pipeline_of",
    "pipeline_steps",
    "step_context",
    "step_named",
]
