"""Scoring depth estimates against the dataset's ground truth (`depth_evaluation`).

```
depth_evaluation --dataset_root DIR --est_depth A.npz [B.npz ...] --algorithm_names A [B ...]
    --evaluation_list_path DIR/test_files.txt [--flight_path_vector_list DIR/fpv.txt]
    --output_dir OUT [--min_depth 0.01] [--max_depth 250] [--scale_invariant]
    [--mask_path MASK.npy]
```

Each `.npz` maps every path of the evaluation list to an H x W float32 estimate
(metres); an estimate of another size than its ground truth is resized to it
(bilinear). A pixel is evaluated when its ground truth is finite and within
`(min_depth, max_depth)` and the mask (a boolean H x W `.npy`, False = discard)
keeps it; estimates are clipped to `[min_depth, max_depth]`, and with
`scale_invariant` multiplied per frame by `median(gt) / median(estimate)`.

Writes `OUT/results.csv` (columns `algorithm`, `averaging`, then the metrics of
`evaluation_toolkit.metrics.METRICS`; one row per algorithm and averaging: `pooled`,
`per_image`, `norm`, `lognorm`), `OUT/results.md` (the same table in Markdown, also
printed), PNG plots (`evaluation_toolkit.plots`), and `OUT/results.html`, a page with
the tables, the spread of the per-image metrics and the plots
(`evaluation_toolkit.html_page`). Metrics are exact; plots of
distributions and quantiles use a random sample of at most `plot_samples_per_image`
pixels per frame.
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib.npyio import NpzFile
from numpy.typing import NDArray
from PIL import Image
from tqdm import tqdm

from evaluation_toolkit.dataset import EvaluationError, gt_path, read_fpv, read_list
from evaluation_toolkit.metrics import AVERAGINGS, METRICS, MetricAccumulator, pixel_quantities
from evaluation_toolkit.samples import write_samples

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class EvaluationOptions:
    min_depth: float = 1e-2
    """Ground truth at or below this (metres) is discarded; estimates are clipped to it."""
    max_depth: float = 250.0
    """Ground truth at or above this (metres) is discarded; estimates are clipped to it."""
    scale_invariant: bool = False
    """Scale each estimate by the ratio of medians (ground truth / estimate) per frame."""
    mask_path: Path | None = None
    plot_samples_per_image: int = 20000
    seed: int = 0


@dataclass
class AlgorithmStatistics:
    """What the evaluation keeps of one algorithm: exact metrics, samples for the plots."""

    name: str
    metrics: MetricAccumulator = field(default_factory=MetricAccumulator)
    samples_gt: list[FloatArray] = field(default_factory=list)
    samples_estimate: list[FloatArray] = field(default_factory=list)
    samples_fpv_distance: list[FloatArray] = field(default_factory=list)
    error_map_sum: FloatArray | None = None
    log_error_map_sum: FloatArray | None = None
    error_map_count: FloatArray | None = None

    def sampled(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Sampled ground truth, estimates and distance to the flight path vector (px)."""
        if not self.samples_gt:
            empty = np.zeros(0)
            return empty, empty, empty
        return (
            np.concatenate(self.samples_gt),
            np.concatenate(self.samples_estimate),
            np.concatenate(self.samples_fpv_distance),
        )


@dataclass
class EvaluationResult:
    algorithms: list[AlgorithmStatistics]
    has_fpv: bool
    error_map_shape: tuple[int, int] | None = None
    """(H, W) of the per-pixel error maps: the first ground truth's size."""

    def rows(self) -> list[dict[str, str | float]]:
        """One row per algorithm and averaging: `algorithm`, `averaging`, the metrics."""
        table: list[dict[str, str | float]] = []
        for algorithm in self.algorithms:
            results = algorithm.metrics.results()
            for averaging in AVERAGINGS:
                table.append(
                    {"algorithm": algorithm.name, "averaging": averaging, **results[averaging]}
                )
        return table


def _resize(estimate: NDArray[np.float32], shape: tuple[int, ...]) -> NDArray[np.float32]:
    h, w = shape
    image = Image.fromarray(np.ascontiguousarray(estimate, dtype=np.float32), mode="F")
    return np.asarray(image.resize((w, h), Image.Resampling.BILINEAR), dtype=np.float32)


