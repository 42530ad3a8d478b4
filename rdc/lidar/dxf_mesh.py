"""A CAD model's DXF file as a triangle mesh, minus the centroid (`dxf_to_ply.py`).

As the original's `dxf_to_ply.py`, a wireframe's edges make faces: every three edges that
close a triangle (a 3-cycle of the edge graph) are one face. The edges are the segments of
the model space's `LINE`, `POLYLINE` (2D and 3D) and `LWPOLYLINE` entities (consecutive
vertices, and the last to the first of a closed one: a closed 3-vertex polyline is a
triangle), block references expanded. The faces a DXF holds are taken as well: `3DFACE`
(a quadrilateral as two triangles), `MESH` and the polyface and polygon-mesh `POLYLINE`s
(their polygons as fans). Corners are merged where their coordinates are equal (exactly,
as written); zero-area triangles (three edges along one line) and faces found twice are
dropped. Faces read from the file keep their winding; a triangle found from edges has its
corners in the order of their first appearance (a wireframe has no orientation).

The 3-cycles are found with sparse matrices: each edge oriented from its lower- to its
higher-ranked vertex (rank: degree, then index, so that no vertex has more than
`sqrt(2 E)` edges out), and for each edge `(a, b)` the vertices `c` both `a` and `b` point
to are the products of their rows, in chunks of edges: `O(E sqrt(E))` at worst, without a
Python loop over vertices.

DXF files are read with `ezdxf`, the `dxf` extra (`pip install ".[dxf]"`).
"""

from __future__ import annotations

import itertools
import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import sparse

from rdc.errors import RdcError
from rdc.formats.centroid import check_centred_precision
from rdc.formats.mesh import TriangleMesh

logger = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

EDGE_CHUNK = 200_000
"""Edges whose common neighbours are found in one sparse product."""
DEGENERATE_AREA = 1e-12
"""A triangle whose area is below this share of its longest edge squared is dropped."""


@dataclass
class DxfGeometry:
    """What a DXF's model space gives: segments and faces, in its coordinates."""

    edges: F64
    """`(E, 2, 3)` segments' ends."""
    faces: F64
    """`(F, 3, 3)` triangles' corners (a quadrilateral or polygon already as triangles)."""
    entities: Counter[str] = field(default_factory=Counter)
    """The entities read, by DXF type."""


def _ezdxf() -> Any:
    try:
        import ezdxf
    except ImportError as error:
        raise RdcError(
            "reading DXF files needs the ezdxf package, which is not installed",
            fix='pip install ".[dxf]" in the project folder (or pip install ezdxf)',
        ) from error
    return ezdxf


def _fan(polygon: list[Any]) -> list[tuple[Any, Any, Any]]:
    return [(polygon[0], polygon[k], polygon[k + 1]) for k in range(1, len(polygon) - 1)]


def _segments(points: list[Any], closed: bool) -> list[tuple[Any, Any]]:
    pairs = list(itertools.pairwise(points))
    if closed and len(points) > 2:
        pairs.append((points[-1], points[0]))
    return pairs


def read_dxf(path: Path | str) -> DxfGeometry:
    """The segments and faces of the model space of the DXF file `path` (module
    docstring). Raises `RdcError` naming the file when it is missing or not a DXF file,
    or when ezdxf is not installed."""
    path = Path(path)
    ezdxf = _ezdxf()
    from ezdxf.disassemble import recursive_decompose
    from ezdxf.render import MeshBuilder

    if not path.is_file():
        raise RdcError("no such DXF file", path=path, fix="give the DXF file of the model")
    try:
        document = ezdxf.readfile(path)
    except (OSError, ezdxf.DXFError, UnicodeDecodeError) as error:
        raise RdcError(
            f"not a readable DXF file: {error}",
            path=path,
            fix="check that it opens in a CAD program, or export it again as DXF",
        ) from error
    edges: list[tuple[Any, Any]] = []
    faces: list[tuple[Any, Any, Any]] = []
    entities: Counter[str] = Counter()
    for item in recursive_decompose(document.modelspace()):
        entity: Any = item  # LINE, POLYLINE, ...: told apart by their DXF type
        kind = entity.dxftype()
        if kind == "LINE":
            edges.append((entity.dxf.start, entity.dxf.end))
        elif kind == "LWPOLYLINE":
            edges += _segments(list(entity.vertices_in_wcs()), bool(entity.closed))
        elif kind == "POLYLINE" and (entity.is_poly_face_mesh or entity.is_polygon_mesh):
            mesh = MeshBuilder.from_polyface(entity)
            for face in mesh.faces:
                faces += _fan([mesh.vertices[i] for i in face])
        elif kind == "POLYLINE":
            edges += _segments(list(entity.points_in_wcs()), bool(entity.is_closed))
        elif kind == "3DFACE":
            faces += _fan(list(entity.wcs_vertices()))
        elif kind == "MESH":
            mesh = MeshBuilder.from_mesh(entity)
            for face in mesh.faces:
                faces += _fan([mesh.vertices[i] for i in face])
        else:
            continue
        entities[kind] += 1
    return DxfGeometry(
        np.array([[tuple(a), tuple(b)] for a, b in edges], dtype=np.float64).reshape(-1, 2, 3),
        np.array([[tuple(c) for c in face] for face in faces], dtype=np.float64).reshape(-1, 3, 3),
        entities,
    )


