"""Quality gates: figures that tell a right model from a wrong one, checked after steps 4-6.

A model can be self-consistent (a low reprojection error) and wrong: folded, bent,
or at the wrong scale. The GPS positions of its images are an independent witness:
once the model is put onto them by a robust similarity, a right model's camera
centres lie within the GPS noise of their positions, a wrong one's do not. The
figures of `ModelQuality`, and the thresholds of `Gate`:

- the share of the images given to the mapper that it registered;
- the share of the registered images with a GPS position within `3 x gps_noise_m`
  of it after the similarity (`gps_inliers`), and their median distance;
- the similarity's scale, for a model mapped with the GPS priors (already metric:
  a scale far from 1 is a model that left its priors);
- the mean reprojection error.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pycolmap

from rdc.options import default_of
from rdc.sfm.backend import RANDOM_SEED

logger = logging.getLogger(__name__)

GPS_NOISE_M = 2.0
"""Standard deviation of a GPS position, horizontal, metres (a consumer drone's receiver;
vertical twice as much). The synthetic scenes add 1 m and a per-video bias of about 1 m."""


@dataclass(frozen=True)
class Gate:
    """Thresholds of a quality gate (see the module docstring); the options of the same
    names move them (`gate_of`)."""

    min_registered_share: float = default_of("min_registered_share")
    min_gps_inlier_share: float = default_of("min_gps_inlier_share")
    inlier_sigmas: float = 3.0
    max_scale_ratio: float = default_of("max_gps_scale_ratio")
    """A GPS-constrained model's scale must be within [1 / ratio, ratio]."""
    max_reprojection_px: float = default_of("max_reprojection_error")
    min_gps_images: int = 4
    """With fewer GPS positions among the registered images, the GPS figures are not judged."""


def gate_of(options: Any, **fixed: float) -> Gate:
    """The gate that the options `--min_registered_share`, `--min_gps_inlier_share`,
    `--max_gps_scale_ratio` and `--max_reprojection_error` of `options` (a step's view:
    those it has; None: the defaults) set; `fixed` overrides (a `Gate` field by name)."""
    moved = {
        field: getattr(options, option)
        for field, option in (
            ("min_registered_share", "min_registered_share"),
            ("min_gps_inlier_share", "min_gps_inlier_share"),
            ("max_scale_ratio", "max_gps_scale_ratio"),
            ("max_reprojection_px", "max_reprojection_error"),
        )
        if hasattr(options, option)
    }
    return Gate(**{**moved, **fixed})


@dataclass(frozen=True)
class ModelQuality:
    """The figures of one model, for the log and the gate."""

    what: str
    images: int
    registered: int
    gps_images: int
    gps_inlier_share: float | None
    gps_median_m: float | None
    scale: float | None
    reprojection_px: float
    farthest: tuple[tuple[str, float], ...]
    """The registered images farthest from their GPS position after the similarity (metres)."""
    missing: tuple[str, ...]
    """Images given to the mapper that it did not register."""

    @property
    def registered_share(self) -> float:
        return self.registered / max(1, self.images)

    def describe(self) -> str:
        parts = [f"{self.what}: {self.registered} of {self.images} images registered"]
        if self.gps_inlier_share is not None and self.gps_median_m is not None:
            parts.append(
                f"{100 * self.gps_inlier_share:.0f} % of {self.gps_images} within 3 sigma of their "
                f"GPS (median {self.gps_median_m:.2f} m)"
            )
        if self.scale is not None:
            parts.append(f"scale to the GPS {self.scale:.3f}")
        parts.append(f"reprojection error {self.reprojection_px:.2f} px")
        return ", ".join(parts)


def model_quality(
    what: str,
    rec: pycolmap.Reconstruction,
    images: Sequence[str],
    positions: Mapping[str, np.ndarray],
    *,
    gps_noise_m: float = GPS_NOISE_M,
    gate: Gate | None = None,
) -> ModelQuality:
    """The figures of `rec`, mapped from `images`, against the GPS `positions` (name ->
    world-frame position, metres)."""
    gate = gate or Gate()
    posed = {im.name: im for im in rec.images.values() if im.has_pose}
    names = sorted(n for n in posed if n in positions)
    missing = tuple(sorted(set(images) - set(posed)))
    share = median = scale = None
    farthest: tuple[tuple[str, float], ...] = ()
    if len(names) >= 3:
        centres = np.array([posed[n].projection_center() for n in names])
        gps = np.array([positions[n] for n in names], dtype=np.float64)
        limit = gate.inlier_sigmas * gps_noise_m
        ransac = pycolmap.RANSACOptions()
        ransac.max_error = limit
        ransac.random_seed = RANDOM_SEED
        estimate = pycolmap.estimate_sim3d_robust(centres, gps, ransac)
        if estimate is not None:
            # pycolmap 4.2 returns a dict (its stubs say a Sim3d)
            found: Any = estimate
            sim3 = found["tgt_from_src"] if isinstance(found, dict) else found
            moved = centres @ sim3.matrix()[:, :3].T + sim3.translation
            errors = np.linalg.norm(moved - gps, axis=1)
            share = float(np.mean(errors <= limit))
            median = float(np.median(errors))
            scale = float(sim3.scale)
            order = np.argsort(-errors)[:5]
            farthest = tuple((names[i], float(errors[i])) for i in order)
        else:
            share = 0.0
    return ModelQuality(
        what=what,
        images=len(images),
        registered=len(posed),
        gps_images=len(names),
        gps_inlier_share=share,
        gps_median_m=median,
        scale=scale,
        reprojection_px=float(rec.compute_mean_reprojection_error()) if posed else float("inf"),
        farthest=farthest,
        missing=missing,
    )


def problems(quality: ModelQuality, gate: Gate | None = None, *, metric: bool) -> list[str]:
    """What is wrong with the model, one sentence a figure below its threshold; [] when
    it passes. `metric`: the model was mapped with the GPS priors (its scale is judged)."""
    gate = gate or Gate()
    found = []
    if quality.registered_share < gate.min_registered_share:
        some = ", ".join(quality.missing[:5])
        found.append(
            f"only {quality.registered} of {quality.images} images registered "
            f"({100 * quality.registered_share:.0f} % < {100 * gate.min_registered_share:.0f} %; "
            f"left out e.g. {some})"
        )
    if quality.gps_images >= gate.min_gps_images and quality.gps_inlier_share is not None:
        if quality.gps_inlier_share < gate.min_gps_inlier_share:
            worst = ", ".join(f"{n} {e:.1f} m" for n, e in quality.farthest[:3])
            found.append(
                f"only {100 * quality.gps_inlier_share:.0f} % of the registered images lie "
                f"within {gate.inlier_sigmas:g} sigma of their GPS position "
                f"(< {100 * gate.min_gps_inlier_share:.0f} %; farthest: {worst}): the model is "
                "distorted"
            )
        if metric and quality.scale is not None:
            if not 1 / gate.max_scale_ratio <= quality.scale <= gate.max_scale_ratio:
                found.append(
                    f"the model mapped with GPS priors needs a scale of {quality.scale:.3f} to "
                    "fit them: it left its priors"
                )
    if quality.reprojection_px > gate.max_reprojection_px:
        found.append(
            f"mean reprojection error {quality.reprojection_px:.2f} px "
            f"(> {gate.max_reprojection_px:g} px)"
        )
    return found
