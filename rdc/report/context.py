"""What every section of the report reads: the run's folders, and what the run said."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rdc.layout import Layout
from rdc.markers import StepReport
from rdc.pipelines.tables import Step


@dataclass(frozen=True)
class RunInfo:
    """What the script that just ran knows and the folders do not: its steps, what each did
    this time, and the error it stopped on."""

    steps: Sequence[Step]
    state_folder: Path
    """Where its step markers are (`Workspace/.rdc` or its `picture_localization`)."""
    reports: Sequence[StepReport]
    error: str | None = None


@dataclass
class ReportContext:
    """One report being written: the three trees, the folder it is written in, the options
    that point to more (the log, the truth), and what the sections found missing."""

    layout: Layout
    out: Path
    """The folder being written (a temporary sibling of the report folder)."""
    log: Path | None = None
    truth: Path | None = None
    input_folder: Path | None = None
    run: RunInfo | None = None
    missing: list[str] = field(default_factory=list)
    glance: list[tuple[str, str]] = field(default_factory=list)
    """(what, how it went) rows of the page's first table, added by the sections."""
    cache: dict[str, Any] = field(default_factory=dict)

    def note_missing(self, what: str) -> None:
        """Record `what` for the page's list of what is missing or not done."""
        if what not in self.missing:
            self.missing.append(what)

    def at_a_glance(self, what: str, result: str) -> None:
        """Add a row to the page's first table."""
        self.glance.append((what, result))

    def registration(self) -> np.ndarray | None:
        """`matrix_thorough.txt` (reconstruction -> lidar), or None when absent or unreadable."""
        if "registration" not in self.cache:
            path = self.layout.workspace.matrix_thorough
            matrix = None
            if path.is_file() and path.read_text().strip():
                try:
                    values = np.loadtxt(path, dtype=np.float64).reshape(-1)
                    if values.size == 16 and np.isfinite(values).all():
                        matrix = values.reshape(4, 4)
                except ValueError:
                    matrix = None
            self.cache["registration"] = matrix
        result: np.ndarray | None = self.cache["registration"]
        return result
