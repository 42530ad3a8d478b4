"""pcl_util's programs (`pcl_util/`, C++ with PCL) against rdc's own code, and `--pcl_util`.

The programs are built once per session (`pcl_util_build`, tests/conftest.py); the tests
that run them skip, saying why, where cmake or PCL is not installed. The tests of a missing
program run everywhere. The slow ones on the tiny scene's pipeline are in
tests/test_pcl_util_pipeline.py.
"""

from __future__ import annotations

import io
import logging
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData
from scipy.spatial import cKDTree

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.meshlab import read_transform
from rdc.formats.vis import Visibility, read_vis, write_vis
from rdc.gt.occluders import transfer_visibility
from rdc.gt.occlusion_mesh import write_oriented_points
from rdc.gt.step import run_lidar_registration
from rdc.lidar.filtering import remove_statistical_outliers, statistical_outliers, voxel_means
from rdc.lidar.icp import IcpOptions, estimate_spacing, icp
from rdc.lidar.las2ply import las_to_ply
from rdc.lidar.normals import estimate_normals
from rdc.lidar.pcl_util import (
    CLOUD_REGISTRATOR,
    CLOUD_SOR,
    CREATE_VIS_FILE,
    PROGRAMS,
    CloudRegistrator,
    cloud_sor,
    create_vis_file,
    find_program,
)
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from rdc.steps import Context
from tests.lidar.lidar_scene import textured_scene
from tests.lidar.test_registration import _errors, _scene, _similarity

OPTIONS = {
    CLOUD_SOR: ("--input", "--output", "--knn", "--std"),
    CLOUD_REGISTRATOR: (
        "--georef", "--lidar", "--output_matrix", "--init_matrix", "--max_distance",
        "--max_iterations", "--with_scale", "--trim_sigmas", "--number_of_scales",
    ),
    CREATE_VIS_FILE: ("--georef_dense", "--lidar", "--output_cloud", "--resolution"),
}  # fmt: skip


def _run(build: Path, name: str, *args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(build / name), *map(str, args)], capture_output=True, text=True, timeout=300
    )


# ------------------------------------------------------------------------ the programs


@pytest.mark.parametrize("name", PROGRAMS)
def test_each_program_answers_help(pcl_util_build: Path, name: str) -> None:
    result = _run(pcl_util_build, name, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: {name} ")
    for option in OPTIONS[name]:
        assert option in result.stdout, option


def _arguments(name: str, cloud: Path, out: Path) -> list[str | Path]:
    if name == CLOUD_SOR:
        return ["--input", cloud, "--output", out / "sor.ply"]
    if name == CLOUD_REGISTRATOR:
        return ["--georef", cloud, "--lidar", cloud, "--output_matrix", out / "m.txt"]
    return ["--georef_dense", cloud, "--lidar", cloud, "--output_cloud", out / "fused.ply"]


@pytest.mark.parametrize("name", PROGRAMS)
def test_a_missing_or_unreadable_file_fails_with_a_message(
    pcl_util_build: Path, name: str, tmp_path: Path
) -> None:
    missing = tmp_path / "nowhere.ply"
    result = _run(pcl_util_build, name, *_arguments(name, missing, tmp_path))
    assert result.returncode == 1
    assert f"{name}: error:" in result.stderr and f"{missing}: no such file" in result.stderr
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"this is not a point cloud\n" * 10)
    result = _run(pcl_util_build, name, *_arguments(name, garbage, tmp_path))
    assert result.returncode == 1
    assert f"{garbage}: not a readable PLY file" in result.stderr
    empty = tmp_path / "empty.ply"
    empty.touch()
    result = _run(pcl_util_build, name, *_arguments(name, empty, tmp_path))
    assert result.returncode == 1 and "the file is empty" in result.stderr
    assert not any(p.name in ("sor.ply", "m.txt", "fused.ply") for p in tmp_path.iterdir())


@pytest.mark.parametrize("name", PROGRAMS)
def test_a_bad_command_line_is_a_usage_error(pcl_util_build: Path, name: str) -> None:
    result = _run(pcl_util_build, name, "--no_such_option", "1")
    assert result.returncode == 2
    assert f"usage: {name}" in result.stderr and "unknown option --no_such_option" in result.stderr
    result = _run(pcl_util_build, name)
    assert result.returncode == 2 and "is required" in result.stderr


