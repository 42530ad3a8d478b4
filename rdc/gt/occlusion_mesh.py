"""The occlusion mesh: a surface of the lidar that hides what the cameras cannot see.

Default: screened Poisson reconstruction of the lidar with normals
(`pycolmap.poisson_meshing`), then trimmed where the lidar gives no support.
Poisson closes the surface everywhere (under the ground, across holes, into
the bounding box's corners); those parts would occlude real geometry, so every
triangle whose centroid is farther than `max(trim_factor * resolution,
MIN_TRIM_DISTANCE_M)` from every lidar point is removed. The floor keeps the
walls: an airborne scan has points on roofs and ground but few on walls, whose
middle lies half a storey or more from any point; trimming them opens holes
through which background lidar points leak into the ground truth (measured on
the tiny scene: 5.3 % outliers with 0.4 m, 3.8 % with 5 m). pycolmap's own
density trim is not used: its default (`trim=10`) gave an empty mesh in every
case measured (notes/pycolmap-4.2.1.md).

The octree depth comes from the resolution: the finest Poisson cell, the
points' bounding cube times Poisson's 1.1 scale over 2^depth, is at most
`resolution_m`.

With a COLMAP executable (`--colmap`), COLMAP's `delaunay_mesher` on a dense
workspace folder holding the lidar as `fused.ply` + `fused.ply.vis` (the original's
way) is run instead.
"""

from __future__ import annotations

import logging
import math
import tempfile
from pathlib import Path

import numpy as np
import pycolmap
from plyfile import PlyData, PlyElement
from scipy.spatial import cKDTree

from rdc.errors import RdcError
from rdc.external import run_program
from rdc.formats.mesh import TriangleMesh, read_mesh
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)

POISSON_SCALE = 1.1
MIN_DEPTH = 5
MAX_DEPTH = 14
DEFAULT_TRIM_FACTOR = 2.0
MIN_TRIM_DISTANCE_M = 5.0


POISSON_THREADS = -1
"""Poisson's threads: every core. On the small demo's 443k points (depth 10) two threads
meshed them in a little over half the time of one (docs/sfm_profile.md, "Figures behind
some defaults of steps 4, 8 and 9"); on two its sums run in a varying order, so the same
points mesh a little differently from run to run: 1,991,794 and 1,991,796 triangles where
one thread always gives 1,991,802, vertices about 0.1 mm apart, and whole triangles kept
or not where the trimming's distance is close (whose vertices may then be far from the
other mesh's)."""


def poisson_depth(extent_m: float, resolution_m: float) -> int:
    """The octree depth whose finest cell is at most `resolution_m` for a cloud `extent_m` wide."""
    if not resolution_m > 0:
        raise RdcError(
            f"mesh resolution {resolution_m} is not positive", fix="give --mesh_resolution > 0"
        )
    cells = max(extent_m * POISSON_SCALE / resolution_m, 1.0)
    depth = math.ceil(math.log2(cells))
    if depth > MAX_DEPTH:
        logger.warning(
            "a %.0f m wide cloud at %g m needs Poisson depth %d: capped at %d (cells of %.3g m)",
            extent_m,
            resolution_m,
            depth,
            MAX_DEPTH,
            extent_m * POISSON_SCALE / 2**MAX_DEPTH,
        )
    return int(min(max(depth, MIN_DEPTH), MAX_DEPTH))


def write_oriented_points(path: Path, xyz: np.ndarray, normals: np.ndarray) -> None:
    """A binary PLY of float32 x, y, z, nx, ny, nz (what Poisson and COLMAP's mesher read)."""
    record = np.empty(
        len(xyz),
        dtype=[(n, "<f4") for n in ("x", "y", "z", "nx", "ny", "nz")],
    )
    for i, axis in enumerate("xyz"):
        record[axis] = xyz[:, i]
        record["n" + axis] = normals[:, i]
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        PlyData([PlyElement.describe(record, "vertex")], text=False, byte_order="<").write(stream)


