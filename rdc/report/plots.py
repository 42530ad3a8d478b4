"""Figures of the report: matplotlib's `Figure` drawn by the Agg canvas, saved as PNG.

No pyplot: no global figure list to leak, no display needed, nothing shared between runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

DPI = 100
"""Pixels per inch of the PNG files: a 9 x 4 inch figure is 900 x 400 pixels."""

STATE_COLOURS = {
    "localized": "#2e7d32",
    "interpolated": "#f57c00",
    "not registered": "#c62828",
}
"""Colours of the frame states, the same in every figure."""


def new_figure(width_in: float, height_in: float, rows: int = 1, **subplots: Any) -> Any:
    """A `Figure` of that size in inches, with `rows` axes; returns (figure, axes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, 1, **subplots)
    return figure, axes


def save(figure: Any, folder: Path, name: str) -> str:
    """Write `figure` as `folder/name` (PNG) and return `name`, the page's link to it."""
    figure.savefig(folder / name, dpi=DPI, format="png")
    figure.clear()
    return name


def safe_name(text: str) -> str:
    """`text` as a file name part: letters, digits, `-` and `_` kept, the rest `_`."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)
