"""The evaluation's plots, as PNG files (matplotlib's Agg backend: no display, no LaTeX).

- `depth_distributions.png`: distribution of the ground truth and of each estimate;
- `error_vs_gt_depth.png`, `error_vs_estimated_depth.png`: absolute error and absolute
  log error against depth, median with the 25-75 % band, per depth bin;
- `error_vs_fpv_distance.png` (with a flight path vector list): the same against the
  distance (pixels) to the flight path vector, up to 1000 px;
- `error_map_<algorithm>.png`: mean absolute error and mean log error at each pixel;
- `difference_distributions.png`: distribution of the difference (estimate - ground
  truth, metres) and of the log difference, over every pixel, one line per estimate (the
  original's global histograms);
- `difference_per_gt_depth_<algorithm>.png`: the same in `GT_BINS` bins of ground-truth
  depth of equal width (the original's GT-wise histograms): where the errors grow with
  depth, the lines widen; where log errors are alike at every depth, the lower lines
  coincide.

The distributions are drawn from the evaluation's samples of each frame's pixels
(`EvaluationOptions.plot_samples_per_image`), the metrics from every pixel.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from evaluation_toolkit.evaluation import EvaluationResult

FloatArray = NDArray[np.float64]
N_BINS = 30
GT_BINS = 4
"""Ground-truth depth bins of the GT-wise difference distributions (the original's 4)."""
DIFFERENCE_BINS = 100
MAX_FPV_DISTANCE_PX = 1000.0


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def binned_quantiles(
    x: FloatArray,
    y: FloatArray,
    n_bins: int = N_BINS,
    quantiles: tuple[float, ...] = (0.25, 0.5, 0.75),
) -> tuple[FloatArray, FloatArray]:
    """Bin centres (of bins with data) and the `quantiles` of `y` in each (bins x quantiles)."""
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size == 0:
        return np.zeros(0), np.zeros((0, len(quantiles)))
    edges = np.linspace(x.min(), x.max() + 1e-9, n_bins + 1)
    ids = np.clip(np.digitize(x, edges) - 1, 0, n_bins - 1)
    centres, values = [], []
    for b in range(n_bins):
        in_bin = y[ids == b]
        if in_bin.size:
            centres.append(0.5 * (edges[b] + edges[b + 1]))
            values.append(np.quantile(in_bin, quantiles))
    return np.array(centres), np.array(values)


def safe_name(name: str) -> str:
    """`name` (an algorithm's) as a part of a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _save(plt: Any, fig: Any, path: Path, legend_axes: Any = ()) -> Path:
    """Lay `fig` out, with a legend on each of `legend_axes`, write it at `path`, close it."""
    for ax in legend_axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _quantile_plot(result: EvaluationResult, against: str, path: Path, xlabel: str) -> Path:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 7))
    for algorithm in result.algorithms:
        g, e, fpv = algorithm.sampled()
        x = {"gt": g, "estimate": e, "fpv": fpv}[against]
        if against == "fpv":
            near = x < MAX_FPV_DISTANCE_PX
            x, g, e = x[near], g[near], e[near]
        errors = (np.abs(e - g), np.abs(np.log(e) - np.log(g)))
        for ax, error in zip(axes, errors, strict=True):
            centres, q = binned_quantiles(x, error)
            if centres.size == 0:
                continue
            (line,) = ax.plot(centres, q[:, 1], label=algorithm.name)
            ax.fill_between(centres, q[:, 0], q[:, 2], color=line.get_color(), alpha=0.15)
    axes[0].set_ylabel("absolute error (m)")
    axes[1].set_ylabel("absolute log error")
    axes[1].set_xlabel(xlabel)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(plt, fig, path, axes)


def _distribution(ax: Axes, values: FloatArray, bins: FloatArray, label: str) -> None:
    counts, edges = np.histogram(values, bins=bins)
    density = counts / max(counts.sum(), 1)
    ax.plot(0.5 * (edges[1:] + edges[:-1]), density, label=label)


def plot_all(result: EvaluationResult, output_dir: Path) -> list[Path]:
    """Write every plot of the module docstring in `output_dir`; returns the files."""
    plt = _pyplot()
    written: list[Path] = []
    samples = [a.sampled() for a in result.algorithms]
    everything = np.concatenate([np.concatenate([g, e]) for g, e, _ in samples])
    if everything.size == 0:
        return written
    bins = np.linspace(everything.min(), everything.max() + 1e-9, 101)

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    _distribution(axes[0], samples[0][0], bins, "ground truth")
    for algorithm, (_, e, _) in zip(result.algorithms, samples, strict=True):
        _distribution(axes[1], e, bins, algorithm.name)
    axes[0].set_title("ground-truth depth distribution")
    axes[1].set_title("estimated depth distribution")
    axes[1].set_xlabel("depth (m)")
    written.append(_save(plt, fig, output_dir / "depth_distributions.png", axes))

    written.append(
        _quantile_plot(result, "gt", output_dir / "error_vs_gt_depth.png", "ground-truth depth (m)")
    )
    written.append(
        _quantile_plot(
            result, "estimate", output_dir / "error_vs_estimated_depth.png", "estimated depth (m)"
        )
    )
    if result.has_fpv:
        written.append(
            _quantile_plot(
                result,
                "fpv",
                output_dir / "error_vs_fpv_distance.png",
                "distance to the flight path vector (px)",
            )
        )
    for algorithm in result.algorithms:
        if algorithm.error_map_count is None or algorithm.error_map_sum is None:
            continue
        assert algorithm.log_error_map_sum is not None
        grid_shape = _grid_shape(result, algorithm.error_map_count.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_error = (algorithm.error_map_sum / algorithm.error_map_count).reshape(grid_shape)
            mean_log = (algorithm.log_error_map_sum / algorithm.error_map_count).reshape(grid_shape)
        fig, axes = plt.subplots(2, 1, figsize=(8, 8))
        for ax, values, title in (
            (axes[0], mean_error, "mean absolute error (m) per pixel"),
            (axes[1], mean_log, "mean log error (log estimate - log gt) per pixel"),
        ):
            shown = ax.imshow(values)
            ax.set_title(title)
            fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.04)
        written.append(_save(plt, fig, output_dir / f"error_map_{safe_name(algorithm.name)}.png"))
    written += _difference_plots(plt, result, samples, output_dir)
    return written


def _difference_plots(
    plt: Any,
    result: EvaluationResult,
    samples: list[tuple[FloatArray, FloatArray, FloatArray]],
    output_dir: Path,
) -> list[Path]:
    """`difference_distributions.png` and each `difference_per_gt_depth_<algorithm>.png`."""
    everywhere = [(a.name, g, e) for a, (g, e, _) in zip(result.algorithms, samples, strict=True)]
    written = [
        _difference_figure(
            plt, "difference distribution, every pixel", everywhere,
            output_dir / "difference_distributions.png",
        )
    ]  # fmt: skip
    gts = np.concatenate([g for g, _, _ in samples])
    if gts.size == 0:
        return written
    edges = np.linspace(gts.min(), gts.max(), GT_BINS + 1)
    for name, g, e in everywhere:
        bins = [((g >= low) & (g <= high), f"ground truth {low:.1f}-{high:.1f} m")
                for low, high in itertools.pairwise(edges)]  # fmt: skip
        written.append(
            _difference_figure(
                plt,
                f"{name}: difference distribution per ground-truth depth",
                [(label, g[inside], e[inside]) for inside, label in bins],
                output_dir / f"difference_per_gt_depth_{safe_name(name)}.png",
            )
        )
    return written


def _difference_figure(
    plt: Any, title: str, lines: list[tuple[str, FloatArray, FloatArray]], path: Path
) -> Path:
    """One line per (label, ground truth, estimates) of `lines`: the distribution of the
    difference above, of the log difference below."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 6))
    for label, g, e in lines:
        if g.size:
            _histogram_line(axes[0], e - g, label)
            _histogram_line(axes[1], np.log(e) - np.log(g), label)
    axes[0].set_xlabel("estimate - ground truth (m)")
    axes[1].set_xlabel("log(estimate) - log(ground truth)")
    axes[0].set_title(title)
    return _save(plt, fig, path, axes)


def _histogram_line(ax: Axes, values: FloatArray, label: str) -> None:
    """The distribution of `values` (share of them per bin) as a line (over 1e-6 at least:
    values all but equal still get their bins)."""
    low, high = float(values.min()), float(values.max())
    middle, half = 0.5 * (low + high), max(0.5 * (high - low), 5e-7)
    counts, edges = np.histogram(values, bins=DIFFERENCE_BINS, range=(middle - half, middle + half))
    ax.plot(0.5 * (edges[1:] + edges[:-1]), counts / max(counts.sum(), 1), label=label)


def _grid_shape(result: EvaluationResult, size: int) -> tuple[int, int]:
    shape = result.error_map_shape
    if shape is None or shape[0] * shape[1] != size:
        raise ValueError(f"{shape=} does not hold {size} pixels")
    return shape
