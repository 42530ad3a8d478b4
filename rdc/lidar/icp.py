"""Robust point-to-plane ICP, coarse to fine, rigid or with scale (Sim3).

`icp(source, target)` finds `target_from_source`, the 4x4 transform that lays
the source points onto the target's surface. How:

- A pyramid of `number_of_scales` levels: at level `s` both clouds are replaced
  by the centroids of their points in voxels of side `resolution_m * 2**s`
  (averaging the noise away), the target gets PCA normals of its
  `normal_neighbours` nearest centroids, and at most `max_points` source
  centroids are drawn at random. Levels run from the coarsest to the finest,
  each starting from the previous one's transform.
- At each iteration every source point is paired with its nearest target
  point within `max_distance_factor` voxels; the residual is the distance to
  the target point's tangent plane, `n . (T p - q)`.
- Robust loss by iteratively reweighted least squares (Tukey's biweight by
  default, or Huber, Cauchy, plain least squares), its scale from the residuals'
  median absolute deviation.
- The update (rotation vector, translation and, with `with_scale`, log-scale)
  is linearised about the centroid of the paired source points, solved by
  Gauss-Newton, and composed on the left: `T <- dT @ T`.

The result reports, on the finest level, the RMS point-to-plane residual of
the inliers (pairs within the distance limit whose residual is within 3 robust
sigmas, 1.4826 times the median absolute residual) and the inlier fraction
(inliers over the source points drawn: it also counts the source points outside
the overlap as outliers).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rdc.frames import similarity_scale
from rdc.lidar.filtering import voxel_centroids
from rdc.lidar.neighbours import build_tree
from rdc.lidar.normals import NormalsMethod, estimate_normals

logger = logging.getLogger(__name__)

MAD_TO_SIGMA = 1.4826
# a pair is an inlier when its residual is within this many robust sigmas
INLIER_SIGMAS = 3.0


class RobustLoss(StrEnum):
    """The loss applied to point-to-plane residuals."""

    L2 = "l2"
    HUBER = "huber"
    CAUCHY = "cauchy"
    TUKEY = "tukey"


# Tuning constants (in robust sigmas) giving 95 % efficiency on Gaussian noise.
_LOSS_CONSTANT = {
    RobustLoss.L2: np.inf,
    RobustLoss.HUBER: 1.345,
    RobustLoss.CAUCHY: 2.385,
    RobustLoss.TUKEY: 4.685,
}


def robust_weights(residuals: np.ndarray, sigma: float, loss: RobustLoss) -> np.ndarray:
    """IRLS weights of `residuals` for `loss` with scale `sigma` (same units)."""
    if loss == RobustLoss.L2:
        return np.ones_like(residuals)
    c = _LOSS_CONSTANT[loss] * sigma
    u = np.abs(residuals) / c
    if loss == RobustLoss.HUBER:
        return np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-300))
    if loss == RobustLoss.CAUCHY:
        return 1.0 / (1.0 + u * u)
    return np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)


@dataclass(frozen=True, kw_only=True)
class IcpOptions:
    """Options of `icp`.

    Attributes:
        number_of_scales: pyramid levels (the original's `--number_of_scales`, 5).
        resolution_m: voxel side of the finest level; None: twice the median
            nearest-neighbour spacing of the target.
        max_distance_factor: pairs farther than this many voxels are dropped.
        max_iterations: per level.
        loss: the robust loss.
        with_scale: also estimate a uniform scale (Sim3), e.g. to register a
            photogrammetric reconstruction on the lidar.
        max_points: source points drawn per level.
        normal_neighbours: neighbours for the normals of both clouds.
        max_normal_angle_deg: pairs whose source and target normals differ by
            more than this (sides ignored) are dropped: a roof point paired with
            a wall, a surface seen by one scan only. None keeps every pair.
        rotation_tolerance_rad, translation_tolerance_m, scale_tolerance:
            a level stops when an update is smaller than all three.
        level_tolerance: a level also stops once an update moves the source's points
            by less than this share of the level's voxel (the translation at their
            centre, plus the rotation's and the scale's change times their RMS distance
            from it), or once it brings them back within that distance of where one of
            the last `CYCLE` iterations had them: pairs switching partners back and forth
            keep the updates going in a cycle (of a few micrometres at the small demo's
            finest level, of millimetres at a coarse one), and a coarse level's finer
            updates are the next level's to make. 0 keeps the absolute tolerances only,
            which the finest level seldom met (the small demo's two scans: 68 iterations
            in all instead of 151; `python benchmarks/icp_convergence.py`).
        seed: for the random draw of source points.
    """

    number_of_scales: int = 5
    resolution_m: float | None = None
    max_distance_factor: float = 3.0
    max_iterations: int = 60
    loss: RobustLoss = RobustLoss.TUKEY
    with_scale: bool = False
    max_points: int = 200_000
    normal_neighbours: int = 12
    max_normal_angle_deg: float | None = 45.0
    rotation_tolerance_rad: float = 1e-7
    translation_tolerance_m: float = 1e-6
    scale_tolerance: float = 1e-7
    level_tolerance: float = 1e-4
    seed: int = 0


@dataclass(frozen=True)
class IcpLevel:
    """What one pyramid level did.

    Attributes:
        voxel_m: the level's voxel side.
        iterations: Gauss-Newton iterations run.
        pairs: source points paired within the distance limit (last iteration).
        rms_residual_m: RMS point-to-plane residual of the inliers (3 robust sigmas).
        inlier_fraction: inliers over source points drawn.
    """

    voxel_m: float
    iterations: int
    pairs: int
    rms_residual_m: float
    inlier_fraction: float


@dataclass(frozen=True)
class IcpResult:
    """The outcome of `icp`.

    Attributes:
        target_from_source: (4, 4) float64; its upper 3x3 is `scale * R`.
        scale: the uniform scale (1 unless `with_scale`).
        rms_residual_m: RMS point-to-plane residual of the inliers, finest level.
        inlier_fraction: inliers over source points drawn, finest level.
        levels: per level, coarsest first.
    """

    target_from_source: np.ndarray
    scale: float
    rms_residual_m: float
    inlier_fraction: float
    levels: tuple[IcpLevel, ...] = field(default=())


def estimate_spacing(points: np.ndarray, sample: int = 20_000, seed: int = 0) -> float:
    """Median distance (metres) from a point to its nearest other point, on a random sample."""
    points = np.asarray(points)
    if len(points) < 2:
        raise ValueError(f"{len(points)} points: cannot estimate a spacing.")
    rng = np.random.default_rng(seed)
    picked = points[rng.choice(len(points), size=min(sample, len(points)), replace=False)]
    distances, _ = build_tree(points).query(picked, k=2, workers=-1)
    positive = distances[:, 1][distances[:, 1] > 0]
    if len(positive) == 0:
        raise ValueError("all points coincide: cannot estimate a spacing.")
    return float(np.median(positive))


def apply_transform(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) float64 `transform @ [points, 1]`."""
    return np.asarray(points, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]