def valid_pixels(
    gt: NDArray[np.floating],
    estimate: NDArray[np.floating],
    options: EvaluationOptions,
    mask: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """The evaluated pixels of one frame: (valid mask, their ground truth, their estimates)."""
    if estimate.shape != gt.shape:
        estimate = _resize(np.asarray(estimate, dtype=np.float32), gt.shape)
    estimate = np.nan_to_num(
        np.asarray(estimate, dtype=np.float64), nan=options.max_depth, posinf=options.max_depth
    )
    estimate = np.clip(estimate, options.min_depth, options.max_depth)
    valid = np.isfinite(gt) & (gt > options.min_depth) & (gt < options.max_depth)
    if mask is not None:
        valid &= mask
    g = np.asarray(gt[valid], dtype=np.float64)
    e = estimate[valid]
    if options.scale_invariant and g.size:
        e = e * (np.median(g) / np.median(e))
    return valid, g, e


def _load_estimates(path: Path, test_files: Sequence[str]) -> NpzFile:
    if not Path(path).is_file():
        raise EvaluationError(f"{path}: no such file")
    estimates = np.load(path)
    missing = [f for f in test_files if f not in estimates.files]
    if missing:
        raise EvaluationError(
            f"{path}: no estimate for {len(missing)} of the {len(test_files)} evaluation frames "
            f"(e.g. {missing[0]}); its keys must be the paths of the evaluation list"
        )
    return estimates


def evaluate(
    dataset_root: Path,
    estimates: dict[str, Path],
    test_files: Sequence[str],
    fpv_px: FloatArray | None = None,
    options: EvaluationOptions | None = None,
) -> EvaluationResult:
    """Score every algorithm of `estimates` (`{name: npz path}`) on `test_files`."""
    options = options or EvaluationOptions()
    dataset_root = Path(dataset_root)
    mask = None
    if options.mask_path is not None:
        mask = np.load(options.mask_path).astype(bool)
    rng = np.random.default_rng(options.seed)
    loaded = {name: _load_estimates(path, test_files) for name, path in estimates.items()}
    stats = {name: AlgorithmStatistics(name) for name in estimates}
    grid: tuple[int, int] | None = None
    for i, file in enumerate(tqdm(test_files, desc="evaluation", unit="frame")):
        path = gt_path(dataset_root, file)
        if not path.is_file():
            raise EvaluationError(f"{path}: no ground truth for the evaluation frame {file}")
        gt = np.load(path)
        if mask is not None and mask.shape != gt.shape:
            raise EvaluationError(
                f"{options.mask_path}: mask is {mask.shape}, ground truth {path} is {gt.shape}"
            )
        grid = grid or (int(gt.shape[0]), int(gt.shape[1]))
        ys, xs = np.indices(gt.shape)
        for name, npz in loaded.items():
            valid, g, e = valid_pixels(gt, npz[file], options, mask)
            stat = stats[name]
            stat.metrics.add_image(e, g)
            if g.size == 0:
                continue
            x, y = xs[valid], ys[valid]
            if fpv_px is not None:
                # Pixel centres are at +0.5 (COLMAP convention, like the flight path vector).
                distance = np.hypot(x + 0.5 - fpv_px[i, 0], y + 0.5 - fpv_px[i, 1])
            else:
                distance = np.full(g.shape, np.nan)
            take = (
                rng.choice(g.size, options.plot_samples_per_image, replace=False)
                if g.size > options.plot_samples_per_image
                else slice(None)
            )
            stat.samples_gt.append(g[take])
            stat.samples_estimate.append(e[take])
            stat.samples_fpv_distance.append(distance[take])
            _add_to_error_map(stat, grid, gt.shape, x, y, g, e)
    return EvaluationResult(list(stats.values()), has_fpv=fpv_px is not None, error_map_shape=grid)


def _add_to_error_map(
    stat: AlgorithmStatistics,
    grid: tuple[int, int],
    shape: tuple[int, ...],
    x: NDArray[np.intp],
    y: NDArray[np.intp],
    g: FloatArray,
    e: FloatArray,
) -> None:
    """Accumulate per-pixel errors on `grid` (frames of another size are mapped onto it)."""
    h, w = grid
    if stat.error_map_sum is None or stat.log_error_map_sum is None or stat.error_map_count is None:
        stat.error_map_sum, stat.log_error_map_sum = np.zeros(h * w), np.zeros(h * w)
        stat.error_map_count = np.zeros(h * w)
    gx = np.minimum((x * w) // shape[1], w - 1)
    gy = np.minimum((y * h) // shape[0], h - 1)
    flat = gy * w + gx
    quantities = pixel_quantities(e, g)
    stat.error_map_sum += np.bincount(flat, quantities[:, 0], minlength=h * w)
    stat.log_error_map_sum += np.bincount(flat, quantities[:, 6], minlength=h * w)
    stat.error_map_count += np.bincount(flat, minlength=h * w)


# --------------------------------------------------------------------------- results


def results_csv(result: EvaluationResult) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(
        buffer, fieldnames=["algorithm", "averaging", *METRICS], lineterminator="\n"
    )
    writer.writeheader()
    for row in result.rows():
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue()


def results_markdown(result: EvaluationResult) -> str:
    header = ["Algorithm", "Averaging", *METRICS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in result.rows():
        values = [f"{row[m]:.4f}" for m in METRICS]
        lines.append(f"| {row['algorithm']} | {row['averaging']} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def write_results(result: EvaluationResult, output_dir: Path, plots: bool = True) -> list[Path]:
    """`results.csv`, `results.md`, (with `plots`) the PNG plots, and `results.html`, the page
    showing them all (`evaluation_toolkit.html_page`), in `output_dir`."""
    from evaluation_toolkit.html_page import plot_per_image, results_html

    output_dir.mkdir(parents=True, exist_ok=True)
    written = [output_dir / "results.csv", output_dir / "results.md"]
    written[0].write_text(results_csv(result))
    written[1].write_text(results_markdown(result))
    figures: list[Path] = []
    if plots:
        from evaluation_toolkit.plots import plot_all

        per_image = plot_per_image(result, output_dir)
        figures = ([per_image] if per_image is not None else []) + plot_all(result, output_dir)
    written += figures
    written.append(output_dir / "results.html")
    written[-1].write_text(results_html(result, figures), encoding="utf-8")
    return written


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="Evaluate depth estimates against the ground truth of an rdc dataset, "
        "overall, per depth and with respect to the flight path vector.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--dataset_root", type=Path, required=True, metavar="DIR")
    p.add_argument(
        "--est_depth",
        type=Path,
        nargs="+",
        required=True,
        metavar="NPZ",
        help="estimates, one npz per algorithm, keyed by the evaluation list's paths",
    )
    p.add_argument(
        "--algorithm_names",
        "--names",
        nargs="+",
        default=None,
        metavar="NAME",
        help="one name per --est_depth file (default: the file names)",
    )
    p.add_argument(
        "--evaluation_list_path",
        "--eval",
        type=Path,
        required=True,
        metavar="FILE",
        help="test_files.txt",
    )
    p.add_argument(
        "--flight_path_vector_list",
        "--fpv",
        type=Path,
        default=None,
        metavar="FILE",
        help="fpv.txt, for the error against the distance to the flight path vector",
    )
    p.add_argument(
        "--output_dir",
        "--output_figures",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the results, plots and samples go (--output_figures: the original's "
        "name); without it the results are printed only",
    )
    p.add_argument("--min_depth", type=float, default=1e-2, metavar="M")
    p.add_argument("--max_depth", type=float, default=250.0, metavar="M")
    p.add_argument(
        "--scale_invariant",
        action="store_true",
        help="scale each estimate by the ratio of medians",
    )
    p.add_argument(
        "--mask_path",
        "--depth_mask",
        type=Path,
        default=None,
        metavar="NPY",
        help="boolean H x W array: False discards the pixel in every frame",
    )
    p.add_argument("--no_plots", action="store_true", help="only write the results tables")
    p.add_argument(
        "--output_samples",
        type=int,
        default=0,
        metavar="N",
        help="N evaluation frames drawn at random: image, ground truth and every estimate "
        "colored alike, in OUTPUT_DIR/samples",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    names = args.algorithm_names or [p.stem for p in args.est_depth]
    try:
        if len(names) != len(args.est_depth):
            raise EvaluationError(
                f"{len(args.est_depth)} --est_depth files but {len(names)} --algorithm_names"
            )
        if len(set(names)) != len(names):
            raise EvaluationError(f"--algorithm_names must be distinct: {names}")
        if args.output_samples < 0:
            raise EvaluationError(f"--output_samples must be >= 0, not {args.output_samples}")
        if args.output_samples and args.output_dir is None:
            raise EvaluationError("--output_samples needs --output_dir (or --output_figures)")
        test_files = read_list(args.evaluation_list_path)
        if not test_files:
            raise EvaluationError(f"{args.evaluation_list_path}: empty evaluation list")
        fpv = (
            read_fpv(args.flight_path_vector_list, len(test_files))
            if args.flight_path_vector_list is not None
            else None
        )
        options = EvaluationOptions(
            min_depth=args.min_depth,
            max_depth=args.max_depth,
            scale_invariant=args.scale_invariant,
            mask_path=args.mask_path,
        )
        result = evaluate(
            args.dataset_root,
            dict(zip(names, args.est_depth, strict=True)),
            test_files,
            fpv,
            options,
        )
        if args.output_dir is not None:
            write_results(result, args.output_dir, plots=not args.no_plots)
            write_samples(
                args.dataset_root,
                dict(zip(names, args.est_depth, strict=True)),
                test_files,
                args.output_samples,
                args.max_depth,
                args.output_dir,
            )
    except EvaluationError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(results_markdown(result))
    return 0