def test_a_cloud_without_positions_or_visibility_is_refused(
    pcl_util_build: Path, tmp_path: Path
) -> None:
    header = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n"
    no_xyz = tmp_path / "no_xyz.ply"
    no_xyz.write_text(header)
    result = _run(pcl_util_build, CLOUD_SOR, "--input", no_xyz, "--output", tmp_path / "o.ply")
    assert result.returncode == 1 and "no 'x' property" in result.stderr
    dense = tmp_path / "dense.ply"
    write_ply(dense, PointCloud(np.zeros((3, 3), np.float32)))
    lidar = tmp_path / "lidar.ply"
    write_ply(lidar, PointCloud(np.zeros((3, 3), np.float32), normals=np.ones((3, 3), np.float32)))
    args = ["--georef_dense", dense, "--lidar", lidar, "--output_cloud", tmp_path / "f.ply"]
    result = _run(pcl_util_build, CREATE_VIS_FILE, *args)
    assert result.returncode == 1 and f"{dense}.vis: no such file" in result.stderr
    write_vis(Path(f"{dense}.vis"), Visibility.from_lists([[0], [1]]))  # 2 rows, 3 points
    result = _run(pcl_util_build, CREATE_VIS_FILE, *args)
    assert result.returncode == 1 and "holds 2 points but its cloud has 3" in result.stderr


# ------------------------------------------------------------------------ CloudSOR


def _sor_agreement(original: PointCloud, kept: PointCloud, expected: np.ndarray) -> float:
    """Share of `original`'s points on which `kept` (a subset of them) agrees with the mask
    `expected` (duplicated positions are kept or removed together)."""
    distance, _ = cKDTree(kept.xyz).query(original.xyz, k=1)
    return float(np.mean((distance == 0) == expected))


@pytest.mark.parametrize("std", [6.0, 3.0])
def test_cloud_sor_keeps_the_points_rdc_keeps_on_the_tiny_scan(
    pcl_util_build: Path, tiny_scene: Path, tmp_path: Path, std: float
) -> None:
    converted = las_to_ply([tiny_scene / "Input/Lidar/scan_01.las"], tmp_path, system="epsg:2154")
    ply = converted.clouds[0].ply_path
    scan = read_ply(ply)
    ours = statistical_outliers(scan.xyz, k=10, std_ratio=std).inliers
    out = cloud_sor(pcl_util_build, ply, tmp_path / "scan_01_filtered.ply", 10, std)
    theirs = read_ply(out)
    agreement = _sor_agreement(scan, theirs, ours)
    print(
        f"CloudSOR k=10 std={std:g} on the tiny scan: {len(theirs)} of {len(scan)} kept, rdc "
        f"{int(ours.sum())}; agreement {100 * agreement:.4f} %"
    )
    # Measured 2026-12-17: 99.9995 % at std 6 and 3 (one duplicated point of 204,106).
    assert agreement >= 0.999
    # every vertex property of the points kept, as they were (colours, intensity)
    properties = [p.name for p in PlyData.read(str(out))["vertex"].properties]
    assert properties == [p.name for p in PlyData.read(str(ply))["vertex"].properties]
    kept = cKDTree(theirs.xyz).query(scan.xyz, k=1)[0] == 0
    assert scan.colors is not None and theirs.colors is not None
    assert scan.intensity is not None and theirs.intensity is not None

    def rows(cloud: PointCloud, mask: slice | np.ndarray) -> np.ndarray:
        assert cloud.colors is not None and cloud.intensity is not None
        table = np.column_stack(
            [cloud.xyz[mask], cloud.colors[mask], cloud.intensity[mask]]
        ).astype(np.float64)
        return table[np.lexsort(table.T[::-1])]

    np.testing.assert_array_equal(rows(theirs, slice(None)), rows(scan, kept))


# ------------------------------------------------------------------------ CloudRegistrator


