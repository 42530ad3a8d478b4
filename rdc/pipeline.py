"""`main_pipeline.py` and `main_pipeline_no_lidar.py`: validate, then run the steps."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

from rdc.layout import Layout
from rdc.logs import setup_logging
from rdc.options import PipelineOptions
from rdc.steps import NO_LIDAR_STEPS, PIPELINE_STEPS, Step, StepReport, StepRunner, format_steps
from rdc.validate import (
    check_input_folder,
    check_output_folders,
    estimate_space,
    warn_free_space,
)

logger = logging.getLogger(__name__)


def pipeline_steps(*, lidar: bool = True) -> tuple[Step, ...]:
    """The main pipeline's steps, or without lidar `main_pipeline_no_lidar.py`'s."""
    return PIPELINE_STEPS if lidar else NO_LIDAR_STEPS


def layout_of(options: PipelineOptions) -> Layout:
    return Layout.from_folders(
        options.input_folder,
        options.workspace,
        options.raw_output_folder,
        options.converted_output_folder,
    )


def run_pipeline(options: PipelineOptions, *, lidar: bool = True) -> list[StepReport]:
    """Run the pipeline's steps on `options`; raises `RdcError` on bad input."""
    steps = pipeline_steps(lidar=lidar)
    if options.show_steps:
        print(format_steps(steps))
        return []
    setup_logging(options.verbose, options.log)
    if options.add_new_videos:
        # The seed's --add_new_videos: no new mapping, register new videos only.
        skipped = {4, 5}
        options = replace(options, skip_step=tuple(sorted(set(options.skip_step) | skipped)))
    layout = layout_of(options)
    check_input_folder(
        options.input_folder,
        lidar=lidar,
        vid_ext=options.vid_ext,
        pic_ext=options.pic_ext,
        raw_ext=options.raw_ext,
    )
    check_output_folders(layout)
    warn_free_space(layout, estimate_space(options.input_folder, options.vid_ext))
    runner = StepRunner(steps, layout.workspace.state)
    runner.selected(options)  # option errors before any work
    started = time.time()
    reports = runner.run(options, layout)
    print(summary(reports, time.time() - started, layout))
    return reports


def dataset_counts(dataset: Path) -> list[tuple[str, int, int]]:
    """(`<WxH>/<stem>`, frames, frames with ground truth) of every converted video."""
    counts = []
    for metadata in sorted(dataset.glob("*/*/metadata.csv")):
        folder = metadata.parent
        frames = sum(1 for _ in metadata.open()) - 1
        with_depth = sum(1 for _ in folder.glob("*.npy"))
        counts.append((f"{folder.parent.name}/{folder.name}", frames, with_depth))
    return counts


def summary(reports: list[StepReport], total_s: float, layout: Layout | None = None) -> str:
    lines = ["", "Summary:"]
    for r in reports:
        extra = f" ({r.reason})" if r.reason else ""
        lines.append(f"  step {r.number:>2} {r.title}: {r.status}{extra}, {r.duration_s:.1f} s")
    lines.append(f"  total: {total_s:.1f} s")
    if layout is not None and layout.converted.dataset.is_dir():
        for video, frames, with_depth in dataset_counts(layout.converted.dataset):
            lines.append(f"  {video}: {with_depth} of {frames} frames with ground truth")
        lines.append(f"  dataset: {layout.converted.dataset}")
        lines.append(f"  visualization: {layout.converted.visualization}")
    return "\n".join(lines)
