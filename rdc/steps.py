"""The engine: steps, and a runner that can skip, begin late and resume.

The pipelines' step tables (which steps, in which order) are in `rdc.pipelines.tables`;
this module knows none of the stage packages.

A step is a function of a `Context` (options + layout). It writes its outputs
through `rdc.fsutil.atomic_path`, so what is on disk is either complete or
absent. When it returns, the runner records a *marker*,
`Workspace/.rdc/steps/<NN>_<key>.json` (`rdc.layout.RunState`, `rdc.markers.Marker`),
holding the options the step depends on, a fingerprint of its inputs, a digest of the
markers of the steps before it, the time taken and the outputs it reported. The marker is
written atomically and removed before a step starts, so a step killed mid-way has no
marker. A runner given its pipeline's name records that name, atomically too, in
`Workspace/.rdc/pipeline.json` with the first marker it writes (or the first step it finds
done): the report reads there which pipeline's steps the markers are of.

With `--resume_work`, a step is skipped when its marker is there with the same
options, the same inputs, the same earlier steps, and its outputs still exist;
otherwise it is redone and the log says why. Steps with units (one per video)
keep a marker per unit, so a resumed run also skips videos already done.

With `--add_new_videos` the runner is given steps to *keep* (`Step.kept_when_adding_videos`:
the lidar, the pictures, the thorough model, its georegistration and the lidar
registration): they are not run, and their markers are re-stamped on the steps before
them, so that a later `--resume_work` does not redo them because step 3 added videos.
Units done before are kept even though an earlier step changed (`UnitTracker.keep_done`):
the videos already localized keep their models, ground truth and dataset.

Implementations are named by dotted path (`"rdc.lidar.step:run_lidar_preparation"` in a
table) and imported
only when the step runs: `--show_steps` stays instant, and a stage that is not
built yet has `None` and stops the run with a message saying so.
"""

from __future__ import annotations

import importlib
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from rdc.errors import RdcError
from rdc.fsutil import write_text_atomic
from rdc.layout import Layout, RunState
from rdc.markers import (
    Marker,
    StepReport,
    UnitTracker,
    digest,
    inputs_fingerprint,
    recorded_pipeline,
    write_pipeline_record,
)
from rdc.options import PipelineOptions
from rdc.step_options import StepOptions

logger = logging.getLogger(__name__)

__all__ = [
    "Context",
    "Marker",
    "Step",
    "StepFunction",
    "StepReport",
    "StepRunner",
    "UnitTracker",
    "context_for",
    "format_steps",
    "recorded_pipeline",
    "write_pipeline_record",
]
"""The engine's names, and those of `rdc.markers` it hands out (the markers it writes)."""


OptionsT = TypeVar("OptionsT", bound=StepOptions, covariant=True)


@dataclass(frozen=True)
class Context(Generic[OptionsT]):
    """What one run hands to a step: the step's own options (`rdc.step_options`), the
    run's paths and its bookkeeping."""

    options: OptionsT
    layout: Layout
    runner: StepRunner | None = None
    step: Step | None = None
    """The step this context is for (set by `context_for`)."""
    resume: bool = False
    """`--resume_work`: the units (videos) done before are skipped."""
    keep_done: bool = False
    """`--add_new_videos`: the units done before are kept although an earlier step changed."""

    def units(self, step: Step | None = None) -> UnitTracker | None:
        """Per-unit (per video) resume bookkeeping of `step` (by default this context's);
        None outside a `StepRunner` (a step called on its own redoes every unit)."""
        step = step or self.step
        if self.runner is None or step is None:
            return None
        return self.runner.unit_tracker(step, self)


StepFunction = Callable[[Context[Any]], Iterable[Path] | None]
"""A step: does its work, returns the main paths it wrote (checked when resuming)."""


