"""Triangle meshes (occlusion mesh, splats) and their PLY files.

A mesh is float32 vertices and int32 triangles, in the frame its maker states
(here always the reconstruction's world frame, metres). PLY files are binary
little-endian with a `vertex` element (`x`, `y`, `z`) and a `face` element
(`vertex_indices`, uchar count + int32 indices), as COLMAP, MeshLab and ETH3D
read and write them. Polygons with more than 3 vertices are read as fans.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from plyfile import PlyData

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)


@dataclass
class TriangleMesh:
    """Vertices (V, 3) float32 metres and faces (F, 3) int32 vertex indices."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        if len(self.faces) and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices)):
            raise ValueError(
                f"face indices span [{self.faces.min()}, {self.faces.max()}] "
                f"but there are {len(self.vertices)} vertices."
            )

    def __len__(self) -> int:
        return len(self.faces)

    @classmethod
    def empty(cls) -> TriangleMesh:
        return cls(np.empty((0, 3), np.float32), np.empty((0, 3), np.int32))

    def triangles(self, dtype: type = np.float64) -> np.ndarray:
        """(F, 3, 3) corner positions of every face."""
        return self.vertices[self.faces].astype(dtype)

    def select_faces(self, keep: np.ndarray) -> TriangleMesh:
        """The faces picked by a mask or index array, without the vertices they no longer use."""
        faces = self.faces[keep]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        return TriangleMesh(self.vertices[used], inverse.reshape(-1, 3).astype(np.int32))

    @staticmethod
    def concatenate(meshes: list[TriangleMesh]) -> TriangleMesh:
        if not meshes:
            return TriangleMesh.empty()
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return TriangleMesh(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        )


def _faces_from_lists(lists: np.ndarray) -> np.ndarray:
    """Triangles from an object array of polygons (fans for polygons of more than 3 vertices)."""
    out: list[np.ndarray] = []
    for polygon in lists:
        polygon = np.asarray(polygon, dtype=np.int64)
        if len(polygon) < 3:
            continue
        fan = np.column_stack([np.full(len(polygon) - 2, polygon[0]), polygon[1:-1], polygon[2:]])
        out.append(fan)
    return np.concatenate(out) if out else np.empty((0, 3), np.int64)


def read_mesh(path: Path | str) -> TriangleMesh:
    """Read a PLY triangle mesh. Raises `RdcError` when it is missing or has no vertices."""
    path = Path(path)
    if not path.is_file():
        raise RdcError("no such mesh file", path=path, fix="run the occlusion mesh step first")
    try:
        ply = PlyData.read(str(path), known_list_len={"face": {"vertex_indices": 3}})
        faces_known = True
    except Exception:  # not all triangles, or another list name: read the general way
        ply, faces_known = None, False
    try:
        if ply is None:
            ply = PlyData.read(str(path))
    except Exception as error:
        raise RdcError(f"cannot read PLY mesh: {error}", path=path) from error
    names = [element.name for element in ply.elements]
    if "vertex" not in names:
        raise RdcError(f"no 'vertex' element (elements: {names})", path=path)
    vertex = ply["vertex"].data
    vertices = np.column_stack([np.asarray(vertex[a], dtype=np.float32) for a in "xyz"])
    if "face" not in names or len(ply["face"].data) == 0:
        return TriangleMesh(vertices, np.empty((0, 3), np.int32))
    face = ply["face"].data
    list_name = next(
        (n for n in ("vertex_indices", "vertex_index") if n in (face.dtype.names or ())), None
    )
    if list_name is None:
        raise RdcError(f"faces have no vertex_indices ({face.dtype.names})", path=path)
    lists = face[list_name]
    if faces_known and lists.dtype != object:
        faces = np.asarray(lists, dtype=np.int64).reshape(-1, 3)
    else:
        faces = _faces_from_lists(lists)
    return TriangleMesh(vertices, faces)


def write_mesh(path: Path | str, mesh: TriangleMesh, comments: tuple[str, ...] = ()) -> Path:
    """Write `mesh` as a binary little-endian PLY, atomically: the bytes plyfile writes,
    from two array copies (plyfile writes list properties one face at a time, far slower on
    the small scene's 1.8 million triangles: docs/sfm_profile.md, "Figures behind some
    defaults of steps 4, 8 and 9")."""
    path = Path(path)
    header = [
        "ply",
        "format binary_little_endian 1.0",
        *(f"comment {comment}" for comment in comments),
        f"element vertex {len(mesh.vertices)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(mesh.faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    face = np.empty(len(mesh.faces), dtype=[("count", "u1"), ("vertex_indices", "<i4", (3,))])
    face["count"] = 3
    face["vertex_indices"] = mesh.faces
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        stream.write(("\n".join(header) + "\n").encode("ascii"))
        stream.write(mesh.vertices.astype("<f4", copy=False).tobytes())
        stream.write(face.tobytes())
    logger.debug("wrote %d vertices, %d faces to %s", len(mesh.vertices), len(mesh.faces), path)
    return path
