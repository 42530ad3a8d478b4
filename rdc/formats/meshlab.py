"""MeshLab projects (`.mlp`): several clouds and the transform that places each.

The file is XML, as MeshLab writes it:

    <!DOCTYPE MeshLabDocument>
    <MeshLabProject>
     <MeshGroup>
      <MLMesh label="cloud.ply" filename="Lidar/cloud.ply" visible="1">
       <MLMatrix44>
    1 0 0 0
    0 1 0 0
    0 0 1 0
    0 0 0 1
    </MLMatrix44>
      </MLMesh>
     </MeshGroup>
     <RasterGroup/>
    </MeshLabProject>

Each `MLMatrix44` is 4 rows of 4 numbers, row-major, with the translation in
the last column: `project_from_mesh`, mapping a point of the mesh file
(column vector, homogeneous) into the project's frame, as MeshLab and ETH3D's
tools read it. File names are relative to the `.mlp`'s folder.

The operations of the original's `meshlab_xml_writer.py`: `create_project`,
`add_meshes` (at a start index), `transform_project` (left-multiply every
matrix, optionally by the inverse) and `remove_mesh`. Reading keeps a
`RasterGroup` and extra mesh attributes; writing is atomic.

The project's clouds: `load_project_cloud` reads every scan of a project, each placed by
its matrix (`placed_cloud`, `transform_cloud`), as one `PointCloud` in the project's
frame (the lidar of `aligned.mlp` for steps 9 and 10).
"""

from __future__ import annotations

import logging
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_cloud
from rdc.fsutil import write_text_atomic

logger = logging.getLogger(__name__)

DOCTYPE = "<!DOCTYPE MeshLabDocument>"


@dataclass(frozen=True)
class MeshLabMesh:
    """One mesh (or cloud) of a project.

    Attributes:
        path: the mesh file, absolute (resolved against the `.mlp`'s folder on reading).
        label: its name in MeshLab (default: the file name).
        project_from_mesh: (4, 4) float64 transform, row-major as written.
        attributes: other `MLMesh` attributes to keep (e.g. `visible`).
    """

    path: Path
    label: str
    project_from_mesh: np.ndarray = field(default_factory=lambda: np.eye(4))
    attributes: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class MeshLabProject:
    """A project: its meshes in order, and the raster group kept verbatim."""

    meshes: tuple[MeshLabMesh, ...]
    raster_group: ET.Element | None = None

    def __len__(self) -> int:
        return len(self.meshes)


