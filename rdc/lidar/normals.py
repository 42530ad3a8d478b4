"""Surface normals of a point cloud by local PCA, consistently oriented.

The normal of a point is the direction of least variance of its neighbourhood
(the eigenvector of the smallest eigenvalue of the neighbours' covariance), as
ETH3D's `NormalEstimator` and PCL compute it. Neighbourhoods, as the original's
`--normals_method` names them:

- `neighbours`: the point and its `k - 1` nearest points (`--normals_neighbours`);
- `radius`: every point within `radius_m` (`--normals_radius`), at most the
  `max_neighbours` nearest of them. A point with fewer than 3 points in its
  radius takes its normal from its `FALLBACK_NEIGHBOURS` nearest points instead.

Orientation: a normal points towards the sensor that saw the point when sensor
positions are given (one position for the whole cloud, or one per point), else
upwards (+z, the system's up; docs/formats.md). Walls seen from no known sensor
therefore have an arbitrary side.

Everything is vectorised: neighbours come from `rdc.lidar.neighbours` in
memory-bounded chunks, the 3x3 covariances are summed with batched matrix
products and their smallest eigenvector found in closed form (trigonometric
eigenvalues, then the cross product of two rows of `C - lambda I`), with no
per-point Python loop. Peak memory stays near the tree plus 256 MB of chunk
buffers: about 1.3 GB for 10 million points.
"""

from __future__ import annotations

import logging
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import numpy.typing as npt

from rdc.lidar.neighbours import build_sorted_tree, iter_self_knn
from rdc.options import NormalsMethod

logger = logging.getLogger(__name__)

FALLBACK_NEIGHBOURS = 8
DEFAULT_MAX_NEIGHBOURS = 64
# two chunks are alive at once (one queried, one computed)
CHUNK_BUDGET_BYTES = 128 * 2**20


