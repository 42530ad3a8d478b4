"""pcl_util's programs, run when `--pcl_util` points to their build folder.

`pcl_util/` (C++17, PCL; `docs/pcl_util.md`) builds the original's six small PCL programs.
Without `--pcl_util`, rdc's own code does their jobs; with it, the programs run where the
original's pipeline runs them, with these command lines:

- step 1, outlier removal of every scan: `CloudSOR --input Lidar/<scan>.ply --output
  Lidar/<scan>_filtered.ply --knn K --std STD` (`--SOR K STD`), in place of
  `rdc.lidar.filtering.remove_statistical_outliers`; then, with `--pointcloud_resolution
  R`, `PointCloudSubsampler --point_cloud_path Lidar/<scan>_filtered.ply --output
  Lidar/<scan>_subsampled.ply --resolution R --mode nearest` in place of
  `rdc.lidar.filtering.voxel_subsample` (the same points);
- step 8 (`--registration_method simple`): the reconstruction's cloud cleaned by the same
  `CloudSOR`, then `CloudRegistrator --georef <cleaned> --lidar <the lidar clouds of
  lidar.mlp, placed and merged> --output_matrix <matrix> --init_matrix <start>
  --with_scale 1 --resolution <the finest voxel of rdc's ICP>` from the same starts as
  rdc's own ICP (`rdc.lidar.registration.START_OFFSETS_M`), its result judged by the same
  plausibility test; the matrix is then written as `matrix_thorough.txt` (the format
  CloudRegistrator writes too);
- step 9: `CreateVisFile --georef_dense Thorough/georef_dense.ply --lidar
  Lidar/lidar_with_normals.ply --output_cloud Thorough/dense/fused.ply --resolution
  MESH_RESOLUTION`, which writes `fused.ply` and `fused.ply.vis`; the step reads them back
  (the cloud, and the `.vis` checked against it) and makes the occlusion mesh from them.

No step runs the other two, as in the original's last pipeline: `mesh_triangulator`
(`MeshTriangulator`, the original's earlier occlusion mesh, which gave the tiny scene twice
the outliers of rdc's Poisson mesh) and `normals_transfer` (`NormalsTransfer`, which no
script of the original runs) are for running by hand (docs/pcl_util.md).

The programs are looked for at the top of the `--pcl_util` folder (where CMake puts them)
and in its `bin/` subfolder. A missing or non-executable one stops the step with an
`RdcError` naming it and how to build it.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.external import find_built_program, run_program
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.meshlab import load_project_cloud, read_project, read_transform
from rdc.fsutil import atomic_path
from rdc.lidar.icp import IcpOptions, IcpResult, estimate_spacing

logger = logging.getLogger(__name__)

CLOUD_SOR = "CloudSOR"
CLOUD_REGISTRATOR = "CloudRegistrator"
CREATE_VIS_FILE = "CreateVisFile"
POINT_CLOUD_SUBSAMPLER = "PointCloudSubsampler"
MESH_TRIANGULATOR = "MeshTriangulator"
NORMALS_TRANSFER = "NormalsTransfer"
PROGRAMS = (
    CLOUD_SOR,
    CLOUD_REGISTRATOR,
    CREATE_VIS_FILE,
    POINT_CLOUD_SUBSAMPLER,
    MESH_TRIANGULATOR,
    NORMALS_TRANSFER,
)

BUILD_FIX = (
    "build pcl_util with ./install_dependencies.sh (or: cmake -S pcl_util -B pcl_util/build "
    "&& cmake --build pcl_util/build) and give --pcl_util that build folder, or leave "
    "--pcl_util out to use rdc's own code"
)
RUN_FIX = "see its output in the --log file, or leave --pcl_util out to use rdc's own code"

_RESULT = re.compile(r"^result (.*)$")


def find_program(build: Path | str, name: str) -> Path:
    """The executable `name` in the pcl_util build folder `build` (top level, else `bin/`)."""
    return find_built_program(
        build,
        name,
        owner="pcl_util's",
        option="--pcl_util",
        folder_fix=BUILD_FIX,
        build_fix=BUILD_FIX,
    )


def check_programs(build: Path | str, *names: str) -> None:
    """Stop now (an `RdcError`) unless every program `names` is in `build`."""
    for name in names:
        find_program(build, name)


def _number(value: float) -> str:
    return format(float(value), ".17g")


Argument = str | os.PathLike[str]


def _write(
    build: Path | str, name: str, output: Path, arguments: Callable[[Path], list[Argument]]
) -> Path:
    """Run program `name` of `build` with `arguments(temporary output)`, the output then
    renamed onto `output` (never half-written)."""
    exe = find_program(build, name)
    with atomic_path(output) as tmp:
        run_program([exe, *arguments(tmp)], fix=RUN_FIX)
        if not tmp.is_file():
            raise RdcError(f"pcl_util's {name} succeeded but wrote nothing", path=output)
    return Path(output)


def cloud_sor(build: Path | str, input_ply: Path, output_ply: Path, k: int, std: float) -> Path:
    """`CloudSOR` of `input_ply` into `output_ply` (written atomically): PCL's statistical
    outlier removal with `k` neighbours and `std` standard deviations."""
    return _write(
        build,
        CLOUD_SOR,
        output_ply,
        lambda tmp: [
            "--input", input_ply, "--output", tmp, "--knn", str(int(k)), "--std", _number(std)
        ],
    )  # fmt: skip


def point_cloud_subsampler(
    build: Path | str,
    input_ply: Path,
    output_ply: Path,
    resolution_m: float,
    mode: str = "nearest",
) -> Path:
    """`PointCloudSubsampler` of `input_ply` into `output_ply` (atomically): one point per
    voxel of side `resolution_m`, the point nearest its voxel's mean, unchanged (`mode`
    "nearest", as `rdc.lidar.filtering.voxel_subsample`), or that mean ("centroid", the
    original's, as `VoxelMode.CENTROID`)."""
    return _write(
        build,
        POINT_CLOUD_SUBSAMPLER,
        output_ply,
        lambda tmp: [
            "--point_cloud_path", input_ply, "--output", tmp,
            "--resolution", _number(resolution_m), "--mode", mode,
        ],
    )  # fmt: skip


def mesh_triangulator(
    build: Path | str,
    cloud_with_normals: Path,
    output_mesh: Path,
    resolution_m: float,
    extra: dict[str, float | str] | None = None,
) -> Path:
    """`MeshTriangulator`: the greedy projection triangulation of `cloud_with_normals`
    subsampled at `resolution_m` (as step 9 subsamples the lidar for `fused.ply`), written
    to `output_mesh` (atomically) as `rdc.formats.mesh.write_mesh` writes a mesh. `extra`:
    further options, e.g. `{"mu": 3, "max_surface_angle": 45}`."""

    def arguments(tmp: Path) -> list[Argument]:
        args: list[Argument] = [
            "--point_normal_cloud_path", cloud_with_normals, "--out_mesh", tmp,
            "--resolution", _number(resolution_m),
        ]  # fmt: skip
        for name, value in (extra or {}).items():
            args += [f"--{name}", value if isinstance(value, str) else _number(value)]
        return args

    return _write(build, MESH_TRIANGULATOR, output_mesh, arguments)


def normals_transfer(
    build: Path | str,
    georef_dense: Path,
    lidar_with_normals: Path,
    output_cloud: Path,
    *,
    georef_matrix: Path | None = None,
    knn: int = 6,
    std: float = 0.1,
) -> Path:
    """`NormalsTransfer`: `lidar_with_normals` written to `output_cloud` (atomically) with
    each normal flipped that points away from the normal of its nearest point of
    `georef_dense` (cleaned by a statistical outlier removal with `knn` neighbours and `std`
    standard deviations, `knn` 0 for none, and moved by `georef_matrix`)."""

    def arguments(tmp: Path) -> list[Argument]:
        args: list[Argument] = [
            "--georef_dense", georef_dense, "--lidar", lidar_with_normals,
            "--output_cloud", tmp, "--knn", str(int(knn)), "--std", _number(std),
        ]  # fmt: skip
        if georef_matrix is not None:
            args += ["--georef_matrix", georef_matrix]
        return args

    return _write(build, NORMALS_TRANSFER, output_cloud, arguments)


def parse_result(lines: tuple[str, ...] | list[str]) -> dict[str, float]:
    """The `result key=value ...` line CloudRegistrator prints last, as numbers."""
    for line in reversed(lines):
        match = _RESULT.match(line.strip())
        if match:
            values = {}
            for item in match.group(1).split():
                key, _, value = item.partition("=")
                values[key] = float(value)
            return values
    raise RdcError(f"pcl_util's {CLOUD_REGISTRATOR} printed no result line", fix="rebuild pcl_util")


@dataclass
class CloudRegistrator:
    """`CloudRegistrator` of one reconstruction cloud onto one lidar cloud, from any start.

    Attributes:
        build: the pcl_util build folder.
        georef_ply: the reconstruction's cloud (moved).
        lidar_ply: the lidar cloud (fixed).
        folder: where the start and result matrices are written.
        with_scale: a similarity (True) or a rigid transform.
        extra: further options, e.g. `{"max_distance": 0.5, "weights": "uniform"}`.
    """

    build: Path
    georef_ply: Path
    lidar_ply: Path
    folder: Path
    with_scale: bool = True
    extra: dict[str, float | str] = field(default_factory=dict)

    def __call__(self, initial: np.ndarray) -> IcpResult:
        """Register from `initial` (4x4 target_from_source); the matrix and its figures."""
        exe = find_program(self.build, CLOUD_REGISTRATOR)
        start = self.folder / "start_matrix.txt"
        matrix_path = self.folder / "matrix.txt"
        np.savetxt(start, np.asarray(initial, dtype=np.float64), fmt="%.17g")
        matrix_path.unlink(missing_ok=True)
        args: list[str | os.PathLike[str]] = [
            exe, "--georef", self.georef_ply, "--lidar", self.lidar_ply,
            "--output_matrix", matrix_path, "--init_matrix", start,
            "--with_scale", "1" if self.with_scale else "0",
        ]  # fmt: skip
        for name, value in self.extra.items():
            args += [f"--{name}", value if isinstance(value, str) else _number(value)]
        completed = run_program(args, fix=RUN_FIX)
        figures = parse_result(completed.stdout_tail)
        matrix = read_transform(matrix_path)
        return IcpResult(
            target_from_source=matrix,
            scale=float(np.cbrt(np.linalg.det(matrix[:3, :3]))),
            rms_residual_m=figures.get("rms_residual_m", float("nan")),
            inlier_fraction=figures.get("inlier_fraction", 0.0),
        )


class SimpleRegistration:
    """Step 8's inputs made for `CloudRegistrator`: the reconstruction's cloud cleaned by
    `CloudSOR` (`--SOR`) and the lidar clouds of `lidar.mlp` as one PLY, in a temporary
    folder of the workspace removed with this object (`close`, or when it is collected).
    Calling it with a start registers from there (`CloudRegistrator.__call__`).

    The finest voxel is given as rdc's own ICP chooses it (twice the lidar's median point
    spacing on the same random sample, `rdc.lidar.icp.estimate_spacing`), so that both
    build the same pyramid: the registration of a sparse cloud moves by centimetres when
    that voxel changes by a fraction of a percent (measured on the tiny scene: 1.6 cm and
    0.026 degrees for 0.3 %), far more than the two programs differ on the same pyramid."""

    def __init__(
        self,
        build: Path,
        reconstruction_ply: Path,
        lidar_mlp: Path,
        k: int,
        std: float,
        scratch: Path | None = None,
    ) -> None:
        """`scratch`: where the temporary folder is made (default: beside `lidar_mlp`)."""
        check_programs(build, CLOUD_SOR, CLOUD_REGISTRATOR)
        self._folder = tempfile.TemporaryDirectory(
            prefix=".pcl_util_registration_", dir=scratch or lidar_mlp.parent
        )
        folder = Path(self._folder.name)
        cleaned = cloud_sor(build, reconstruction_ply, folder / "reconstruction_sor.ply", k, std)
        lidar = load_project_cloud(lidar_mlp).xyz.astype(np.float64)
        resolution = 2.0 * estimate_spacing(lidar, seed=IcpOptions().seed)
        self.registrator = CloudRegistrator(
            build,
            cleaned,
            lidar_ply(lidar_mlp, folder, lidar),
            folder,
            extra={"resolution": resolution},
        )

    def __call__(self, initial: np.ndarray) -> IcpResult:
        return self.registrator(initial)

    def close(self) -> None:
        self._folder.cleanup()


def lidar_ply(lidar_mlp: Path, folder: Path, xyz: np.ndarray | None = None) -> Path:
    """One PLY of the lidar clouds of `lidar_mlp` in its frame: the file itself when the
    project holds one PLY cloud, unmoved; else the clouds placed and merged (x, y, z) in
    `folder` (`xyz`: those points, when already loaded)."""
    project = read_project(lidar_mlp)
    if len(project.meshes) == 1:
        only = project.meshes[0]
        if only.path.suffix.lower() == ".ply" and np.allclose(only.project_from_mesh, np.eye(4)):
            return only.path
    merged = folder / "lidar.ply"
    points = load_project_cloud(lidar_mlp).xyz if xyz is None else xyz
    write_ply(merged, PointCloud(xyz=np.asarray(points, dtype=np.float32)))
    return merged


def create_vis_file(
    build: Path | str,
    georef_dense: Path,
    lidar_with_normals: Path,
    output_cloud: Path,
    resolution_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """`CreateVisFile`: `output_cloud` (fused.ply) and its `.vis`; returns the cloud it wrote
    ((M, 3) float64 positions, (M, 3) float32 normals), its `.vis` read and checked."""
    from rdc.formats.vis import read_vis

    exe = find_program(build, CREATE_VIS_FILE)
    run_program(
        [exe, "--georef_dense", georef_dense, "--lidar", lidar_with_normals,
         "--output_cloud", output_cloud, "--resolution", _number(resolution_m)],
        fix=RUN_FIX,
    )  # fmt: skip
    cloud = read_ply(output_cloud)
    if cloud.normals is None:
        raise RdcError(f"pcl_util's {CREATE_VIS_FILE} wrote no normals", path=output_cloud)
    read_vis(Path(f"{output_cloud}.vis"), expected_points=len(cloud))
    return cloud.xyz.astype(np.float64), cloud.normals
