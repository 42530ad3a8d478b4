"""Exact distances from points to a triangle mesh, vectorised.

`MeshDistance` answers "how far is each point from the mesh" exactly (to
float64 rounding), which the splats need (ETH3D's `SplatCreator` used an AABB
tree, libigl's). Here: triangles larger than a bound are split for the search
structure only; a KD-tree over triangle centroids gives candidates; each
candidate's exact point-triangle distance is computed; and the candidate list
grows until it provably holds the nearest triangle: every triangle lies within
`radius` of its centroid, so a triangle whose centroid is at distance D is at
least D - radius away.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from rdc.formats.mesh import TriangleMesh

logger = logging.getLogger(__name__)

CHUNK_POINTS = 16384
MAX_CANDIDATES = 4096


def closest_points_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """(N, 3) closest point of triangle (a[i], b[i], c[i]) to p[i]; all (N, 3) float64.

    The classic region test (vertex, edge or face region of the triangle),
    evaluated for every row at once; degenerate triangles fall back to their
    closest corner or edge.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        denom = 1.0 / (va + vb + vc)
        v_face = vb * denom
        w_face = vc * denom
    in_a = (d1 <= 0) & (d2 <= 0)
    in_b = (d3 >= 0) & (d4 <= d3)
    in_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    in_c = (d6 >= 0) & (d5 <= d6)
    in_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    in_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = a + ab * v_face[:, None] + ac * w_face[:, None]
    # apply regions from the last-tested to the first, so the first test that matches wins
    out = np.where(in_bc[:, None], b + (c - b) * t_bc[:, None], out)
    out = np.where(in_ac[:, None], a + ac * t_ac[:, None], out)
    out = np.where(in_c[:, None], c, out)
    out = np.where(in_ab[:, None], a + ab * t_ab[:, None], out)
    out = np.where(in_b[:, None], b, out)
    out = np.where(in_a[:, None], a, out)
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():  # a degenerate (zero-area) triangle: nearest of its corners
        corners = np.stack([a[bad], b[bad], c[bad]], axis=1)
        nearest = np.argmin(((corners - p[bad, None, :]) ** 2).sum(axis=2), axis=1)
        out[bad] = corners[np.arange(len(nearest)), nearest]
    return out


