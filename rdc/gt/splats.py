"""Splats: squares standing in for lidar points the occlusion mesh misses (ETH3D's SplatCreator).

A lidar point farther than `threshold_m` from the occlusion mesh (a thin pole,
a wire, a branch the mesh smoothed away) would not occlude anything behind it;
its splat, a square centred on it and lying in its tangent plane (normal to
its normal), does.

Size: the square's half side (ETH3D's splat "radius": the corners are at
`p + r (+-right +-up)`) is the point's mean distance to its 4 nearest
neighbours, at most `max_splat_size_m`. A square of half side r around each
point of a surface sampled at that spacing covers it with overlap; a square of
side r would leave about half of it uncovered. The original's guide says "square
size"; ETH3D's code and the coverage argue for the half side, which is what
this module does.

With `corner_test` (as ETH3D's own `SplatCreator`), a point also gets a splat
when one of its square's corners is farther than `threshold_m` from the mesh:
points at the edge of a mesh that ends too early get one too.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from rdc.formats.mesh import TriangleMesh
from rdc.gt.distance import MeshDistance

logger = logging.getLogger(__name__)

NEIGHBOURS = 4
CHUNK = 1_000_000


def tangent_axes(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right, up): two (N, 3) unit vectors completing each unit normal to a right-handed basis.

    `right` is perpendicular to the normal and to its smallest-magnitude axis
    (stable for any normal); `up = normal x right`.
    """
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    axis = np.zeros_like(n)
    axis[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    right = np.cross(n, axis)
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    up = np.cross(n, right)
    return right, up


def splat_half_sizes(
    xyz: np.ndarray,
    max_half_size_m: float,
    rows: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Half side of the splats of points `rows` (default all): mean distance to 4 neighbours.

    At most `max_half_size_m`. Neighbours are searched among all of `xyz` (the
    point itself excluded), metres; `tree` is a KD-tree over `xyz` when the caller has one.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    rows = np.arange(len(xyz)) if rows is None else np.asarray(rows)
    k = min(NEIGHBOURS, len(xyz) - 1)
    if k < 1:
        return np.full(len(rows), float(max_half_size_m))
    if tree is None:
        tree = cKDTree(xyz, leafsize=16, balanced_tree=False, compact_nodes=True)
    out = np.empty(len(rows))
    for start in range(0, len(rows), CHUNK):
        distances, _ = tree.query(xyz[rows[start : start + CHUNK]], k=k + 1, workers=-1)
        out[start : start + CHUNK] = distances[:, 1:].mean(axis=1)
    return np.minimum(out, max_half_size_m)


def splat_quads(centres: np.ndarray, normals: np.ndarray, half_sizes: np.ndarray) -> TriangleMesh:
    """One square per point, as 4 vertices and 2 triangles (winding facing the normal).

    Vertices per splat: top-right, bottom-right, bottom-left, top-left
    (`p + r (right + up)`, `p + r (right - up)`, ...); faces (2, 1, 0) and (0, 3, 2).
    """
    centres = np.asarray(centres, dtype=np.float64)
    half = np.asarray(half_sizes, dtype=np.float64)[:, None]
    right, up = tangent_axes(normals)
    corners = np.stack(
        [
            centres + half * (right + up),
            centres + half * (right - up),
            centres + half * (-right - up),
            centres + half * (-right + up),
        ],
        axis=1,
    )
    base = 4 * np.arange(len(centres), dtype=np.int64)[:, None]
    order = np.array([2, 1, 0, 0, 3, 2], dtype=np.int64)
    faces = (base + order).reshape(-1, 3)
    return TriangleMesh(corners.reshape(-1, 3), faces)


def create_splats(
    xyz: np.ndarray,
    normals: np.ndarray,
    mesh: TriangleMesh | None,
    threshold_m: float,
    max_splat_size_m: float,
    corner_test: bool = False,
    distance: MeshDistance | None = None,
) -> TriangleMesh:
    """The splats of the lidar points (N, 3) with unit normals that `mesh` does not represent.

    A point gets a splat when it is farther than `threshold_m` from the mesh
    (exact point-to-mesh distance; every point when there is no mesh), or, with
    `corner_test`, when a corner of its square is. Points with a non-finite
    normal get none. Same frame for all inputs; metres. `distance`: the mesh's
    `MeshDistance`, when the caller already has it.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if xyz.shape != normals.shape:
        raise ValueError(f"{xyz.shape=} but {normals.shape=}.")
    usable = np.isfinite(normals).all(axis=1) & (np.linalg.norm(normals, axis=1) > 0)
    if mesh is None or len(mesh) == 0:
        far = usable.copy()
        distance = None
    else:
        distance = distance or MeshDistance(mesh)
        far = np.zeros(len(xyz), dtype=bool)
        candidates = np.flatnonzero(usable)
        far[candidates] = ~distance.within(xyz[candidates], threshold_m)
    logger.info(
        "%d of %d lidar points are farther than %g m from the occlusion mesh",
        int(far.sum()),
        len(xyz),
        threshold_m,
    )
    tree = cKDTree(xyz, leafsize=16, balanced_tree=False, compact_nodes=True)
    if corner_test and distance is not None:
        near = np.flatnonzero(usable & ~far)
        if len(near):
            half = splat_half_sizes(xyz, max_splat_size_m, near, tree)
            quads = splat_quads(xyz[near], normals[near], half)
            corner_far = ~distance.within(quads.vertices.astype(np.float64), threshold_m)
            extra = near[corner_far.reshape(-1, 4).any(axis=1)]
            logger.info("%d more points have a splat corner off the mesh", len(extra))
            far[extra] = True
    chosen = np.flatnonzero(far)
    if len(chosen) == 0:
        return TriangleMesh.empty()
    half = splat_half_sizes(xyz, max_splat_size_m, chosen, tree)
    return splat_quads(xyz[chosen], normals[chosen], half)


def reconstruction_splats(
    points: np.ndarray,
    viewpoints: np.ndarray,
    lidar_xyz: np.ndarray,
    mesh: TriangleMesh | None,
    gap_m: float,
    max_half_size_m: float,
    distance: MeshDistance | None = None,
) -> TriangleMesh:
    """Squares for the reconstructed surfaces that neither the lidar nor the mesh has.

    An airborne scanner misses what lies under an overhang (an arch's legs, the
    underside of a roof) and most of a thin vertical object (a pole, a post);
    the cameras see them, and the photogrammetric cloud has points on them. A
    reconstructed point (N, 3) farther than `gap_m` from every lidar point and
    from `mesh` gets a square facing `viewpoints` (N, 3: the mean centre of
    the cameras that see it; points with a non-finite one get none), of half
    side its mean distance to its 4 nearest such points, at most
    `max_half_size_m`. These squares occlude the lidar points behind such
    surfaces; they are never a source of depth. Same frame for all inputs.

    Pass only trustworthy points (e.g. seen by 3 images or more): a stray
    point in front of a surface makes a small hole in its ground truth.
    `distance`: the mesh's `MeshDistance`, when the caller already has it.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    viewpoints = np.asarray(viewpoints, dtype=np.float64).reshape(-1, 3)
    if points.shape != viewpoints.shape:
        raise ValueError(f"{points.shape=} but {viewpoints.shape=}.")
    normals = viewpoints - points
    length = np.linalg.norm(normals, axis=1)
    candidates = np.isfinite(normals).all(axis=1) & (length > 0)
    if len(lidar_xyz) and candidates.any():
        lidar_tree = cKDTree(np.asarray(lidar_xyz, dtype=np.float64), leafsize=16)
        gap, _ = lidar_tree.query(points[candidates], k=1, distance_upper_bound=gap_m, workers=-1)
        candidates[np.flatnonzero(candidates)[np.isfinite(gap)]] = False
    if mesh is not None and len(mesh) and candidates.any():
        rows = np.flatnonzero(candidates)
        distance = distance or MeshDistance(mesh)
        candidates[rows[distance.within(points[rows], gap_m)]] = False
    chosen = np.flatnonzero(candidates)
    logger.info(
        "%d of %d reconstructed points are farther than %g m from the lidar and its mesh",
        len(chosen),
        len(points),
        gap_m,
    )
    if len(chosen) == 0:
        return TriangleMesh.empty()
    half = splat_half_sizes(points[chosen], max_half_size_m)
    return splat_quads(points[chosen], normals[chosen] / length[chosen, None], half)
