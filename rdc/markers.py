"""The records a run leaves in its state folder (`rdc.layout.RunState`), and what the runner
did with each step.

- `Marker`: a step's marker, `Workspace/.rdc/steps/<NN>_<key>.json`, or a unit's (a
  video's), in `<NN>_<key>/`: the options, the inputs' fingerprint, the digest of the
  earlier steps' markers, the outputs;
- `UnitTracker`: the resume bookkeeping of one step's units, which a stage's library
  function is handed (`Context.units()` in the step's adapter) to skip and record its videos;
- the pipeline record, `Workspace/.rdc/pipeline.json` (`write_pipeline_record`,
  `recorded_pipeline`): which pipeline's steps the markers are of;
- `StepReport`: what a run did with a step (done, skipped, already done), for the summary
  and the report.

The engine (`rdc.steps`) writes them; the report, the stages and the drivers read them
without importing the engine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from rdc.fsutil import write_text_atomic
from rdc.layout import RunState
from rdc.step_options import jsonable

logger = logging.getLogger(__name__)

MARKER_VERSION = 1
PIPELINE_RECORD_VERSION = 1


class Marked(Protocol):
    """What has a marker: a step (`rdc.steps.Step`)."""

    @property
    def marker_name(self) -> str: ...


def folder_fingerprint(root: Path) -> str:
    """A digest of every file's relative path, size and modification time under `root`."""
    digest = hashlib.sha256()
    if root.exists():
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            for name in sorted(filenames):
                path = Path(dirpath) / name
                stat = path.stat()
                rel = path.relative_to(root).as_posix()
                digest.update(f"{rel}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()


def digest(text: str) -> str:
    """The sha256 of `text`, in hex."""
    return hashlib.sha256(text.encode()).hexdigest()


def inputs_fingerprint(root: Path, folders: Sequence[str]) -> str:
    """A digest of `folder_fingerprint` of each of `folders` under `root` ("" for none)."""
    if not folders:
        return ""
    return digest("\n".join(f"{f}:{folder_fingerprint(root / f)}" for f in folders))


@dataclass
class Marker:
    step: int
    key: str
    options: dict[str, Any]
    inputs: str
    upstream: str
    outputs: list[str]
    started: float
    duration_s: float
    version: int = MARKER_VERSION

    def dumps(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True) + "\n"

    @classmethod
    def load(cls, path: Path) -> Marker | None:
        """The marker at `path`, or None if absent or unreadable (then the step is redone)."""
        try:
            data = json.loads(path.read_text())
            if data.get("version") != MARKER_VERSION:
                return None
            return cls(**data)
        except (OSError, ValueError, TypeError):
            return None


@dataclass
class StepReport:
    number: int
    title: str
    status: str  # "done", "skipped", "already done"
    duration_s: float = 0.0
    reason: str = ""


@dataclass
class UnitTracker:
    """Resume bookkeeping of the units (videos) of one step.

    Usage, inside a step:

        units = ctx.units(step)
        for video in videos:
            if units.is_done(video.stem, options=..., outputs=[...]):
                continue
            ...  # work, written atomically
            units.mark_done(video.stem, outputs=[...])
    """

    folder: Path
    resume: bool
    upstream: str
    options: dict[str, Any]
    keep_done: bool = False
    """Keep a unit done before with the same options although an earlier step changed
    (`--add_new_videos`: the videos already there are not redone); its marker is then
    re-stamped on the current earlier steps."""

    def _path(self, unit: str) -> Path:
        safe = unit.replace(os.sep, "__")
        return self.folder / f"{safe}.json"

    def is_done(self, unit: str, extra_options: dict[str, Any] | None = None) -> bool:
        """True when resuming and `unit` finished before with the same options and upstream."""
        options = {**self.options, **jsonable(extra_options or {})}
        marker = Marker.load(self._path(unit))
        if not self.resume or marker is None:
            self._path(unit).unlink(missing_ok=True)
            return False
        kept = self.keep_done and marker.options == options
        if marker.options != options or (marker.upstream != self.upstream and not kept):
            logger.info("redoing %s: its options or an earlier step changed", unit)
            self._path(unit).unlink(missing_ok=True)
            return False
        if not all(Path(p).exists() for p in marker.outputs):
            logger.info("redoing %s: some of its outputs are missing", unit)
            self._path(unit).unlink(missing_ok=True)
            return False
        if marker.upstream != self.upstream:
            logger.info("%s done before, kept (--add_new_videos)", unit)
            marker.upstream = self.upstream
            write_text_atomic(self._path(unit), marker.dumps())
        else:
            logger.info("%s already done, skipped", unit)
        return True

    def mark_done(
        self,
        unit: str,
        outputs: Iterable[Path] = (),
        extra_options: dict[str, Any] | None = None,
        started: float | None = None,
    ) -> None:
        now = time.time()
        marker = Marker(
            step=-1,
            key=unit,
            options={**self.options, **jsonable(extra_options or {})},
            inputs="",
            upstream=self.upstream,
            outputs=[str(p) for p in outputs],
            started=started if started is not None else now,
            duration_s=now - started if started is not None else 0.0,
        )
        write_text_atomic(self._path(unit), marker.dumps())


def write_pipeline_record(state_folder: Path, pipeline: str, steps: Sequence[Marked]) -> None:
    """Record in `state_folder` that `pipeline` ran there, with its steps' markers' names
    (`RunState.pipeline_record`, written atomically; left untouched when it says so already)."""
    record = {
        "pipeline": pipeline,
        "steps": [step.marker_name for step in steps],
        "version": PIPELINE_RECORD_VERSION,
    }
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    path = RunState(state_folder).pipeline_record
    try:
        if path.read_text() == text:
            return
    except OSError:
        pass
    write_text_atomic(path, text)


def recorded_pipeline(state_folder: Path) -> str | None:
    """The name of the pipeline that ran last in `state_folder` (`write_pipeline_record`);
    None when there is no record (a workspace of an earlier version) or it is unreadable."""
    try:
        record = json.loads(RunState(state_folder).pipeline_record.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("version") != PIPELINE_RECORD_VERSION:
        return None
    name = record.get("pipeline")
    return name if isinstance(name, str) and name else None