def test_cloud_registrator_recovers_a_similarity_as_rdc_does(
    pcl_util_build: Path, tmp_path: Path
) -> None:
    truth = _similarity(1.01, 0.6, (0.4, -0.3, 0.2))
    layout = _scene(tmp_path, truth)
    workspace = layout.workspace
    cleaned, _ = remove_statistical_outliers(read_ply(workspace.georef_dense_ply), 10, 3.0)
    write_ply(tmp_path / "cleaned.ply", cleaned)
    lidar = read_ply(workspace.lidar / "scan.ply")
    ours = icp(
        cleaned.xyz.astype(np.float64),
        lidar.xyz.astype(np.float64),
        options=IcpOptions(with_scale=True, max_normal_angle_deg=None),
    )
    # the same pyramid as rdc's (its finest voxel: twice the lidar's median spacing)
    resolution = 2 * estimate_spacing(lidar.xyz.astype(np.float64), seed=IcpOptions().seed)
    registrator = CloudRegistrator(
        pcl_util_build,
        tmp_path / "cleaned.ply",
        workspace.lidar / "scan.ply",
        tmp_path,
        extra={"resolution": resolution},
    )
    theirs = registrator(np.eye(4))
    to_truth = _errors(theirs.target_from_source, truth)
    to_rdc = _errors(theirs.target_from_source, ours.target_from_source)
    print(
        f"CloudRegistrator: {1000 * to_truth[0]:.2f} mm, {to_truth[1]:.5f} deg from the truth; "
        f"{1000 * to_rdc[0]:.2f} mm, {to_rdc[1]:.5f} deg, scale {to_rdc[2]:.2e} from rdc's; "
        f"inliers {100 * theirs.inlier_fraction:.1f} % (rdc {100 * ours.inlier_fraction:.1f} %)"
    )
    # Measured 2026-12-17: 2.1 mm and 0.001 deg from the truth, under 0.01 mm and 1e-5 deg
    # from rdc's (the same estimator on the same pyramid).
    assert to_truth[0] < 0.02 and to_truth[1] < 0.1 and to_truth[2] < 5e-4
    assert to_rdc[0] < 0.001 and to_rdc[1] < 0.001 and to_rdc[2] < 1e-5
    assert theirs.inlier_fraction == pytest.approx(ours.inlier_fraction, abs=0.02)
    assert theirs.rms_residual_m == pytest.approx(ours.rms_residual_m, rel=0.1)
    # the matrix written as step 8 writes matrix_thorough.txt (numpy's savetxt, "%.17g")
    text = (tmp_path / "matrix.txt").read_text()
    expected = io.StringIO()
    np.savetxt(expected, read_transform(tmp_path / "matrix.txt"), fmt="%.17g")
    assert text == expected.getvalue()


def test_cloud_registrator_rigid_and_from_a_start(pcl_util_build: Path, tmp_path: Path) -> None:
    truth = _similarity(1.0, 0.4, (0.3, 0.2, -0.2))
    layout = _scene(tmp_path, truth)
    start = truth.copy()
    start[:3, 3] += (0.5, -0.5, 0.5)  # well off, yet within the coarsest level's reach
    registrator = CloudRegistrator(
        pcl_util_build, layout.workspace.georef_dense_ply, layout.workspace.lidar / "scan.ply",
        tmp_path, with_scale=False, extra={"max_iterations": 40},
    )  # fmt: skip
    result = registrator(start)
    displacement, rotation_deg, _ = _errors(result.target_from_source, truth)
    assert result.scale == pytest.approx(1.0, abs=1e-9)
    assert displacement < 0.02 and rotation_deg < 0.1