def poisson_mesh(
    xyz: np.ndarray,
    normals: np.ndarray,
    resolution_m: float,
    depth: int | None = None,
    num_threads: int = POISSON_THREADS,
    point_weight: float = 1.0,
) -> TriangleMesh:
    """Untrimmed Poisson surface of (N, 3) points with unit normals (metres, any frame)."""
    if len(xyz) < 4:
        raise RdcError(f"{len(xyz)} lidar points: too few for a surface")
    extent = float(np.ptp(np.asarray(xyz), axis=0).max())
    depth = poisson_depth(extent, resolution_m) if depth is None else depth
    logger.info("Poisson reconstruction of %d points, depth %d", len(xyz), depth)
    with tempfile.TemporaryDirectory(prefix="rdc_poisson_") as folder:
        points_path = Path(folder) / "points.ply"
        mesh_path = Path(folder) / "mesh.ply"
        write_oriented_points(points_path, xyz, normals)
        options = pycolmap.PoissonMeshingOptions(
            depth=depth, trim=0.0, color=False, num_threads=num_threads, point_weight=point_weight
        )
        pycolmap.poisson_meshing(points_path, mesh_path, options)
        if not mesh_path.exists():
            raise RdcError("Poisson meshing wrote no mesh", fix="check the lidar and its normals")
        return read_mesh(mesh_path)


def trim_unsupported(
    mesh: TriangleMesh, support_xyz: np.ndarray, max_distance_m: float
) -> TriangleMesh:
    """`mesh` less the triangles whose centroid is over `max_distance_m` from every point."""
    if len(mesh) == 0:
        return mesh
    tree = cKDTree(np.asarray(support_xyz, dtype=np.float64), balanced_tree=False)
    centroids = mesh.triangles(np.float64).mean(axis=1)
    distance, _ = tree.query(centroids, k=1, distance_upper_bound=max_distance_m, workers=-1)
    keep = distance <= max_distance_m
    logger.info(
        "trimmed %d of %d triangles farther than %g m from the lidar",
        int((~keep).sum()),
        len(mesh),
        max_distance_m,
    )
    return mesh.select_faces(keep)


def poisson_occlusion_mesh(
    xyz: np.ndarray,
    normals: np.ndarray,
    resolution_m: float,
    support_xyz: np.ndarray | None = None,
    trim_factor: float = DEFAULT_TRIM_FACTOR,
    num_threads: int = POISSON_THREADS,
) -> TriangleMesh:
    """The trimmed Poisson occlusion mesh of oriented points (see the module docstring).

    `support_xyz` (default `xyz`) are the lidar points whose neighbourhood keeps triangles.
    """
    mesh = poisson_mesh(xyz, normals, resolution_m, num_threads=num_threads)
    support = xyz if support_xyz is None else support_xyz
    return trim_unsupported(mesh, support, max(trim_factor * resolution_m, MIN_TRIM_DISTANCE_M))


def delaunay_occlusion_mesh(colmap: Path, dense_folder: Path, output_path: Path) -> TriangleMesh:
    """COLMAP's `delaunay_mesher` on `dense_folder` (`fused.ply`, `.vis`, `sparse/`)."""
    for needed in ("fused.ply", "fused.ply.vis"):
        if not (dense_folder / needed).exists():
            raise RdcError(
                f"{needed} missing for COLMAP's delaunay_mesher",
                path=dense_folder,
                fix="run the occlusion mesh step without --colmap, or densify first",
            )
    with atomic_path(output_path) as tmp:
        tmp_ply = tmp.with_suffix(".ply")
        try:
            run_program(
                [
                    colmap,
                    "delaunay_mesher",
                    "--input_type",
                    "dense",
                    "--input_path",
                    dense_folder,
                    "--output_path",
                    tmp_ply,
                ],
                fix="check the --colmap executable (it needs CGAL for delaunay_mesher), "
                "or leave --colmap out to use Poisson meshing",
            )
            tmp_ply.rename(tmp)
        finally:
            tmp_ply.unlink(missing_ok=True)
    return read_mesh(output_path)
