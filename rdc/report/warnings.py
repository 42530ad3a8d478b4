"""The run's warnings: the `--log` file's records at warning level and above, or, without a
log, what the workspace itself says went wrong."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from rdc.report.context import ReportContext
from rdc.report.html import Markup, join, paragraph, tag
from rdc.video_status import read_not_localized

MAX_SHOWN = 300
"""Records listed at most (the last ones)."""
MAX_LINES = 6
"""Lines kept of a record that runs over several."""
_RECORD = re.compile(
    r"^(?P<time>\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),\d+ (?P<level>[A-Z]+)\s+"
    r"(?P<name>\S+): (?P<message>.*)$"
)
_SHOWN_LEVELS = ("WARNING", "ERROR", "CRITICAL")


@dataclass
class LogRecord:
    time: str
    level: str
    name: str
    lines: list[str]


def read_log(path: Path) -> tuple[list[LogRecord], int]:
    """(the warning and error records of the log at `path`, how many there are in all)."""
    records: list[LogRecord] = []
    current: LogRecord | None = None
    count = 0
    with open(path, encoding="utf-8", errors="replace") as file:
        for line in file:
            line = line.rstrip("\n")
            match = _RECORD.match(line)
            if match is None:
                if current is not None and len(current.lines) < MAX_LINES:
                    current.lines.append(line)
                continue
            current = None
            if match["level"] in _SHOWN_LEVELS:
                count += 1
                current = LogRecord(
                    match["time"], match["level"], match["name"], [match["message"]]
                )
                records.append(current)
                if len(records) > MAX_SHOWN:
                    records.pop(0)
    return records, count


def section_part(ctx: ReportContext) -> Markup:
    """The warnings, from the log when there is one."""
    if ctx.log is not None and ctx.log.is_file():
        records, count = read_log(ctx.log)
        errors = sum(r.level != "WARNING" for r in records)
        intro = (
            f"{count} records at warning level or above in {ctx.log} (every run it holds; rdc "
            f"logs its progress at this level too), {errors} errors among those shown"
            + (f"; the last {MAX_SHOWN}:" if count > MAX_SHOWN else ":")
        )
        head = tag("tr", join(tag("th", h) for h in ("time", "level", "from", "message")))
        rows = [
            tag(
                "tr",
                join(
                    [
                        tag("td", r.time),
                        tag("td", r.level),
                        tag("td", r.name),
                        tag("td", tag("pre", "\n".join(r.lines))),
                    ]
                ),
                class_="error" if r.level != "WARNING" else None,
            )
            for r in records
        ]
        return join(
            [paragraph(intro), tag("table", Markup(tag("thead", head) + tag("tbody", join(rows))))]
        )
    found = workspace_warnings(ctx)
    intro = "No --log file given: what the workspace says went wrong" + (
        ":" if found else ": nothing."
    )
    return join([paragraph(intro), tag("ul", join(tag("li", w) for w in found)) if found else ""])


def workspace_warnings(ctx: ReportContext) -> list[str]:
    """Warnings the files of the run record: pictures skipped, videos not localized."""
    workspace = ctx.layout.workspace
    found = []
    if workspace.unreadable_pictures.is_file():
        lines = workspace.unreadable_pictures.read_text().splitlines()
        found.append(
            f"{len(lines)} pictures could not be read and were skipped "
            f"({workspace.unreadable_pictures})"
        )
        found += [f"skipped: {line}" for line in lines[:20]]
    for video, why in read_not_localized(workspace.videos_not_localized).items():
        found.append(f"{video}: not localized ({why})")
    if ctx.run is not None and ctx.run.error is not None:
        found.append(f"the run stopped: {ctx.run.error}")
    return found
