"""`results.html`: the evaluation as a page, beside `results.csv` (`write_results`).

Self-contained: its style is inline, it has no script and nothing from the network; its
plots are the PNG files beside it (`evaluation_toolkit.plots`) and
`per_image_distributions.png`, the spread of the per-image metrics (box plots, one per
algorithm). It holds one table per algorithm (its metrics under every averaging, as in
`results.csv`), the quantiles of its per-image metrics, and the plots.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from evaluation_toolkit.metrics import AVERAGINGS, METRICS

if TYPE_CHECKING:
    from evaluation_toolkit.evaluation import EvaluationResult

DISTRIBUTION_METRICS = ("AbsRel", "StdLog", "SILog", "a1")
"""The per-image metrics whose spread the page shows."""
QUANTILES = (0.0, 0.25, 0.5, 0.75, 1.0)
PLOT_CAPTIONS = {
    "per_image_distributions.png": "Per-image metrics: the spread over the evaluation frames "
    "(box: 25-75 %, line: median, whiskers: 1.5 times the box, points beyond).",
    "depth_distributions.png": "Distribution of the ground-truth depth and of each estimate.",
    "error_vs_gt_depth.png": "Absolute error (m) and absolute log error against the "
    "ground-truth depth (m): median and 25-75 % band per depth bin.",
    "error_vs_estimated_depth.png": "The same against the estimated depth (m).",
    "error_vs_fpv_distance.png": "The same against the distance (pixels) to the flight path "
    "vector.",
}
STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:0 auto;padding:0 1.5em 3em;"
    "color:#1d2327}table{border-collapse:collapse;margin:.5em 0 1.2em;font-size:.92em}"
    "th,td{border:1px solid #d0d7de;padding:.25em .6em}th{background:#f6f8fa;text-align:left}"
    "td{text-align:right;font-variant-numeric:tabular-nums}td:first-child{text-align:left}"
    "img{max-width:100%;border:1px solid #d0d7de}figcaption{color:#57606a;font-size:.9em}"
    "h2{border-bottom:2px solid #d0d7de;margin-top:2em}"
)


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    head = "".join(f"<th>{_esc(h)}</th>" for h in headers)
    body = "".join(
        "<tr>" + "".join(f"<td>{_esc(cell)}</td>" for cell in row) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _value(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.4g}"


def plot_per_image(result: EvaluationResult, output_dir: Path) -> Path | None:
    """`per_image_distributions.png`; None when no algorithm has an evaluated image."""
    if not any(a.metrics.num_images for a in result.algorithms):
        return None
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(10, 2.6 * len(DISTRIBUTION_METRICS)), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(DISTRIBUTION_METRICS), 1)
    names = [a.name for a in result.algorithms]
    for ax, metric in zip(axes, DISTRIBUTION_METRICS, strict=True):
        values = [[image[metric] for image in a.metrics.per_image] for a in result.algorithms]
        data = [v if v else [np.nan] for v in values]
        try:
            ax.boxplot(data, orientation="horizontal")
        except TypeError:  # matplotlib before 3.10
            ax.boxplot(data, vert=False)
        ax.set_yticks(range(1, len(names) + 1), names)
        unit = "share of pixels" if metric == "a1" else "per image, no unit"
        ax.set_xlabel(f"{metric} ({unit})")
        ax.grid(True, axis="x", alpha=0.3)
    path = output_dir / "per_image_distributions.png"
    figure.savefig(path, dpi=100)
    return path


def results_html(result: EvaluationResult, plots: Sequence[Path] = ()) -> str:
    """The page (see the module docstring); `plots` are PNG files beside it."""
    parts = ["<h1>Depth evaluation</h1>"]
    for algorithm in result.algorithms:
        results = algorithm.metrics.results()
        parts.append(f"<h2>{_esc(algorithm.name)}</h2>")
        parts.append(
            f"<p>{algorithm.metrics.num_images} evaluated images, "
            f"{algorithm.metrics.num_pixels:,} pixels.</p>"
        )
        rows = [
            [averaging, *(_value(results[averaging][m]) for m in METRICS)]
            for averaging in AVERAGINGS
        ]
        parts.append(_table(["averaging", *METRICS], rows))
        per_image = algorithm.metrics.per_image
        if per_image:
            rows = [
                [
                    metric,
                    *(
                        _value(float(np.quantile([i[metric] for i in per_image], q)))
                        for q in QUANTILES
                    ),
                ]
                for metric in METRICS
            ]
            parts.append("<p>The per-image metrics over its images:</p>")
            parts.append(_table(["metric", "min", "25 %", "median", "75 %", "max"], rows))
    if plots:
        parts.append("<h2>Plots</h2>")
        for plot in plots:
            caption = PLOT_CAPTIONS.get(plot.name, "")
            if plot.name.startswith("error_map_"):
                caption = "Mean absolute error (m) and mean log error at each pixel: " + (
                    plot.stem.removeprefix("error_map_")
                )
            parts.append(
                f'<figure><img src="{_esc(plot.name)}" alt="{_esc(plot.stem)}">'
                f"<figcaption>{_esc(caption)}</figcaption></figure>"
            )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<link rel="icon" href="data:,">\n<title>Depth evaluation</title>\n'
        f"<style>{STYLE}</style>\n</head>\n<body>\n" + "\n".join(parts) + "\n</body>\n</html>\n"
    )
