"""Putting the report together: every section, each guarded, into `index.html`.

A section that fails (a file the run left damaged, a format it did not expect) becomes a
line saying so, and the others are still written; the folder is written as a temporary
sibling and renamed into place, so a report is either complete or the previous one.
"""

from __future__ import annotations

import datetime
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

from rdc.fsutil import atomic_path
from rdc.layout import Layout
from rdc.markers import StepReport
from rdc.pipelines.tables import Step
from rdc.report import occlusion, registration, run, scores, videos
from rdc.report.context import ReportContext, RunInfo
from rdc.report.html import Markup, Section, esc, missing, page, paragraph, table

logger = logging.getLogger(__name__)

INDEX = "index.html"
SECTIONS: tuple[tuple[str, str, Callable[[ReportContext], Markup]], ...] = (
    ("run", "The run", run.section),
    ("videos", "Videos", videos.section),
    ("registration", "Lidar registration", registration.section),
    ("occlusion", "Occlusion mesh and splats", occlusion.section),
    ("scores", "Scores against the truth", scores.section),
    ("settings", "Options and versions", run.settings_section),
)
"""The sections, in the page's order, after the at-a-glance table their rows make."""


def glance_section(ctx: ReportContext) -> Markup:
    """The first table: one row per thing a person checks first."""
    if not ctx.glance:
        return missing("Nothing done yet.")
    return table(None, ctx.glance)


def report_folder(layout: Layout) -> Path:
    """Where a run's report goes: `Converted_output/report`."""
    return layout.converted.root / "report"


def _guarded(build: Callable[[ReportContext], Markup], title: str, ctx: ReportContext) -> Markup:
    try:
        return build(ctx)
    except Exception as error:
        logger.error(
            "report: the section %r could not be made (%s: %s)", title, type(error).__name__, error
        )
        logger.debug("report: section %r", title, exc_info=True)
        ctx.note_missing(f"section {title!r}: could not be made ({type(error).__name__})")
        return missing(f"This section could not be made: {type(error).__name__}: {error}")


def write_report(
    layout: Layout,
    out: Path | None = None,
    *,
    log: Path | None = None,
    truth: Path | None = None,
    input_folder: Path | None = None,
    run_info: RunInfo | None = None,
) -> Path:
    """Write the report of the run in `layout`'s folders into `out` (default
    `report_folder(layout)`); returns its `index.html`."""
    out = Path(out) if out is not None else report_folder(layout)
    started = time.perf_counter()
    with atomic_path(out) as tmp:
        tmp.mkdir(parents=True)
        ctx = ReportContext(
            layout, tmp, log=log, truth=truth, input_folder=input_folder, run=run_info
        )
        sections = [
            Section(anchor, title, _guarded(build, title, ctx)) for anchor, title, build in SECTIONS
        ]
        sections.insert(0, Section("glance", "At a glance", glance_section(ctx)))
        now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
        subtitle = paragraph(
            Markup(
                f"Workspace {esc(layout.workspace.root)}, raw output {esc(layout.raw.root)}, "
                f"converted output {esc(layout.converted.root)}. Written {esc(now)} in "
                f"{time.perf_counter() - started:.1f} s."
            )
        )
        title = f"rdc report: {layout.workspace.root.name or layout.workspace.root}"
        (tmp / INDEX).write_text(page(title, subtitle, sections, ctx.missing), encoding="utf-8")
    return out / INDEX


def write_report_safely(
    layout: Layout,
    out: Path | None = None,
    *,
    log: Path | None = None,
    truth: Path | None = None,
    input_folder: Path | None = None,
    run_info: RunInfo | None = None,
    announce: bool = True,
) -> Path | None:
    """`write_report`, but an error is logged, never raised (the report never fails a run).
    `announce`: log its path (INFO); False where the caller prints it (the run's summary)."""
    try:
        path = write_report(
            layout, out, log=log, truth=truth, input_folder=input_folder, run_info=run_info
        )
    except Exception as error:
        logger.error(
            "the report could not be written (%s: %s); the run goes on",
            type(error).__name__,
            error,
        )
        logger.debug("report", exc_info=True)
        return None
    if announce:
        logger.info("report: %s", path)
    return path


class FinishedRun(Protocol):
    """What the report reads of the runner that just ran (`rdc.steps.StepRunner`)."""

    @property
    def steps(self) -> Sequence[Step]: ...

    @property
    def state_folder(self) -> Path: ...

    @property
    def reports(self) -> Sequence[StepReport]: ...


def write_run_report(
    layout: Layout,
    runner: FinishedRun,
    log: Path | None,
    error: BaseException | None = None,
    *,
    announce: bool = True,
) -> Path | None:
    """The pipeline scripts' hook, at the end of a run (`error`: what stopped it);
    `announce` as `write_report_safely`'s."""
    info = RunInfo(
        runner.steps,
        runner.state_folder,
        list(runner.reports),
        None if error is None else f"{type(error).__name__}: {error}",
    )
    return write_report_safely(
        layout, log=log, input_folder=layout.input.root, run_info=info, announce=announce
    )
