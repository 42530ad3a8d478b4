"""Depth error metrics, and their averaging over pixels, images and ground-truth depth bins.

Every metric is a function of means of per-pixel quantities (`QUANTITIES`), with
`e` the estimated and `g` the ground-truth depth (metres) of a valid pixel:

| metric | definition |
| --- | --- |
| AbsDiff | mean abs(e - g) |
| StdDiff | sqrt(mean (e - g)^2)  (RMSE) |
| AbsRel | mean abs(e - g) / g |
| SqRel | mean (e - g)^2 / g |
| StdRel | sqrt(mean ((e - g) / g)^2) |
| AbsLog | mean abs(log e - log g) |
| StdLog | sqrt(mean (log e - log g)^2)  (RMSE log) |
| SILog | sqrt(mean d^2 - (mean d)^2), d = log e - log g  (scale-invariant log error) |
| a1, a2, a3 | share of pixels with max(e / g, g / e) < 1.25, 1.25^2, 1.25^3 |

Averagings (`AVERAGINGS`):

- `pooled`: means over all valid pixels of all images;
- `per_image`: each metric computed per image, then averaged over the images;
- `norm`: the original's "-Norm": means per ground-truth depth bin (`round(g)`, 1 m),
  then averaged over the bins, so every depth range weighs the same;
- `lognorm`: the original's "-LogNorm": the same with bins of `round(10 log g) / 10`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

METRICS = (
    "AbsDiff",
    "StdDiff",
    "AbsRel",
    "SqRel",
    "StdRel",
    "AbsLog",
    "StdLog",
    "SILog",
    "a1",
    "a2",
    "a3",
)
QUANTITIES = (
    "absdiff",
    "sqdiff",
    "absrel",
    "sqrel",
    "relsq",
    "abslog",
    "logdiff",
    "logsq",
    "a1",
    "a2",
    "a3",
)
AVERAGINGS = ("pooled", "per_image", "norm", "lognorm")
LOG_BINS_PER_UNIT = 10
"""`lognorm` bins are `round(10 log g) / 10`."""


def pixel_quantities(estimate: FloatArray, gt: FloatArray) -> FloatArray:
    """Per-pixel quantities (N x len(QUANTITIES)) of valid pixels (both positive, metres)."""
    diff = estimate - gt
    log_diff = np.log(estimate) - np.log(gt)
    ratio = np.maximum(estimate / gt, gt / estimate)
    columns = (
        np.abs(diff),
        diff**2,
        np.abs(diff) / gt,
        diff**2 / gt,
        (diff / gt) ** 2,
        np.abs(log_diff),
        log_diff,
        log_diff**2,
        ratio < 1.25,
        ratio < 1.25**2,
        ratio < 1.25**3,
    )
    return np.stack([np.asarray(c, dtype=np.float64) for c in columns], axis=-1)


def metrics_from_means(means: FloatArray) -> dict[str, float]:
    """The metrics (`METRICS`) from the means of the per-pixel quantities (`QUANTITIES`)."""
    m = dict(zip(QUANTITIES, np.asarray(means, dtype=np.float64).tolist(), strict=True))
    return {
        "AbsDiff": m["absdiff"],
        "StdDiff": float(np.sqrt(m["sqdiff"])),
        "AbsRel": m["absrel"],
        "SqRel": m["sqrel"],
        "StdRel": float(np.sqrt(m["relsq"])),
        "AbsLog": m["abslog"],
        "StdLog": float(np.sqrt(m["logsq"])),
        "SILog": float(np.sqrt(max(m["logsq"] - m["logdiff"] ** 2, 0.0))),
        "a1": m["a1"],
        "a2": m["a2"],
        "a3": m["a3"],
    }


def depth_metrics(estimate: FloatArray, gt: FloatArray) -> dict[str, float]:
    """The metrics of one set of valid pixels (e.g. one image)."""
    return metrics_from_means(pixel_quantities(estimate, gt).mean(axis=0))


def _bin_ids(gt: FloatArray, log: bool) -> NDArray[np.int64]:
    if log:
        return np.rint(LOG_BINS_PER_UNIT * np.log(gt)).astype(np.int64)
    return np.rint(gt).astype(np.int64)


@dataclass
class _BinSums:
    """Sums of the quantities per integer bin id (any sign)."""

    sums: dict[int, FloatArray] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)

    def add(self, ids: NDArray[np.int64], quantities: FloatArray) -> None:
        if ids.size == 0:
            return
        low = int(ids.min())
        shifted = ids - low
        n_bins = int(shifted.max()) + 1
        counts = np.bincount(shifted, minlength=n_bins)
        sums = np.stack(
            [
                np.bincount(shifted, quantities[:, q], minlength=n_bins)
                for q in range(quantities.shape[1])
            ],
            axis=1,
        )
        for b in np.flatnonzero(counts):
            key = int(b) + low
            if key in self.sums:
                self.sums[key] += sums[b]
                self.counts[key] += int(counts[b])
            else:
                self.sums[key] = sums[b].copy()
                self.counts[key] = int(counts[b])

    def mean_of_bin_means(self) -> FloatArray:
        means = [self.sums[k] / self.counts[k] for k in sorted(self.sums)]
        return np.mean(means, axis=0)


@dataclass
class MetricAccumulator:
    """Accumulates images' valid pixels and gives the metrics of every averaging."""

    _sum: FloatArray = field(default_factory=lambda: np.zeros(len(QUANTITIES)))
    _count: int = 0
    _per_image: list[dict[str, float]] = field(default_factory=list)
    _norm: _BinSums = field(default_factory=_BinSums)
    _lognorm: _BinSums = field(default_factory=_BinSums)

    def add_image(self, estimate: FloatArray, gt: FloatArray) -> None:
        """Add one image's valid pixels (1-D arrays of the same length, metres, > 0)."""
        if gt.size == 0:
            return
        quantities = pixel_quantities(estimate, gt)
        self._sum += quantities.sum(axis=0)
        self._count += len(gt)
        self._per_image.append(metrics_from_means(quantities.mean(axis=0)))
        self._norm.add(_bin_ids(gt, log=False), quantities)
        self._lognorm.add(_bin_ids(gt, log=True), quantities)

    @property
    def num_pixels(self) -> int:
        return self._count

    @property
    def num_images(self) -> int:
        return len(self._per_image)

    @property
    def per_image(self) -> list[dict[str, float]]:
        """The metrics of each image added, in order (`METRICS` -> value)."""
        return [dict(image) for image in self._per_image]

    def results(self) -> dict[str, dict[str, float]]:
        """`{averaging: {metric: value}}` for every averaging of `AVERAGINGS`."""
        if self._count == 0:
            nan = dict.fromkeys(METRICS, float("nan"))
            return {averaging: dict(nan) for averaging in AVERAGINGS}
        per_image = {
            name: float(np.mean([image[name] for image in self._per_image])) for name in METRICS
        }
        return {
            "pooled": metrics_from_means(self._sum / self._count),
            "per_image": per_image,
            "norm": metrics_from_means(self._norm.mean_of_bin_means()),
            "lognorm": metrics_from_means(self._lognorm.mean_of_bin_means()),
        }