def test_step_8_runs_cloud_sor_and_cloud_registrator(
    pcl_util_build: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    truth = _similarity(1.01, 0.6, (0.4, -0.3, 0.2))
    layout = _scene(tmp_path, truth)
    caplog.set_level(logging.DEBUG, logger="rdc.external")
    options = PipelineOptions(SOR=(10, 3), pcl_util=pcl_util_build)
    run_lidar_registration(step_context("lidar_registration", options, layout))
    found = np.loadtxt(layout.workspace.matrix_thorough)
    displacement, rotation_deg, scale_error = _errors(found, truth)
    assert displacement < 0.02 and rotation_deg < 0.1 and scale_error < 5e-4
    ran = [r.getMessage() for r in caplog.records if r.getMessage().startswith("running: ")]
    assert [Path(m.split()[1]).name for m in ran] == [CLOUD_SOR, CLOUD_REGISTRATOR]
    # its temporary inputs are gone
    assert not list(layout.workspace.root.glob(".pcl_util_*"))


# ------------------------------------------------------------------------ CreateVisFile


def test_create_vis_file_writes_the_files_rdc_writes(pcl_util_build: Path, tmp_path: Path) -> None:
    lidar, _ = textured_scene(60_000, noise_m=0.01, seed=1)
    lidar = lidar.astype(np.float32)
    normals = estimate_normals(lidar, method="neighbours", k=12)
    write_ply(tmp_path / "lidar.ply", PointCloud(xyz=lidar, normals=normals))
    dense = textured_scene(15_000, noise_m=0.02, seed=2)[0].astype(np.float32)
    rng = np.random.default_rng(0)
    lists = [sorted(rng.choice(40, rng.integers(1, 6), replace=False)) for _ in dense]
    visibility = Visibility.from_lists(lists)
    write_ply(tmp_path / "dense.ply", PointCloud(xyz=dense))
    write_vis(tmp_path / "dense.ply.vis", visibility)
    xyz, vectors = create_vis_file(
        pcl_util_build, tmp_path / "dense.ply", tmp_path / "lidar.ply", tmp_path / "fused.ply", 0.25
    )
    # rdc's own step 9 on the same files
    sub_xyz, sub_normals, _ = voxel_means(lidar, 0.25, normals)
    assert sub_normals is not None
    sub_vis, _ = transfer_visibility(dense.astype(np.float64), visibility, sub_xyz)
    write_oriented_points(tmp_path / "rdc.ply", sub_xyz, sub_normals)
    write_vis(tmp_path / "rdc.ply.vis", sub_vis)
    assert (tmp_path / "fused.ply").read_bytes() == (tmp_path / "rdc.ply").read_bytes()
    assert (tmp_path / "fused.ply.vis").read_bytes() == (tmp_path / "rdc.ply.vis").read_bytes()
    assert len(read_vis(tmp_path / "fused.ply.vis")) == len(xyz) == len(sub_xyz)
    np.testing.assert_allclose(xyz, sub_xyz, atol=1e-5)
    np.testing.assert_array_equal(vectors, sub_normals)


# ------------------------------------------------------------------------ a missing program


def test_a_missing_program_names_itself_and_the_fix(tmp_path: Path) -> None:
    with pytest.raises(RdcError, match=r"--pcl_util: no such folder") as error:
        find_program(tmp_path / "nowhere", CLOUD_SOR)
    assert "install_dependencies.sh" in str(error.value)
    with pytest.raises(RdcError, match=r"pcl_util's CloudSOR is not in the --pcl_util folder"):
        find_program(tmp_path, CLOUD_SOR)
    program = tmp_path / "bin" / CLOUD_SOR
    program.parent.mkdir()
    program.write_text("#!/bin/sh\n")
    with pytest.raises(RdcError, match=r"pcl_util's CloudSOR is not executable"):
        find_program(tmp_path, CLOUD_SOR)
    program.chmod(program.stat().st_mode | stat.S_IXUSR)
    assert find_program(tmp_path, CLOUD_SOR) == program


def _stand_in(folder: Path, *names: str) -> Path:
    """A build folder holding `names` as programs that fail if run."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_text("#!/bin/sh\necho should not run >&2\nexit 9\n")
        (folder / name).chmod(0o755)
    return folder


def test_each_step_stops_on_its_missing_program(tmp_path: Path) -> None:
    from rdc.gt.step import run_occlusion_mesh
    from rdc.lidar.step import run_lidar_preparation

    layout = _scene(tmp_path / "scene", _similarity(1.0, 0.1, (0.1, 0.0, 0.0)))
    (layout.input.lidar).mkdir(parents=True, exist_ok=True)
    empty = _stand_in(tmp_path / "empty")
    only_sor = _stand_in(tmp_path / "only_sor", CLOUD_SOR)

    def context(step: str, build: Path) -> Context:  # type: ignore[type-arg]
        return step_context(step, PipelineOptions(pcl_util=build), layout)

    with pytest.raises(RdcError, match=r"CloudSOR is not in the --pcl_util folder"):
        run_lidar_preparation(context("lidar_preparation", empty))
    with pytest.raises(RdcError, match=r"CloudSOR is not in the --pcl_util folder"):
        run_lidar_registration(context("lidar_registration", empty))
    with pytest.raises(RdcError, match=r"CloudRegistrator is not in the --pcl_util folder"):
        run_lidar_registration(context("lidar_registration", only_sor))
    with pytest.raises(RdcError, match=r"CreateVisFile is not in the --pcl_util folder"):
        run_occlusion_mesh(context("occlusion_mesh", only_sor))
    assert not layout.workspace.matrix_thorough.exists()


def test_a_failing_program_is_an_error_with_its_message(tmp_path: Path) -> None:
    build = _stand_in(tmp_path / "build", CLOUD_SOR)
    cloud = tmp_path / "c.ply"
    write_ply(cloud, PointCloud(np.zeros((4, 3), np.float32)))
    with pytest.raises(RdcError, match=r"CloudSOR failed with exit status 9") as error:
        cloud_sor(build, cloud, tmp_path / "out.ply", 10, 6.0)
    assert "should not run" in str(error.value)
    assert not (tmp_path / "out.ply").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["build", "c.ply"]