@dataclass(frozen=True)
class Step:
    """One numbered step of the pipeline."""

    number: int
    key: str
    title: str
    implementation: str | StepFunction
    """`"module:function"` or a function."""
    options: type[StepOptions] = StepOptions
    """The options the step reads (`rdc.step_options`): the only ones it sees, and those
    its marker records (a change redoes the step)."""
    substeps: tuple[str, ...] = ()
    """What the step does for each of its units (videos), for `--show_steps`."""
    reads_input: tuple[str, ...] = ()
    """The sub-folders of the input folder the step reads (e.g. `("Videos",)`): their files'
    paths, sizes and times are fingerprinted, and a change redoes the step."""
    kept_when_adding_videos: bool = False
    """With `--add_new_videos`, the step is not run and what it made is kept as done."""

    @property
    def marker_name(self) -> str:
        return f"{self.number:02d}_{self.key}"

    @property
    def function_path(self) -> str:
        """Where the step's function is, from the repository's root
        (`"rdc/sfm/step.py:run_thorough_photogrammetry"`)."""
        impl = self.implementation
        if callable(impl):
            module_name, function_name = impl.__module__, impl.__qualname__
        else:
            module_name, _, function_name = impl.partition(":")
        return f"{module_name.replace('.', '/')}.py:{function_name}"

    def resolve(self) -> StepFunction:
        impl = self.implementation
        if callable(impl):
            return impl
        module_name, _, function_name = impl.partition(":")
        function: StepFunction = getattr(importlib.import_module(module_name), function_name)
        return function


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    return [
        f"{name}: {old.get(name)!r} -> {new.get(name)!r}"
        for name in sorted(set(old) | set(new))
        if old.get(name) != new.get(name)
    ]