def triangles_from_edges(edges: npt.ArrayLike, n_vertices: int) -> I64:
    """`(T, 3)` vertex indices of every 3-cycle of the undirected graph of `edges` (`(E, 2)`
    vertex indices; loops and repeated edges ignored), each once, its corners in increasing
    rank (module docstring)."""
    pairs = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    if len(pairs) == 0:
        return np.empty((0, 3), np.int64)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    degree = np.bincount(pairs.ravel(), minlength=n_vertices)
    rank = np.empty(n_vertices, dtype=np.int64)
    rank[np.lexsort((np.arange(n_vertices), degree))] = np.arange(n_vertices)
    low = np.where(rank[pairs[:, 0]] < rank[pairs[:, 1]], pairs[:, 0], pairs[:, 1])
    high = pairs[:, 0] + pairs[:, 1] - low
    forward = sparse.csr_matrix(
        (np.ones(len(low), dtype=np.int8), (low, high)), shape=(n_vertices, n_vertices)
    )
    found = []
    for start in range(0, len(low), EDGE_CHUNK):
        a, b = low[start : start + EDGE_CHUNK], high[start : start + EDGE_CHUNK]
        common = forward[a].multiply(forward[b]).tocoo()
        found.append(np.column_stack([a[common.row], b[common.row], common.col]))
    return np.concatenate(found).astype(np.int64)


def _non_degenerate(vertices: F64, faces: I64) -> npt.NDArray[np.bool_]:
    corners = vertices[faces]
    u, v = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area2 = np.linalg.norm(np.cross(u, v), axis=1)
    sides = np.stack([u, v, corners[:, 2] - corners[:, 1]], axis=1)
    longest2 = (sides**2).sum(axis=2).max(axis=1)
    keep: npt.NDArray[np.bool_] = area2 > DEGENERATE_AREA * longest2
    return keep


@dataclass(frozen=True)
class DxfMesh:
    """A DXF's mesh and where its faces came from."""

    mesh: TriangleMesh
    from_file: int
    """Faces the DXF held (3DFACE, MESH, polyface)."""
    from_edges: int
    """Faces found as 3-cycles of its edges (not among those it held)."""
    edges: int
    entities: Counter[str]


def dxf_to_mesh(path: Path | str, centroid: npt.ArrayLike | None = None) -> DxfMesh:
    """The triangle mesh of the DXF file `path` (module docstring) minus `centroid` (none
    subtracted without one), float32 within 1 mm (`rdc.formats.centroid`: `RdcError`
    otherwise). Raises `RdcError` when the file gives no face at all."""
    path = Path(path)
    geometry = read_dxf(path)
    offset = np.zeros(3) if centroid is None else np.asarray(centroid, dtype=np.float64)
    corners = np.concatenate([geometry.faces.reshape(-1, 3), geometry.edges.reshape(-1, 3)])
    if len(corners) == 0:
        raise RdcError(
            "no line, polyline or face in its model space",
            path=path,
            fix="give the DXF file of the model's wireframe or faces",
        )
    points, index = np.unique(corners, axis=0, return_inverse=True)
    index = index.reshape(-1)
    n_face_corners = geometry.faces.shape[0] * 3
    held = index[:n_face_corners].reshape(-1, 3)
    wired = triangles_from_edges(index[n_face_corners:].reshape(-1, 2), len(points))
    faces = np.concatenate([held, wired])
    keep = _non_degenerate(points, faces)
    faces, held_kept = faces[keep], int(np.count_nonzero(keep[: len(held)]))
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    first.sort()  # the file's faces first, each with its winding
    faces = faces[first]
    from_file = int(np.count_nonzero(first < held_kept))
    if len(faces) == 0:
        raise RdcError(
            f"no face: its {len(geometry.edges)} edges close no triangle and it holds no "
            "3DFACE, MESH or polyface",
            path=path,
            fix="give a wireframe whose faces are triangles (each face's three edges drawn), "
            "or a DXF holding faces",
        )
    used = np.unique(faces)
    try:
        check_centred_precision(points[used].min(axis=0), points[used].max(axis=0), offset, path)
    except RdcError as error:
        raise RdcError(
            error.what,
            path=path,
            fix="give --centroid_path, the centroid las2ply.py wrote for the scene's lidar "
            "(the mesh is stored in float32, as the lidar's clouds)",
        ) from error
    mesh = TriangleMesh(points - offset, faces).select_faces(np.arange(len(faces)))
    return DxfMesh(mesh, from_file, len(faces) - from_file, len(geometry.edges), geometry.entities)