def point_triangle_distances(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """(N,) float64 distance from p[i] to triangle (a[i], b[i], c[i])."""
    return np.linalg.norm(p - closest_points_on_triangles(p, a, b, c), axis=1)


def _split_large(triangles: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles (4-way, at edge midpoints) until each lies within `radius` of its centroid.

    Returns (T', 3, 3) triangles and (T',) the index of the original each came from.
    """
    origin = np.arange(len(triangles))
    done_tris, done_origin = [], []
    while len(triangles):
        centroid = triangles.mean(axis=1)
        reach = np.linalg.norm(triangles - centroid[:, None, :], axis=2).max(axis=1)
        small = reach <= radius
        done_tris.append(triangles[small])
        done_origin.append(origin[small])
        big = triangles[~small]
        origin = origin[~small]
        a, b, c = big[:, 0], big[:, 1], big[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        triangles = np.concatenate(
            [
                np.stack([a, ab, ca], axis=1),
                np.stack([ab, b, bc], axis=1),
                np.stack([ca, bc, c], axis=1),
                np.stack([ab, bc, ca], axis=1),
            ]
        )
        origin = np.tile(origin, 4)
    return np.concatenate(done_tris), np.concatenate(done_origin)


class MeshDistance:
    """Exact point-to-mesh distances (metres) for a fixed mesh.

    Args:
        mesh: the triangles, any frame (the points must be in the same one).
        radius: search bound; triangles farther than this from their centroid
            are split for the search. Default: the 90th percentile of the
            mesh's own centroid-to-corner distances.
    """

    def __init__(self, mesh: TriangleMesh, radius: float | None = None):
        if len(mesh) == 0:
            raise ValueError("the mesh has no triangle")
        triangles = mesh.triangles(np.float64)
        centroid = triangles.mean(axis=1)
        reach = np.linalg.norm(triangles - centroid[:, None, :], axis=2).max(axis=1)
        if radius is None:
            radius = float(np.percentile(reach, 90))
        radius = max(float(radius), 1e-9)
        self.triangles, self.face_of = _split_large(triangles, radius)
        centroids = self.triangles.mean(axis=1)
        self.radius = float(np.linalg.norm(self.triangles - centroids[:, None, :], axis=2).max())
        self.tree = cKDTree(centroids, leafsize=16, balanced_tree=False, compact_nodes=True)
        logger.debug(
            "distance search over %d triangles (%d after splitting), radius %.3g m",
            len(mesh),
            len(self.triangles),
            self.radius,
        )

    def _exact(self, points: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """(n, k) distances from each point to its k candidate triangles (index T = none)."""
        n, k = candidates.shape
        valid = candidates < len(self.triangles)
        safe = np.where(valid, candidates, 0)
        tri = self.triangles[safe.ravel()]
        p = np.repeat(points, k, axis=0)
        d = point_triangle_distances(p, tri[:, 0], tri[:, 1], tri[:, 2]).reshape(n, k)
        d[~valid] = np.inf
        return d

    def distances(
        self, points: np.ndarray, upper_bound: float = np.inf, k: int = 8
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact distance from each of (N, 3) points to the mesh, and the nearest face.

        Returns ((N,) float64 metres, (N,) int64 face index into the original
        mesh). With a finite `upper_bound`, a point farther than it gets `inf`
        (and face -1): the search stops there, which is much faster.
        """
        points = np.asarray(points, dtype=np.float64)
        out_d = np.full(len(points), np.inf)
        out_f = np.full(len(points), -1, dtype=np.int64)
        for start in range(0, len(points), CHUNK_POINTS):
            chunk = points[start : start + CHUNK_POINTS]
            d, f = self._distances_chunk(chunk, upper_bound, k)
            out_d[start : start + len(chunk)] = d
            out_f[start : start + len(chunk)] = f
        return out_d, out_f

    def _distances_chunk(
        self, points: np.ndarray, upper_bound: float, k: int
    ) -> tuple[np.ndarray, np.ndarray]:
        n = len(points)
        best = np.full(n, np.inf)
        face = np.full(n, -1, dtype=np.int64)
        todo = np.arange(n)
        k = max(1, min(k, len(self.triangles)))
        search = upper_bound + self.radius
        while len(todo):
            query = points[todo]
            centroid_d, candidates = self.tree.query(
                query, k=k, distance_upper_bound=search, workers=-1
            )
            if k == 1:
                centroid_d, candidates = centroid_d[:, None], candidates[:, None]
            d = self._exact(query, candidates)
            pick = np.argmin(d, axis=1)
            rows = np.arange(len(todo))
            found = d[rows, pick]
            best[todo] = found
            hit = np.isfinite(found)
            face[todo[hit]] = self.face_of[candidates[rows[hit], pick[hit]]]
            # a triangle beyond the k-th candidate is at least (its centroid distance - radius)
            kth = centroid_d[:, -1]
            settled = ~np.isfinite(kth) | (found <= kth - self.radius) | (k >= MAX_CANDIDATES)
            settled |= k >= len(self.triangles)
            todo = todo[~settled]
            k = min(2 * k, MAX_CANDIDATES, len(self.triangles))
        far = best > upper_bound
        best[far] = np.inf
        face[far] = -1
        return best, face

    def within(self, points: np.ndarray, distance: float) -> np.ndarray:
        """(N,) bool: the point is at most `distance` from the mesh (exact).

        Candidates are examined nearest centroid first, in growing batches
        (1, 4, 16, ... triangles), and a point is settled as soon as one
        triangle is within `distance` (a centroid lies on its triangle, so a
        centroid within `distance` settles it at once), or when no further
        triangle can be: none is nearer than its centroid minus `radius`.
        """
        points = np.asarray(points, dtype=np.float64)
        out = np.zeros(len(points), dtype=bool)
        for start in range(0, len(points), CHUNK_POINTS):
            chunk = points[start : start + CHUNK_POINTS]
            out[start : start + len(chunk)] = self._within_chunk(chunk, distance)
        return out

    def _within_chunk(self, points: np.ndarray, distance: float) -> np.ndarray:
        out = np.zeros(len(points), dtype=bool)
        todo = np.arange(len(points))
        search = distance + self.radius
        done_k, k = 0, 1
        while len(todo):
            k = min(k, len(self.triangles))
            centroid_d, candidates = self.tree.query(
                points[todo], k=k, distance_upper_bound=search, workers=-1
            )
            if k == 1:
                centroid_d, candidates = centroid_d[:, None], candidates[:, None]
            near = centroid_d[:, -1] <= distance  # some centroid (on the mesh) is near enough
            near |= (centroid_d <= distance).any(axis=1)
            fresh = candidates[:, done_k:k]
            if fresh.shape[1]:
                exact = self._exact(points[todo], fresh)
                near |= (exact <= distance).any(axis=1)
            out[todo[near]] = True
            exhausted = ~np.isfinite(centroid_d[:, -1]) | (k >= len(self.triangles))
            todo = todo[~near & ~exhausted]
            done_k, k = k, 4 * k
        return out