@dataclass
class StepRunner:
    """Runs `steps` in order with `--skip_step`, `--begin_step` and `--resume_work`."""

    steps: Sequence[Step]
    state_folder: Path
    kept: frozenset[int] = frozenset()
    """Steps not run but kept as done (`--add_new_videos`): their markers are re-stamped
    on the steps before them."""
    pipeline: str = ""
    """The name of the pipeline whose steps these are (`rdc.pipelines.tables`), recorded in
    `state_folder` (`write_pipeline_record`) with the first step the run finishes, keeps or
    finds done: a run that stops before has changed nothing. "" records nothing."""
    reports: list[StepReport] = field(default_factory=list)
    _upstream: dict[int, str] = field(default_factory=dict)
    _recorded: bool = False

    def _record_pipeline(self) -> None:
        if self.pipeline and not self._recorded:
            write_pipeline_record(self.state_folder, self.pipeline, self.steps)
            self._recorded = True

    def marker_path(self, step: Step) -> Path:
        return RunState(self.state_folder).marker(step.marker_name)

    def _upstreamdigest(self, step: Step) -> str:
        parts = []
        for earlier in self.steps:
            if earlier.number >= step.number:
                break
            path = self.marker_path(earlier)
            parts.append(f"{earlier.number}:{digest(path.read_text()) if path.exists() else '-'}")
        return digest("\n".join(parts))

    def unit_tracker(self, step: Step, ctx: Context[StepOptions]) -> UnitTracker:
        return UnitTracker(
            folder=RunState(self.state_folder).units(step.marker_name),
            resume=ctx.resume,
            upstream=self._upstreamdigest(step),
            options=ctx.options.snapshot(),
            keep_done=ctx.keep_done,
        )

    def _restamp(self, step: Step) -> None:
        """Make `step`'s marker (when there) say it was done after the current earlier steps."""
        path = self.marker_path(step)
        marker = Marker.load(path)
        upstream = self._upstreamdigest(step)
        if marker is not None and marker.upstream != upstream:
            marker.upstream = upstream
            write_text_atomic(path, marker.dumps())

    def _why_redo(self, step: Step, ctx: Context[StepOptions], marker: Marker | None) -> str | None:
        """None when `step` can be skipped as already done, else the reason to redo it."""
        if marker is None:
            return "not done before"
        changed = _differences(marker.options, ctx.options.snapshot())
        if changed:
            return "options changed (" + "; ".join(changed) + ")"
        if marker.inputs != inputs_fingerprint(ctx.layout.input.root, step.reads_input):
            return f"the input folder changed ({', '.join(step.reads_input)})"
        if marker.upstream != self._upstreamdigest(step):
            return "an earlier step was redone"
        missing = [p for p in marker.outputs if not Path(p).exists()]
        if missing:
            return f"outputs missing ({missing[0]}{', ...' if len(missing) > 1 else ''})"
        return None

    def selected(self, options: PipelineOptions) -> list[Step]:
        """The steps this run will consider, after `--skip_step` and `--begin_step`."""
        unknown = set(options.skip_step) - {s.number for s in self.steps}
        numbers = [s.number for s in self.steps]
        if unknown:
            raise RdcError(
                f"--skip_step {sorted(unknown)}: no such step", fix=f"steps are {numbers}"
            )
        if options.begin_step is not None and options.begin_step not in numbers:
            raise RdcError(
                f"--begin_step {options.begin_step}: no such step", fix=f"steps are {numbers}"
            )
        return [
            s
            for s in self.steps
            if s.number not in options.skip_step
            and (options.begin_step is None or s.number >= options.begin_step)
        ]

    def run(self, options: PipelineOptions, layout: Layout) -> list[StepReport]:
        chosen = {s.number for s in self.selected(options)}
        for step in self.steps:
            if step.number in self.kept:
                logger.info(
                    "step %d (%s): kept as done (--add_new_videos)", step.number, step.title
                )
                self._record_pipeline()
                self._restamp(step)
                self.reports.append(
                    StepReport(step.number, step.title, "skipped", reason="--add_new_videos")
                )
                continue
            if step.number not in chosen:
                reason = (
                    "--skip_step" if step.number in options.skip_step else "before --begin_step"
                )
                logger.info("step %d (%s): skipped (%s)", step.number, step.title, reason)
                self.reports.append(StepReport(step.number, step.title, "skipped", reason=reason))
                continue
            function = step.resolve()
            ctx = context_for(step, options, layout, self)
            marker_path = self.marker_path(step)
            marker = Marker.load(marker_path)
            why = self._why_redo(step, ctx, marker)
            if options.resume_work and why is None:
                logger.info("step %d (%s): already done, skipped", step.number, step.title)
                self._record_pipeline()
                self.reports.append(StepReport(step.number, step.title, "already done"))
                continue
            if options.resume_work and marker is not None:
                logger.info("step %d (%s): redone, %s", step.number, step.title, why)
            logger.info("step %d: %s", step.number, step.title)
            upstream = self._upstreamdigest(step)
            marker_path.unlink(missing_ok=True)
            started = time.time()
            outputs = function(ctx)
            duration = time.time() - started
            done = Marker(
                step=step.number,
                key=step.key,
                options=ctx.options.snapshot(),
                inputs=inputs_fingerprint(layout.input.root, step.reads_input),
                upstream=upstream,
                outputs=[str(p) for p in (outputs or [])],
                started=started,
                duration_s=duration,
            )
            self._record_pipeline()
            write_text_atomic(marker_path, done.dumps())
            logger.info("step %d done in %.1f s", step.number, duration)
            self.reports.append(StepReport(step.number, step.title, "done", duration))
        return self.reports


def format_steps(steps: Sequence[Step], *, functions: bool = False) -> str:
    """The `--show_steps` listing; with `functions` (`--show_steps -v`), each step's key
    (its marker's name) and where its function is (`Step.function_path`)."""
    lines = ["Steps:"]
    for step in steps:
        lines.append(f"{step.number:>3}) {step.title}")
        if functions:
            lines.append(f"       {step.marker_name}: {step.function_path}")
        lines.extend(f"       {chr(ord('a') + i)}. {sub}" for i, sub in enumerate(step.substeps))
    return "\n".join(lines)


def context_for(
    step: Step, options: PipelineOptions, layout: Layout, runner: StepRunner | None = None
) -> Context[StepOptions]:
    """What `step` is handed in a run with `options`: its own options, the run's paths and
    bookkeeping (`rdc.pipelines.step_context` also takes a main pipeline step's key)."""
    return Context(
        options=step.options.of(options),
        layout=layout,
        runner=runner,
        step=step,
        resume=options.resume_work,
        keep_done=options.add_new_videos,
    )