def check_transform(matrix: npt.ArrayLike, what: str = "transform") -> np.ndarray:
    """`matrix` as a (4, 4) float64 affine transform; a (3, 4) one gets its last row.

    Raises `ValueError` for another shape, non-finite values or a last row other
    than (0, 0, 0, 1).
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape == (3, 4):
        m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
    if m.shape != (4, 4):
        raise ValueError(f"{what}: shape {m.shape} but expected (4, 4) or (3, 4).")
    if not np.isfinite(m).all():
        raise ValueError(f"{what}: non-finite values.")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{what}: last row {m[3]} but expected 0 0 0 1.")
    return m


def mesh(
    path: Path | str, label: str | None = None, project_from_mesh: npt.ArrayLike | None = None
) -> MeshLabMesh:
    """A `MeshLabMesh` for `path` (made absolute), identity transform unless given."""
    path = Path(path).absolute()
    transform = np.eye(4) if project_from_mesh is None else check_transform(project_from_mesh)
    return MeshLabMesh(path=path, label=label or path.name, project_from_mesh=transform)


def read_project(mlp_path: Path | str) -> MeshLabProject:
    """Read a `.mlp` file. Raises `RdcError` for a missing or malformed one."""
    mlp_path = Path(mlp_path)
    if not mlp_path.is_file():
        raise RdcError("no such MeshLab project", path=mlp_path, fix="check the path")
    try:
        root = ET.parse(mlp_path).getroot()
    except ET.ParseError as error:
        raise RdcError(f"not a valid MeshLab project (XML): {error}", path=mlp_path) from error
    if root.tag != "MeshLabProject":
        raise RdcError(f"root element is <{root.tag}>, expected <MeshLabProject>", path=mlp_path)
    group = root.find("MeshGroup")
    meshes: list[MeshLabMesh] = []
    for element in [] if group is None else group.findall("MLMesh"):
        filename = element.get("filename")
        if not filename:
            raise RdcError("an MLMesh has no filename", path=mlp_path)
        matrix_element = element.find("MLMatrix44")
        if matrix_element is None or not (matrix_element.text or "").strip():
            transform = np.eye(4)
        else:
            try:
                values = np.array((matrix_element.text or "").split(), dtype=np.float64)
                transform = check_transform(values.reshape(4, 4), f"matrix of {filename}")
            except ValueError as error:
                raise RdcError(f"bad MLMatrix44 for {filename}: {error}", path=mlp_path) from error
        path = Path(filename.replace("\\", "/"))  # a project saved on Windows
        if not path.is_absolute():
            path = (mlp_path.parent / path).absolute()
        attributes = {k: v for k, v in element.attrib.items() if k not in ("label", "filename")}
        meshes.append(
            MeshLabMesh(
                path=Path(os.path.normpath(path)),
                label=element.get("label") or path.name,
                project_from_mesh=transform,
                attributes=attributes,
            )
        )
    return MeshLabProject(meshes=tuple(meshes), raster_group=root.find("RasterGroup"))


def _relative(path: Path, folder: Path) -> str:
    try:
        return Path(os.path.relpath(path.absolute(), folder.absolute())).as_posix()
    except ValueError:  # another drive (Windows)
        return path.absolute().as_posix()


def _matrix_text(matrix: np.ndarray) -> str:
    rows = [" ".join(repr(float(v)) for v in row) + " " for row in matrix]
    return "\n" + "\n".join(rows) + "\n"


def project_to_xml(project: MeshLabProject, mlp_path: Path | str) -> str:
    """The XML text of `project` written at `mlp_path` (file names relative to its folder)."""
    folder = Path(mlp_path).absolute().parent
    root = ET.Element("MeshLabProject")
    group = ET.SubElement(root, "MeshGroup")
    for item in project.meshes:
        attributes = {"label": item.label, "filename": _relative(item.path, folder)}
        attributes.update({"visible": "1"} | item.attributes)
        element = ET.SubElement(group, "MLMesh", attributes)
        matrix = ET.SubElement(element, "MLMatrix44")
        matrix.text = _matrix_text(check_transform(item.project_from_mesh))
    if project.raster_group is not None:
        root.append(project.raster_group)
    else:
        ET.SubElement(root, "RasterGroup")
    ET.indent(root, space=" ")
    # ET.indent also indents the matrix text's last line; MeshLab does not mind
    return DOCTYPE + "\n" + ET.tostring(root, encoding="unicode") + "\n"


def write_project(project: MeshLabProject, mlp_path: Path | str) -> Path:
    """Write `project` to `mlp_path` atomically (file names relative to its folder)."""
    mlp_path = Path(mlp_path)
    write_text_atomic(mlp_path, project_to_xml(project, mlp_path))
    logger.debug("wrote %s (%d meshes)", mlp_path, len(project))
    return mlp_path


def create_project(
    mlp_path: Path | str,
    model_paths: Sequence[Path | str],
    labels: Sequence[str] | None = None,
    transforms: Sequence[npt.ArrayLike] | None = None,
) -> MeshLabProject:
    """Write a new project of `model_paths` (identity transforms unless given) and return it."""
    if labels is not None and len(labels) != len(model_paths):
        raise ValueError(f"{len(labels)} labels for {len(model_paths)} models.")
    if transforms is not None and len(transforms) != len(model_paths):
        raise ValueError(f"{len(transforms)} transforms for {len(model_paths)} models.")
    meshes = tuple(
        mesh(
            path,
            None if labels is None else labels[i],
            None if transforms is None else transforms[i],
        )
        for i, path in enumerate(model_paths)
    )
    project = MeshLabProject(meshes=meshes)
    write_project(project, mlp_path)
    return project


def add_meshes(
    project: MeshLabProject,
    model_paths: Sequence[Path | str],
    start_index: int | None = None,
    transforms: Sequence[npt.ArrayLike] | None = None,
    labels: Sequence[str] | None = None,
) -> MeshLabProject:
    """`project` with `model_paths` inserted at `start_index` (default: appended), placed
    by `transforms` (identity unless given) and named `labels` (default: file names)."""
    if labels is not None and len(labels) != len(model_paths):
        raise ValueError(f"{len(labels)} labels for {len(model_paths)} models.")
    if transforms is not None and len(transforms) != len(model_paths):
        raise ValueError(f"{len(transforms)} transforms for {len(model_paths)} models.")
    index = len(project.meshes) if start_index is None else start_index
    if not -len(project.meshes) <= index <= len(project.meshes):
        raise RdcError(
            f"start index {index} is outside the project's {len(project.meshes)} meshes",
            fix=f"give an index from 0 to {len(project.meshes)}",
        )
    if index < 0:
        index += len(project.meshes)
    added = tuple(
        mesh(
            path,
            None if labels is None else labels[i],
            None if transforms is None else transforms[i],
        )
        for i, path in enumerate(model_paths)
    )
    meshes = project.meshes[:index] + added + project.meshes[index:]
    return replace(project, meshes=meshes)


def remove_mesh(project: MeshLabProject, index: int) -> MeshLabProject:
    """`project` without its mesh number `index` (0-based; negative counts from the end)."""
    n = len(project.meshes)
    if not -n <= index < n:
        raise RdcError(
            f"no mesh {index} in a project of {n} meshes", fix=f"give an index from 0 to {n - 1}"
        )
    index %= n
    return replace(project, meshes=project.meshes[:index] + project.meshes[index + 1 :])


def transform_project(
    project: MeshLabProject, transform: npt.ArrayLike, inverse: bool = False
) -> MeshLabProject:
    """Every mesh's `project_from_mesh` left-multiplied by `transform` (or its inverse).

    With `transform` = `new_from_project`, the result places every mesh in the
    new frame: `new_from_mesh = new_from_project @ project_from_mesh`.
    """
    matrix = check_transform(transform)
    if inverse:
        matrix = np.linalg.inv(matrix)
    meshes = tuple(
        replace(m, project_from_mesh=matrix @ m.project_from_mesh) for m in project.meshes
    )
    return replace(project, meshes=meshes)


def set_transforms(project: MeshLabProject, transforms: Sequence[npt.ArrayLike]) -> MeshLabProject:
    """`project` with new `project_from_mesh` matrices, one per mesh."""
    if len(transforms) != len(project.meshes):
        raise ValueError(f"{len(transforms)} transforms for {len(project.meshes)} meshes.")
    meshes = tuple(
        replace(m, project_from_mesh=check_transform(t))
        for m, t in zip(project.meshes, transforms, strict=True)
    )
    return replace(project, meshes=meshes)


def read_transform(path: Path | str) -> np.ndarray:
    """A 4x4 (or 3x4) matrix from a text file, as CloudCompare and the original write it.

    Raises `RdcError` when the file is missing or holds no such matrix.
    """
    path = Path(path)
    if not path.is_file():
        raise RdcError("no such transform file", path=path, fix="check the path")
    try:
        values = np.array(path.read_text().replace(",", " ").split(), dtype=np.float64)
        if values.size == 16:
            return check_transform(values.reshape(4, 4))
        if values.size == 12:
            return check_transform(values.reshape(3, 4))
        raise ValueError(f"{values.size} numbers but expected 16 (4x4) or 12 (3x4)")
    except ValueError as error:
        raise RdcError(
            f"not a 4x4 transform: {error}", path=path, fix="write 4 rows of 4 numbers"
        ) from error


def transform_cloud(cloud: PointCloud, project_from_mesh: np.ndarray) -> PointCloud:
    """`cloud` mapped by a 4 x 4 similarity or affine transform (positions float32).

    Normals are mapped with the inverse transpose and re-normalised, so a
    transform holding a scale (a similarity) keeps them right.
    """
    matrix = np.asarray(project_from_mesh, dtype=np.float64)
    linear, offset = matrix[:3, :3], matrix[:3, 3]
    identity = np.allclose(matrix, np.eye(4))
    xyz = cloud.xyz if identity else cloud.xyz.astype(np.float64) @ linear.T + offset
    normals = cloud.normals
    if normals is not None and not identity:
        mapped = normals.astype(np.float64) @ np.linalg.inv(linear)  # (A^-T n) as rows
        length = np.linalg.norm(mapped, axis=1, keepdims=True)
        normals = (mapped / np.where(length > 0, length, 1.0)).astype(np.float32)
    return PointCloud(
        xyz=np.asarray(xyz, dtype=np.float32),
        colors=cloud.colors,
        intensity=cloud.intensity,
        normals=normals,
    )


def placed_cloud(path: Path | str, project_from_mesh: np.ndarray) -> PointCloud:
    """The cloud of one mesh file in the project frame."""
    return transform_cloud(read_cloud(path), project_from_mesh)


def load_project_cloud(mlp_path: Path | str) -> PointCloud:
    """Every scan of the MeshLab project `mlp_path`, placed in its frame and stacked."""
    project = read_project(mlp_path)
    if not project.meshes:
        raise RdcError("the MeshLab project lists no scan", path=mlp_path)
    clouds = []
    for item in project.meshes:
        cloud = placed_cloud(item.path, item.project_from_mesh)
        logger.info("%s: %d points", item.path.name, len(cloud.xyz))
        clouds.append(cloud)
    return clouds[0] if len(clouds) == 1 else PointCloud.concatenate(clouds)