def smallest_eigenvectors(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit eigenvectors of the smallest eigenvalue of (C, 3, 3) symmetric matrices, in closed form.

    Returns `(vectors (C, 3) float64, eigenvalues (C, 3) ascending)`. An
    isotropic matrix (all eigenvalues equal) has no preferred direction and
    gets (0, 0, 1).
    """
    cov = np.asarray(cov, dtype=np.float64)
    six = (cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2])
    return _smallest_eigenvectors_of(*six)


def _smallest_eigenvectors_of(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, e: np.ndarray, f: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`smallest_eigenvectors` of [[a, b, c], [b, d, e], [c, e, f]], as (C,) float64 arrays."""
    q = (a + d + f) / 3.0
    aq, dq, fq = a - q, d - q, f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * (b * b + c * c + e * e)
    p = np.sqrt(p2 / 6.0)
    isotropic = p <= 1e-300
    inv_p = 1.0 / np.where(isotropic, 1.0, p)
    # r = det((C - qI) / p) / 2, the cosine of three times the eigenvalues' angle
    det = aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c)
    r = np.clip(det * (inv_p * inv_p * inv_p) / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    middle = 3.0 * q - largest - smallest
    # Rows of C - smallest I span the plane orthogonal to the eigenvector; the
    # longest of their three cross products is the best-conditioned estimate.
    al, dl, fl = a - smallest, d - smallest, f - smallest
    v01 = (b * e - c * dl, c * b - al * e, al * dl - b * b)
    v02 = (b * fl - c * e, c * c - al * fl, al * e - b * c)
    v12 = (dl * fl - e * e, e * c - b * fl, b * e - dl * c)
    n01 = v01[0] ** 2 + v01[1] ** 2 + v01[2] ** 2
    n02 = v02[0] ** 2 + v02[1] ** 2 + v02[2] ** 2
    n12 = v12[0] ** 2 + v12[1] ** 2 + v12[2] ** 2
    use02 = n02 > n01
    best = np.where(use02, n02, n01)
    use12 = n12 > best
    best = np.where(use12, n12, best)
    vectors = np.empty((len(a), 3), dtype=np.float64)
    for i in range(3):
        vectors[:, i] = np.where(use12, v12[i], np.where(use02, v02[i], v01[i]))
    length = np.sqrt(best)
    degenerate = isotropic | (length <= 1e-300)
    vectors /= np.where(degenerate, 1.0, length)[:, None]
    vectors[degenerate] = (0.0, 0.0, 1.0)
    return vectors, np.column_stack([smallest, middle, largest])


Columns = tuple[np.ndarray, np.ndarray, np.ndarray]


def _neighbour_covariances(
    columns: Columns, ids: np.ndarray, neighbours: np.ndarray, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The six distinct entries (xx, xy, xz, yy, yz, zz) of each point's neighbour covariance.

    `columns` are the float32 x, y, z of the points, padded with one zero row
    for the missing-neighbour index; offsets are taken from the query point, so
    float32 keeps them precise. `weights` (C, k) is 1 for a neighbour, 0 for a
    missing one (None: all present). Returns (C,) float64 arrays.
    """
    offsets = []
    for column in columns:
        o = column[neighbours]
        o -= column[ids][:, None]
        if weights is not None:
            o *= weights
        offsets.append(o)
    if weights is None:
        count = np.full(len(ids), float(neighbours.shape[1]))
    else:
        count = weights.sum(axis=1, dtype=np.float64)
    means = [o.sum(axis=1, dtype=np.float64) / count for o in offsets]
    entries = []
    for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        second = np.einsum("ij,ij->i", offsets[i], offsets[j]).astype(np.float64) / count
        entries.append(second - means[i] * means[j])
    return (entries[0], entries[1], entries[2], entries[3], entries[4], entries[5])


def _normals_of(
    columns: Columns, ids: np.ndarray, neighbours: np.ndarray, weights: np.ndarray | None
) -> np.ndarray:
    vectors, _ = _smallest_eigenvectors_of(
        *_neighbour_covariances(columns, ids, neighbours, weights)
    )
    return vectors


def _keep_at_most(pending: list[Future[None]], count: int) -> None:
    """Wait for the oldest futures until at most `count` are pending (re-raising errors)."""
    while len(pending) > count:
        pending.pop(0).result()


def orient_normals(
    normals: np.ndarray, points: np.ndarray, viewpoints: npt.ArrayLike | None = None
) -> np.ndarray:
    """Flip `normals` (N, 3) in place to face `viewpoints`, or +z when None; return them.

    `viewpoints` is one (3,) sensor position or (N, 3) per point, in the frame of `points`.
    """
    if viewpoints is None:
        flip = normals[:, 2] < 0
    else:
        view = np.asarray(viewpoints, dtype=np.float64)
        if view.shape not in ((3,), (len(points), 3)):
            raise ValueError(f"{view.shape=} but expected (3,) or ({len(points)}, 3).")
        towards = view - points
        flip = np.einsum("ij,ij->i", normals, towards) < 0
    normals[flip] *= -1
    return normals


def estimate_normals(
    points: np.ndarray,
    *,
    method: NormalsMethod | str = NormalsMethod.NEIGHBOURS,
    k: int = 8,
    radius_m: float | None = None,
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS,
    viewpoints: npt.ArrayLike | None = None,
) -> np.ndarray:
    """(N, 3) float32 unit normals of (N, 3) points (metres), oriented (see the module docstring).

    Args:
        points: positions, any frame; float32 or float64.
        method: `neighbours` (the point and its k - 1 nearest) or `radius`.
        k: neighbourhood size for `neighbours` (the original's default is 8).
        radius_m: neighbourhood radius for `radius` (the original's default is 0.2 m).
        max_neighbours: cap on the neighbours within the radius (nearest kept).
        viewpoints: sensor position(s) to orient towards; None orients upwards.
    """
    method = NormalsMethod(method)
    points = np.asarray(points)
    n = len(points)
    if n < 3:
        raise ValueError(f"{n} points: at least 3 are needed for a normal.")
    if method == NormalsMethod.NEIGHBOURS and k < 3:
        raise ValueError(f"{k=} but a normal needs at least 3 points.")
    if method == NormalsMethod.RADIUS and (radius_m is None or not radius_m > 0):
        raise ValueError(f"{radius_m=} but the radius method needs a positive radius.")
    tree, order = build_sorted_tree(points)
    padded = [np.append(tree.data[:, i].astype(np.float32), np.float32(0)) for i in range(3)]
    columns: Columns = (padded[0], padded[1], padded[2])
    in_tree_order = np.empty((n, 3), dtype=np.float32)
    sparse_ids: list[np.ndarray] = []

    def compute(ids: np.ndarray, neighbours: np.ndarray, weights: np.ndarray | None) -> None:
        in_tree_order[ids] = _normals_of(columns, ids, neighbours, weights)

    # The covariance and eigenvector arithmetic of one chunk runs in a second
    # thread while the tree answers the next chunk's query.
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending: list[Future[None]] = []
        if method == NormalsMethod.NEIGHBOURS:
            chunks = iter_self_knn(tree, k, bytes_per_neighbour=48, budget_bytes=CHUNK_BUDGET_BYTES)
            for ids, _, neighbours in chunks:
                pending.append(pool.submit(compute, ids, neighbours, None))
                _keep_at_most(pending, 1)
        else:
            chunks = iter_self_knn(
                tree,
                max_neighbours,
                distance_upper_bound=float(radius_m or 0),
                bytes_per_neighbour=56,
                budget_bytes=CHUNK_BUDGET_BYTES,
            )
            for ids, distances, neighbours in chunks:
                weights = np.isfinite(distances).astype(np.float32)
                enough = weights.sum(axis=1) >= 3
                if not enough.all():
                    sparse_ids.append(ids[~enough])
                pending.append(pool.submit(compute, ids, neighbours, weights))
                _keep_at_most(pending, 1)
        _keep_at_most(pending, 0)
    if sparse_ids:
        sparse = np.concatenate(sparse_ids)
        logger.info(
            "%d of %d points have fewer than 3 neighbours within %g m: "
            "their normals use their %d nearest",
            len(sparse),
            n,
            radius_m,
            FALLBACK_NEIGHBOURS,
        )
        _, neighbours = tree.query(tree.data[sparse], k=min(FALLBACK_NEIGHBOURS, n), workers=-1)
        in_tree_order[sparse] = _normals_of(columns, sparse, neighbours, None)
    normals = np.empty_like(in_tree_order)
    normals[order] = in_tree_order
    return orient_normals(normals, points, viewpoints)
