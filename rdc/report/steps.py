"""The steps of the run: each one's state and time from its marker (`rdc.steps`), what the
script that just ran did with it, and the options the markers recorded.

Which pipeline's steps the markers are of comes from the pipelines' tables
(`rdc.pipelines.tables`, data only: the report imports no driver) and the workspace's
record of the pipeline that ran."""

from __future__ import annotations

import datetime
import json
from collections.abc import Sequence
from pathlib import Path

from rdc.layout import RunState
from rdc.markers import Marker, StepReport, recorded_pipeline
from rdc.options import FIELDS, default_of
from rdc.pipelines.tables import MAIN, NO_LIDAR, PIPELINES, Pipeline, Step, pipeline_of
from rdc.report.context import ReportContext
from rdc.report.html import Markup, join, missing, paragraph, table, tag
from rdc.step_options import jsonable


def main_steps(ctx: ReportContext) -> tuple[str, Sequence[Step]]:
    """The script and the steps of the workspace's markers (`Workspace/.rdc`): those of the
    script that just ran, else those of the pipeline the workspace records
    (`RunState.pipeline_record`), else, in a workspace of an earlier version without the
    record, those its markers' names suggest (`guessed_pipeline`)."""
    run = ctx.run
    state = ctx.layout.workspace.state
    if run is not None and run.state_folder == state:
        ran = pipeline_of(tuple(run.steps))
        if ran is not None:
            return ran.script, ran.steps
        return "the pipeline", run.steps
    recorded = PIPELINES.get(recorded_pipeline(state) or "")
    if recorded is None or recorded.own_state:  # no record: an earlier version's workspace
        recorded = guessed_pipeline(RunState(state))
    return recorded.script, recorded.steps


def guessed_pipeline(state: RunState) -> Pipeline:
    """The pipeline whose markers `state` holds, guessed from their names: for a workspace
    without a record of it (made before rdc wrote `pipeline.json`). The no-lidar pipeline
    when its step 8 (cleaning the reconstruction's cloud) has a marker, or when the
    pictures (step 2) do and the lidar (step 1) does not; else the main pipeline."""
    no_lidar_step_8 = next(s for s in NO_LIDAR.steps if s.number == 8)
    lidar, pictures = MAIN.steps[0], MAIN.steps[1]
    if state.marker(no_lidar_step_8.marker_name).is_file() or (
        not state.marker(lidar.marker_name).is_file()
        and state.marker(pictures.marker_name).is_file()
    ):
        return NO_LIDAR
    return MAIN


def _when(seconds: float) -> str:
    return datetime.datetime.fromtimestamp(seconds).strftime("%Y-%m-%d %H:%M:%S")


def _units(folder: Path) -> str:
    """`k done: a (12.0 s), b (3.1 s)` for the per-video markers in `folder`."""
    if not folder.is_dir():
        return ""
    units = [m for m in (Marker.load(p) for p in sorted(folder.glob("*.json"))) if m is not None]
    if not units:
        return ""
    shown = ", ".join(f"{u.key} ({u.duration_s:.1f} s)" for u in units[:12])
    return f"{len(units)} done: {shown}" + (", ..." if len(units) > 12 else "")


def _state(step: Step, marker: Marker | None, report: StepReport | None) -> str:
    state = "not done"
    if marker is not None:
        gone = [p for p in marker.outputs if not Path(p).exists()]
        state = "done" + (f", {len(gone)} outputs since removed" if gone else "")
    if report is not None and report.status != "done":
        reason = f" ({report.reason})" if report.reason else ""
        state = report.status + reason + (f"; marker: {state}" if marker is not None else "")
    return state


def steps_table(
    ctx: ReportContext, script: str, state_folder: Path, steps: Sequence[Step], this_run: bool
) -> Markup:
    """One row per step: state, start, duration, its videos; with what this run did when
    `this_run` (the hook's `RunInfo` is for these steps). Adds the at-a-glance row."""
    run = ctx.run if this_run else None
    reported = {r.number: r for r in run.reports} if run is not None else {}
    failed = None
    if run is not None and run.error is not None:
        failed = next((s.number for s in steps if s.number not in reported), None)
    body, total, done = [], 0.0, 0
    for step in steps:
        marker = Marker.load(RunState(state_folder).marker(step.marker_name))
        report = reported.get(step.number)
        state = _state(step, marker, report)
        if step.number == failed and run is not None:
            state = f"failed: {run.error}"
        elif marker is None and (report is None or report.status == "done"):
            ctx.note_missing(f"{script}: step {step.number} ({step.title}) not done")
        if marker is not None:
            total += marker.duration_s
            done += 1
        cells = [
            step.number,
            step.title,
            state,
            tag("span", _when(marker.started), class_="nowrap") if marker is not None else "",
            f"{marker.duration_s:.1f}" if marker is not None else "",
            _units(RunState(state_folder).units(step.marker_name)),
        ]
        row = join(tag("td", c, class_="num" if isinstance(c, int) else None) for c in cells)
        body.append(tag("tr", row, class_="error" if step.number == failed else None))
    headers = ("step", "", "state", "started", "seconds", "per video or folder")
    head = tag("tr", join(tag("th", h) for h in headers))
    glance = f"{done} of {len(steps)} steps done, {total:.1f} s"
    if failed is not None:
        glance += f"; stopped at step {failed}"
    ctx.at_a_glance(script, glance)
    return join(
        [
            tag("table", Markup(tag("thead", head) + tag("tbody", join(body)))),
            paragraph(f"Time of the steps done: {total:.1f} s (from their markers)."),
        ]
    )


def options_table(ctx: ReportContext, folders: Sequence[Path]) -> Markup:
    """The options the step markers in `folders` recorded, with the steps that use each."""
    values: dict[str, dict[str, list[str]]] = {}
    for folder in folders:
        for path in sorted(RunState(folder).steps.glob("*.json")):
            marker = Marker.load(path)
            if marker is None:
                continue
            for name, value in marker.options.items():
                shown = json.dumps(value)
                values.setdefault(name, {}).setdefault(shown, []).append(str(marker.step))
    if not values:
        return missing("No step marker: no step has finished yet.")
    rows = [
        [f"--{name}", value, _default_if_moved(name, value), ", ".join(steps)]
        for name, by_value in sorted(values.items())
        for value, steps in by_value.items()
    ]
    moved = [row[0] for row in rows if row[2]]
    if moved:
        ctx.at_a_glance("options", f"moved from their defaults: {', '.join(moved)}")
    return join(
        [
            paragraph(
                "The options each finished step recorded in its marker (Workspace/.rdc/steps), "
                "with the default of those the run moved:"
            ),
            table(["option", "value", "default (where moved)", "steps"], rows),
        ]
    )


def _default_if_moved(name: str, shown: str) -> str:
    """The default of option `name` as the markers write it, where `shown` is not it; ""
    for a default value or an option the pipelines do not know."""
    if name not in FIELDS:
        return ""
    default = jsonable(default_of(name))
    return "" if json.loads(shown) == default else json.dumps(default)  # 10 == 10.0