@dataclass
class _Level:
    voxel_m: float
    source: np.ndarray
    source_normals: np.ndarray | None
    target: np.ndarray
    normals: np.ndarray
    tree: cKDTree


def _build_level(
    source: np.ndarray,
    target: np.ndarray,
    voxel_m: float,
    options: IcpOptions,
    rng: np.random.Generator,
) -> _Level | None:
    source_c, _ = voxel_centroids(source, voxel_m)
    target_c, _ = voxel_centroids(target, voxel_m)
    if len(target_c) < max(options.normal_neighbours, 3) or len(source_c) < 7:
        return None
    k = options.normal_neighbours
    source_normals = None
    if options.max_normal_angle_deg is not None:
        source_normals = estimate_normals(
            source_c, method=NormalsMethod.NEIGHBOURS, k=min(k, len(source_c))
        )
    if len(source_c) > options.max_points:
        drawn = rng.choice(len(source_c), size=options.max_points, replace=False)
        source_c = source_c[drawn]
        source_normals = None if source_normals is None else source_normals[drawn]
    normals = estimate_normals(target_c, method=NormalsMethod.NEIGHBOURS, k=k)
    return _Level(
        voxel_m,
        source_c,
        None if source_normals is None else source_normals.astype(np.float64),
        target_c,
        normals.astype(np.float64),
        build_tree(target_c),
    )


def _robust_sigma(residuals: np.ndarray, floor: float) -> float:
    return max(MAD_TO_SIGMA * float(np.median(np.abs(residuals))), floor)


def _pairs(
    level: _Level, transform: np.ndarray, max_distance: float, min_normal_cosine: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moved source points that found a partner, their residuals and the partners' normals."""
    moved = apply_transform(transform, level.source)
    distances, index = level.tree.query(moved, k=1, workers=-1, distance_upper_bound=max_distance)
    found = np.isfinite(distances)
    if level.source_normals is not None:
        rotated = level.source_normals @ transform[:3, :3].T
        partner_normals = level.normals[np.minimum(index, len(level.normals) - 1)]
        cosine = np.abs(np.einsum("ij,ij->i", rotated, partner_normals))
        found &= cosine >= min_normal_cosine * np.linalg.norm(rotated, axis=1)
    moved = moved[found]
    partner = index[found]
    normals = level.normals[partner]
    residuals = np.einsum("ij,ij->i", normals, moved - level.target[partner])
    return moved, residuals, normals


def _update(
    moved: np.ndarray,
    residuals: np.ndarray,
    normals: np.ndarray,
    weights: np.ndarray,
    with_scale: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss-Newton step; returns (dT 4x4, the parameter vector)."""
    centre = np.average(moved, axis=0, weights=weights) if weights.sum() > 0 else moved.mean(axis=0)
    local = moved - centre
    columns = [np.cross(local, normals), normals]
    if with_scale:
        columns.append(np.einsum("ij,ij->i", normals, local)[:, None])
    jacobian = np.hstack(columns)
    weighted = jacobian * weights[:, None]
    hessian = jacobian.T @ weighted
    gradient = weighted.T @ residuals
    damping = 1e-12 * max(float(np.trace(hessian)), 1e-300)
    step = -np.linalg.solve(hessian + damping * np.eye(len(hessian)), gradient)
    rotation = Rotation.from_rotvec(step[:3]).as_matrix()
    scale = float(np.exp(step[6])) if with_scale else 1.0
    delta = np.eye(4)
    delta[:3, :3] = scale * rotation
    delta[:3, 3] = centre - scale * rotation @ centre + step[3:6]
    return delta, step


CYCLE = 8
"""The iterations a level remembers to find a cycle (`IcpOptions.level_tolerance`): the
small demo's finest level cycled every 6, the tests' coarsest level every 2."""


def _spread(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The points' centre and their RMS distance from it."""
    centre = points.mean(axis=0)
    return centre, float(np.sqrt(((points - centre) ** 2).sum(axis=1).mean()))


def _displacement(delta: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """How far the similarity `delta` (4 x 4) moves points spread `radius` (RMS) about
    `centre`, typically: its translation at the centre, plus its rotation angle and its
    scale change (log) times the radius."""
    scale = similarity_scale(delta)
    rotation = delta[:3, :3] / scale
    angle = float(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))
    shift = float(np.linalg.norm(delta[:3, :3] @ centre + delta[:3, 3] - centre))
    return shift + (angle + abs(float(np.log(scale)))) * radius


def _min_cosine(options: IcpOptions) -> float:
    if options.max_normal_angle_deg is None:
        return -1.0
    return float(np.cos(np.radians(options.max_normal_angle_deg)))


def _level_statistics(
    level: _Level, transform: np.ndarray, max_distance: float, options: IcpOptions
) -> tuple[int, float, float]:
    _, residuals, _ = _pairs(level, transform, max_distance, _min_cosine(options))
    if len(residuals) == 0:
        return 0, float("nan"), 0.0
    sigma = _robust_sigma(residuals, level.voxel_m * 1e-4)
    inliers = np.abs(residuals) <= INLIER_SIGMAS * sigma
    rms = float(np.sqrt(np.mean(residuals[inliers] ** 2))) if inliers.any() else float("nan")
    return len(residuals), rms, float(np.count_nonzero(inliers)) / len(level.source)


def icp(
    source: npt.ArrayLike,
    target: npt.ArrayLike,
    *,
    initial: npt.ArrayLike | None = None,
    options: IcpOptions | None = None,
) -> IcpResult:
    """Register (N, 3) `source` points onto (M, 3) `target` points (same units, metres).

    Args:
        source: the points to move.
        target: the points that stay.
        initial: (4, 4) starting `target_from_source`; identity by default.
        options: see `IcpOptions`.

    Returns the refined `target_from_source` and its quality (`IcpResult`).
    """
    options = options or IcpOptions()
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    transform = np.eye(4) if initial is None else np.array(initial, dtype=np.float64)
    resolution = options.resolution_m or 2.0 * estimate_spacing(target, seed=options.seed)
    rng = np.random.default_rng(options.seed)
    levels: list[IcpLevel] = []
    for scale_index in reversed(range(max(1, options.number_of_scales))):
        voxel = resolution * 2.0**scale_index
        level = _build_level(source, target, voxel, options, rng)
        if level is None:
            logger.debug("ICP level %g m skipped: too few points", voxel)
            continue
        max_distance = options.max_distance_factor * voxel
        settled = options.level_tolerance * voxel
        recent: list[np.ndarray] = []
        iterations = 0
        for iterations in range(1, options.max_iterations + 1):  # noqa: B007
            moved, residuals, normals = _pairs(level, transform, max_distance, _min_cosine(options))
            if len(residuals) < 7:
                logger.warning("ICP level %g m: only %d pairs, stopping", voxel, len(residuals))
                break
            sigma = _robust_sigma(residuals, voxel * 1e-4)
            weights = robust_weights(residuals, sigma, options.loss)
            delta, step = _update(moved, residuals, normals, weights, options.with_scale)
            transform = delta @ transform
            small = (
                np.linalg.norm(step[:3]) < options.rotation_tolerance_rad
                and np.linalg.norm(step[3:6]) < options.translation_tolerance_m
                and (not options.with_scale or abs(step[6]) < options.scale_tolerance)
            )
            centre, radius = _spread(moved)
            if small or _displacement(delta, centre, radius) < settled:
                break
            inverse = np.linalg.inv(transform)
            if any(_displacement(t @ inverse, centre, radius) < settled for t in recent):
                break  # back where an earlier iteration was: a cycle
            recent = [*recent[-(CYCLE - 1) :], transform]
        pairs, rms, inlier_fraction = _level_statistics(level, transform, max_distance, options)
        levels.append(IcpLevel(voxel, iterations, pairs, rms, inlier_fraction))
        logger.debug(
            "ICP level %.3g m: %d iterations, %d pairs, rms %.3g m, inliers %.1f%%",
            voxel,
            iterations,
            pairs,
            rms,
            100 * inlier_fraction,
        )
    if not levels:
        raise ValueError("ICP: every level had too few points; give a smaller resolution_m.")
    if not levels[-1].pairs:
        logger.warning("ICP: no source point found a partner at the finest level")
    scale = similarity_scale(transform)
    final = levels[-1]
    return IcpResult(
        target_from_source=transform,
        scale=scale,
        rms_residual_m=final.rms_residual_m,
        inlier_fraction=final.inlier_fraction,
        levels=tuple(levels),
    )
