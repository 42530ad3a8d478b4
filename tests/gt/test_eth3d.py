"""Driving ETH3D's dataset-pipeline executables (`--eth3d`, `rdc.gt.eth3d`).

ETH3D's dataset-pipeline is not packaged and cannot be installed here, so the
real programs never run in these tests. They check three things:

- the command lines rdc builds, against those the original's guide documents;
- the errors when `--eth3d` points to a folder without the programs;
- rdc's driving of the programs, end to end through the pipeline hooks (steps
  8, 9 and 10: locate, run, collect the outputs into rdc's layout, mark units
  done, resume), with small STAND-IN executables written by the tests: Python
  scripts that check the arguments they receive and write outputs in the
  formats the real programs write (PCL-style binary PLY, a MeshLab project, one
  gzip of raw float32 per image under `ground_truth_depth/<folder>/`). The
  stand-ins check our side of the interface, not the programs: their outputs
  are placeholders, not ETH3D's results.
"""

from __future__ import annotations

import json
import shlex
import stat
import sys
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.external import ExternalProgramError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.depth_maps import read_depth_map
from rdc.formats.mesh import TriangleMesh, read_mesh, write_mesh
from rdc.formats.meshlab import create_project
from rdc.gt.eth3d import (
    eth3d_normals,
    ground_truth_creator_args,
    normal_estimator_args,
    splat_creator_args,
    write_text_state,
)
from rdc.gt.ground_truth import frame_jobs
from rdc.gt.step import run_ground_truth, run_lidar_registration, run_occlusion_mesh
from rdc.layout import Layout
from rdc.lidar.eth3d import Eth3d, find_program, icp_scan_aligner_args
from rdc.options import NormalsMethod, PipelineOptions, RegistrationMethod
from rdc.pipelines import PIPELINE_STEPS, step_context
from rdc.steps import StepRunner

# --------------------------------------------------------------------------- command lines
# The original's guide (seed/000_dfaefe7d5e8ae706.txt), steps 11, 13 and 15, verbatim.

ORIGINAL_ICP = (
    "ETHD3D/build/ICPScanAligner -i Workspace/aligned.mlp -o Workspace/aligned.mlp "
    "--number_of_scales 5"
)
ORIGINAL_NORMALS = (
    "ETHD3D/build/NormalEstimator -i Workspace/aligned.mlp "
    "-o Workspace/lidar/lidar_with_normals.ply"
)
ORIGINAL_SPLATS = (
    "ETH3D/build/SplatCreator --point_normal_cloud_path Workspace/Lidar/lidar_with_normals.ply "
    "--mesh_path Workspace/Lidar/occlusion_mesh.ply --output_path Workspace/Lidar/splats.ply "
    "--distance_threshold 0.1 --max_splat_size 0.25"
)
ORIGINAL_GROUND_TRUTH = (
    "ETH3D/build/GroundTruthCreator --scan_alignment_path Workspace/aligned.mlp "
    "--image_base_path Raw_output_directory/COLMAP_img_root "
    "--state_path video_workspace/final_model --output_folder_path Raw_output_directory "
    "--occlusion_mesh_path Workspace/Lidar/occlusion_mesh.ply "
    "--occlusion_splats_path Workspace/Lidar/splats.ply --max_occlusion_depth 200 "
    "--write_point_cloud 0 --write_depth_maps 1 --write_occlusion_depth 1 --compress_depth_maps 1"
)


def test_icp_scan_aligner_command_line_is_the_originals() -> None:
    args = icp_scan_aligner_args(
        "ETHD3D/build/ICPScanAligner", "Workspace/aligned.mlp", "Workspace/aligned.mlp"
    )
    assert args == shlex.split(ORIGINAL_ICP)


def test_normal_estimator_command_line_is_the_originals_plus_the_neighbourhood() -> None:
    exe, mlp, out = (
        "ETHD3D/build/NormalEstimator",
        "Workspace/aligned.mlp",
        "Workspace/lidar/lidar_with_normals.ply",
    )
    radius = normal_estimator_args(exe, mlp, out, method=NormalsMethod.RADIUS, radius_m=0.2)
    count = normal_estimator_args(exe, mlp, out, method=NormalsMethod.NEIGHBOURS, neighbours=12)
    assert radius == [*shlex.split(ORIGINAL_NORMALS), "--neighbor_radius", "0.2"]
    assert count == [*shlex.split(ORIGINAL_NORMALS), "--neighbor_count", "12"]


def test_splat_creator_command_line_is_the_originals() -> None:
    args = splat_creator_args(
        "ETH3D/build/SplatCreator",
        "Workspace/Lidar/lidar_with_normals.ply",
        "Workspace/Lidar/occlusion_mesh.ply",
        "Workspace/Lidar/splats.ply",
        0.1,
        2.5 * 0.1,
    )
    assert args == shlex.split(ORIGINAL_SPLATS)


def _ground_truth(splat_radius: float | None, splats: str | None) -> list[str]:
    return ground_truth_creator_args(
        "ETH3D/build/GroundTruthCreator",
        scan_alignment="Workspace/aligned.mlp",
        image_base="Raw_output_directory/COLMAP_img_root",
        state="video_workspace/final_model",
        output_folder="Raw_output_directory",
        occlusion_mesh="Workspace/Lidar/occlusion_mesh.ply",
        occlusion_splats=splats,
        max_occlusion_depth=200.0,
        splat_radius=splat_radius,
    )


def test_ground_truth_creator_command_line_is_the_originals() -> None:
    original = shlex.split(ORIGINAL_GROUND_TRUTH)
    assert _ground_truth(None, "Workspace/Lidar/splats.ply") == original
    # --eth3d_splat_radius goes to ETH3D's --splat_radius, as the original's wrapper passes it
    at = original.index("--max_occlusion_depth") + 2
    expected = [*original[:at], "--splat_radius", "0.01", *original[at:]]
    assert _ground_truth(0.01, "Workspace/Lidar/splats.ply") == expected
    # without splats, no --occlusion_splats_path (the original's wrapper leaves it out too)
    without = _ground_truth(None, None)
    assert "--occlusion_splats_path" not in without
    assert len(without) == len(original) - 2


# --------------------------------------------------------------------------- locating


def _executable(path: Path, text: str = "#!/bin/sh\nexit 0\n") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


def test_programs_are_found_at_the_top_of_the_build_folder_or_in_bin(tmp_path: Path) -> None:
    top = _executable(tmp_path / "build" / "GroundTruthCreator")
    in_bin = _executable(tmp_path / "build" / "bin" / "SplatCreator")
    assert find_program(tmp_path / "build", "GroundTruthCreator") == top
    assert find_program(tmp_path / "build", "SplatCreator") == in_bin


def test_a_missing_build_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RdcError, match="--eth3d: no such folder") as error:
        find_program(tmp_path / "nowhere", "GroundTruthCreator")
    assert "dataset-pipeline/build" in str(error.value)
    assert "leave --eth3d out" in str(error.value)


def test_a_folder_without_the_program_names_it_and_the_fix(tmp_path: Path) -> None:
    _executable(tmp_path / "build" / "SplatCreator")
    with pytest.raises(RdcError, match="GroundTruthCreator is not in the --eth3d folder") as error:
        find_program(tmp_path / "build", "GroundTruthCreator")
    assert "make GroundTruthCreator" in str(error.value)


def test_a_program_that_is_not_executable_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "build" / "NormalEstimator"
    path.parent.mkdir()
    path.write_text("not a program")
    with pytest.raises(RdcError, match="NormalEstimator is not executable") as error:
        find_program(tmp_path / "build", "NormalEstimator")
    assert "chmod +x" in str(error.value)


def test_a_failing_program_reports_its_stderr(tmp_path: Path) -> None:
    exe = _executable(
        tmp_path / "build" / "SplatCreator", "#!/bin/sh\necho 'Cannot load mesh' >&2\nexit 1\n"
    )
    with pytest.raises(ExternalProgramError, match="Cannot load mesh"):
        Eth3d(tmp_path / "build").run([exe])


def test_step_10_with_an_empty_eth3d_folder_fails_before_any_work(tmp_path: Path) -> None:
    layout, options = _layout_and_options(tmp_path, eth3d=tmp_path / "empty")
    (tmp_path / "empty").mkdir()
    _ground_truth_workspace(layout, scale=1.0)
    with pytest.raises(RdcError, match="GroundTruthCreator is not in the --eth3d folder"):
        run_ground_truth(step_context("ground_truth", options, layout))
    assert not layout.raw.ground_truth_depth.exists()


# --------------------------------------------------------------------------- the TEXT model


def _reconstruction(
    names: list[str], width: int = 320, height: int = 240
) -> pycolmap.Reconstruction:
    reconstruction = pycolmap.Reconstruction()
    camera = pycolmap.Camera(
        model="PINHOLE",
        width=width,
        height=height,
        params=np.array([300.0, 310.0, width / 2, height / 2]),
        camera_id=1,
    )
    reconstruction.add_camera_with_trivial_rig(camera)
    for i, name in enumerate(names, start=1):
        angle = 0.3 * i
        rotation = np.array(
            [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
        ) @ np.diag([1.0, -1.0, -1.0])  # looking down
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), np.array([0.5 * i, -1.0, 20.0 + i]))
        image = pycolmap.Image(name=name, camera_id=1, image_id=i)
        reconstruction.add_image_with_trivial_frame(image, pose)
    return reconstruction


def test_the_text_model_reads_back_with_colmap(tmp_path: Path) -> None:
    names = [f"Videos/320x240/demo/demo_{i:05d}.jpg" for i in (1, 2, 3)]
    jobs = frame_jobs(_reconstruction(names), width=160)
    folder = write_text_state(tmp_path / "state", jobs)
    back = pycolmap.Reconstruction(folder)
    assert sorted(image.name for image in back.images.values()) == names
    for job in jobs:
        image = next(i for i in back.images.values() if i.name == job.name)
        matrix = np.asarray(image.cam_from_world().matrix())
        np.testing.assert_allclose(matrix[:, :3], job.rotation, atol=1e-12)
        np.testing.assert_allclose(matrix[:, 3], job.translation, atol=1e-12)
        camera = back.cameras[image.camera_id]
        assert (camera.width, camera.height) == (160, 120)
        np.testing.assert_allclose(camera.params, job.camera.params)
    # ETH3D reads a camera's parameters up to the end of the line: no trailing space
    for line in (folder / "cameras.txt").read_text().splitlines():
        assert line == line.rstrip()


# --------------------------------------------------------------------------- stand-ins

PRELUDE = '''#!{python}
"""STAND-IN for ETH3D's {name}, written by rdc's tests: it checks the arguments it
gets and writes outputs in the real program's formats. It is not ETH3D."""
import gzip, json, sys
from pathlib import Path, PurePosixPath
import numpy as np

ARGV = sys.argv[1:]
with open({log!r}, "a") as log:
    log.write(json.dumps({{"program": {name!r}, "argv": ARGV}}) + "\\n")


def fail(message):
    print(message, file=sys.stderr)
    sys.exit(2)


def options(required, allowed=()):
    if len(ARGV) % 2:
        fail("arguments do not come in pairs: %r" % ARGV)
    given = dict(zip(ARGV[0::2], ARGV[1::2]))
    for key in given:
        if key not in required and key not in allowed:
            fail("unknown argument " + key)
    for key in required:
        if key not in given:
            fail("missing argument " + key)
    return given


def need(path):
    if not Path(path).exists():
        fail("no such file: " + str(path))
    return Path(path)


def read_mlp(path):
    import xml.etree.ElementTree as ET
    meshes = []
    for mesh in ET.parse(path).getroot().iter("MLMesh"):
        matrix = np.array(mesh.find("MLMatrix44").text.split(), dtype=float).reshape(4, 4)
        meshes.append((mesh.get("label"), mesh.get("filename"), matrix))
    return meshes


def write_mlp(path, meshes):
    # as ETH3D's WriteMeshLabProject: rotation and translation, trailing spaces
    text = "<MeshLabProject>\\n <MeshGroup>\\n"
    for label, filename, m in meshes:
        rows = "".join(" ".join("%.9g" % v for v in row) + " \\n" for row in m[:3])
        text += '  <MLMesh label="%s" filename="%s">\\n   <MLMatrix44>\\n%s0 0 0 1 \\n' % (
            label, filename, rows)
        text += "</MLMatrix44>\\n  </MLMesh>\\n"
    Path(path).write_text(text + " </MeshGroup>\\n</MeshLabProject>\\n")


def ply_header(path):
    lines = []
    with open(path, "rb") as stream:
        for raw in stream:
            line = raw.decode("ascii").strip()
            lines.append(line)
            if line == "end_header":
                return lines
    fail("not a PLY file: " + str(path))
'''

NORMAL_ESTIMATOR = """
given = options(["-i", "-o"], ["--neighbor_radius", "--neighbor_count"])
from plyfile import PlyData
mlp = need(given["-i"])
points = []
for label, filename, matrix in read_mlp(mlp):
    vertex = PlyData.read(str(mlp.parent / filename))["vertex"]
    xyz = np.column_stack([vertex[a] for a in "xyz"]).astype(np.float64)
    points.append(xyz @ matrix[:3, :3].T + matrix[:3, 3])
xyz = np.concatenate(points).astype("<f4")
normals = np.tile(np.array([0, 0, -1], "<f4"), (len(xyz), 1))  # towards the scan origin
normals[0] = np.nan  # PCL leaves a point without enough neighbours NaN
record = np.zeros(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"),
                                   ("ny", "<f4"), ("nz", "<f4"), ("red", "u1"),
                                   ("green", "u1"), ("blue", "u1")])
for i, a in enumerate("xyz"):
    record[a] = xyz[:, i]
    record["n" + a] = normals[:, i]
camera = ["view_px", "view_py", "view_pz", "x_axisx", "x_axisy", "x_axisz", "y_axisx",
          "y_axisy", "y_axisz", "z_axisx", "z_axisy", "z_axisz", "focal", "scalex", "scaley",
          "centerx", "centery"]
header = ["ply", "format binary_little_endian 1.0", "comment PCL generated",
          "element vertex %d" % len(xyz)]
header += ["property float " + n for n in ("x", "y", "z", "nx", "ny", "nz")]
header += ["property uchar red", "property uchar green", "property uchar blue", "element camera 1"]
header += ["property float " + n for n in camera]
header += ["property int viewportx", "property int viewporty", "property float k1",
           "property float k2", "end_header"]
values = np.zeros(len(camera), "<f4")
values[[3, 7, 11, 13, 14]] = 1
with open(given["-o"], "wb") as out:
    out.write(("\\n".join(header) + "\\n").encode("ascii"))
    out.write(record.tobytes())
    out.write(values.tobytes() + np.array([1, 1], "<i4").tobytes() + np.zeros(2, "<f4").tobytes())
"""

ICP_SCAN_ALIGNER = """
given = options(["-i", "-o", "--number_of_scales"])
if given["--number_of_scales"] != "5":
    fail("expected --number_of_scales 5")
meshes = read_mlp(need(given["-i"]))
A = np.array({moved_first})
B = np.array({moved_others})
meshes = [(l, f, (A if i == 0 else B) @ m) for i, (l, f, m) in enumerate(meshes)]
write_mlp(given["-o"], meshes)
"""

SPLAT_CREATOR = """
given = options(["--point_normal_cloud_path", "--mesh_path", "--output_path",
                 "--distance_threshold", "--max_splat_size"])
cloud = ply_header(need(given["--point_normal_cloud_path"]))
if "property float nx" not in cloud:
    fail("the point cloud has no normals")
need(given["--mesh_path"])
from plyfile import PlyData
vertex = PlyData.read(given["--point_normal_cloud_path"])["vertex"]
centre = np.array([vertex[a][1] for a in "xyz"], dtype="<f4")
size = float(given["--max_splat_size"])
corners = centre + size * np.array([[1, 1, 0], [1, -1, 0], [-1, -1, 0], [-1, 1, 0]], "<f4")
faces = np.zeros(2, dtype=[("n", "u1"), ("v", "<i4", (3,))])
faces["n"] = 3
faces["v"] = [[2, 1, 0], [0, 3, 2]]
header = ["ply", "format binary_little_endian 1.0", "comment PCL generated", "element vertex 4",
          "property float x", "property float y", "property float z", "element face 2",
          "property list uchar int vertex_indices", "end_header"]
with open(given["--output_path"], "wb") as out:
    out.write(("\\n".join(header) + "\\n").encode("ascii"))
    out.write(corners.astype("<f4").tobytes() + faces.tobytes())
"""

GROUND_TRUTH_CREATOR = """
given = options(
    ["--scan_alignment_path", "--image_base_path", "--state_path", "--output_folder_path",
     "--occlusion_mesh_path", "--max_occlusion_depth", "--write_point_cloud",
     "--write_depth_maps", "--write_occlusion_depth", "--compress_depth_maps"],
    ["--occlusion_splats_path", "--splat_radius"])
for key, value in (("--write_point_cloud", "0"), ("--write_depth_maps", "1"),
                   ("--write_occlusion_depth", "1"), ("--compress_depth_maps", "1")):
    if given[key] != value:
        fail("expected %s %s" % (key, value))
read_mlp(need(given["--scan_alignment_path"]))
need(given["--occlusion_mesh_path"])
extra = {{}}
if "--occlusion_splats_path" in given:
    header = ply_header(need(given["--occlusion_splats_path"]))
    extra["splat_faces"] = next(int(l.split()[2]) for l in header if l.startswith("element face"))
state = need(given["--state_path"])
counts = {{"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8}}
cameras = {{}}
for line in (state / "cameras.txt").read_text().split("\\n"):
    if not line or line[0] == "#":
        continue
    if line != line.rstrip():
        fail("a trailing space would add a camera parameter")
    fields = line.split()
    if len(fields) - 4 != counts[fields[1]]:
        fail("wrong parameter count for " + fields[1])
    cameras[int(fields[0])] = (int(fields[2]), int(fields[3]))
lines = iter((state / "images.txt").read_text().split("\\n"))
images = []
for line in lines:  # as ETH3D's ReadColmapImages: an image line, then its points line
    if not line or line[0] == "#":
        continue
    fields = line.split()
    images.append((float(fields[7]), int(fields[8]), fields[9]))
    next(lines, None)
if len(images) < 2:
    fail("Less than 2 images defined.")
out = Path(given["--output_folder_path"])
(out / "calibration").mkdir(parents=True, exist_ok=True)
(out / "calibration" / "cameras.txt").write_text((state / "cameras.txt").read_text())
for tz, camera_id, name in images:
    width, height = cameras[camera_id]
    folder, file_name = PurePosixPath(name).parent.name, PurePosixPath(name).name
    for kind, value in (("ground_truth_depth", abs(tz)), ("occlusion_depth", abs(tz) + 1)):
        depth = np.full((height, width), value, "<f4")
        depth[0] = np.inf
        (out / kind / folder).mkdir(parents=True, exist_ok=True)
        with gzip.open(out / kind / folder / (file_name + ".gz"), "wb") as stream:
            stream.write(depth.tobytes())
with open({log!r}, "a") as log:
    log.write(json.dumps(dict(program="GroundTruthCreator-result", **extra)) + "\\n")
"""

# ICPScanAligner stand-in: moves the reconstruction (mesh 0) by A and the lidar by B
MOVED_FIRST = np.array(
    [
        [np.cos(0.05), -np.sin(0.05), 0, 0.3],
        [np.sin(0.05), np.cos(0.05), 0, 0],
        [0, 0, 1, 0],
        [0, 0, 0, 1],
    ]
)
MOVED_OTHERS = np.array([[1, 0, 0, 1.0], [0, 1, 0, 2.0], [0, 0, 1, 3.0], [0, 0, 0, 1]])


def write_standins(build: Path, log: Path) -> None:
    """The four stand-in programs in `build` (GroundTruthCreator in `bin/`, as some builds)."""
    bodies = {
        "NormalEstimator": NORMAL_ESTIMATOR,
        "ICPScanAligner": ICP_SCAN_ALIGNER.format(
            moved_first=MOVED_FIRST.tolist(), moved_others=MOVED_OTHERS.tolist()
        ),
        "SplatCreator": SPLAT_CREATOR,
        "bin/GroundTruthCreator": GROUND_TRUTH_CREATOR.format(log=str(log)),
    }
    for name, body in bodies.items():
        prelude = PRELUDE.format(python=sys.executable, name=Path(name).name, log=str(log))
        _executable(build / name, prelude + body)


def calls(log: Path, program: str) -> list[dict[str, object]]:
    if not log.exists():
        return []
    entries = [json.loads(line) for line in log.read_text().splitlines()]
    return [entry for entry in entries if entry["program"] == program]


def argv_of(entry: dict[str, object]) -> dict[str, str]:
    argv = entry["argv"]
    assert isinstance(argv, list)
    return dict(zip(argv[0::2], argv[1::2], strict=True))


def _layout_and_options(tmp_path: Path, **overrides: object) -> tuple[Layout, PipelineOptions]:
    layout = Layout.from_folders(
        tmp_path / "Input", tmp_path / "Workspace", tmp_path / "Raw", tmp_path / "Converted"
    )
    options = PipelineOptions(
        input_folder=layout.input.root,
        workspace=layout.workspace.root,
        raw_output_folder=layout.raw.root,
        converted_output_folder=layout.converted.root,
        **overrides,  # type: ignore[arg-type]
    )
    return layout, options


def _plane(spacing: float = 0.25, size: float = 12.0) -> np.ndarray:
    grid = np.arange(-size / 2, size / 2, spacing)
    x, y = np.meshgrid(grid, grid)
    z = 0.3 * np.sin(x / 3) * np.cos(y / 4)
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.float32)


# --------------------------------------------------------------------------- hooks


def test_step_8_runs_icp_scan_aligner_and_keeps_its_result(tmp_path: Path) -> None:
    """ICPScanAligner may move every scan: the matrix is taken relative to the reconstruction."""
    build, log = tmp_path / "eth3d", tmp_path / "calls.jsonl"
    write_standins(build, log)
    layout, options = _layout_and_options(
        tmp_path, eth3d=build, registration_method=RegistrationMethod.ETH3D
    )
    workspace = layout.workspace
    scan = workspace.lidar / "scan.ply"
    write_ply(scan, PointCloud(xyz=_plane()))
    create_project(workspace.lidar_mlp, [scan])
    write_ply(workspace.georef_dense_ply, PointCloud(xyz=_plane()[::7]))

    run_lidar_registration(step_context("lidar_registration", options, layout))

    (entry,) = calls(log, "ICPScanAligner")
    args = argv_of(entry)
    assert args["-i"] == str(workspace.root / "lidar_and_reconstruction.mlp")
    assert Path(args["-o"]).parent == workspace.root  # a temporary, renamed into place
    assert args["--number_of_scales"] == "5"
    # reconstruction placed by A, lidar by B: lidar_from_reconstruction = B^-1 A
    matrix = np.loadtxt(workspace.matrix_thorough)
    np.testing.assert_allclose(matrix, np.linalg.inv(MOVED_OTHERS) @ MOVED_FIRST, atol=1e-6)
    assert workspace.aligned_mlp.is_file()


def test_step_9_runs_normal_estimator_and_splat_creator(tmp_path: Path) -> None:
    build, log = tmp_path / "eth3d", tmp_path / "calls.jsonl"
    write_standins(build, log)
    layout, options = _layout_and_options(
        tmp_path, eth3d=build, splats=True, mesh_resolution=1.0, splat_threshold=0.1
    )
    workspace = layout.workspace
    scan = workspace.lidar / "scan.ply"
    xyz = _plane()
    write_ply(scan, PointCloud(xyz=xyz))
    create_project(workspace.aligned_mlp, [scan])
    outputs = run_occlusion_mesh(step_context("occlusion_mesh", options, layout))

    (normals_call,) = calls(log, "NormalEstimator")
    args = argv_of(normals_call)
    assert args["-i"] == str(workspace.aligned_mlp)
    assert Path(args["-o"]).parent == workspace.lidar_with_normals.parent
    assert args["--neighbor_radius"] == "0.2"
    # ETH3D's file is kept as it wrote it (SplatCreator reads it)
    written = read_ply(workspace.lidar_with_normals)
    assert written.normals is not None
    assert (written.normals[1:, 2] == -1).all()
    (splats_call,) = calls(log, "SplatCreator")
    assert argv_of(splats_call) == {
        "--point_normal_cloud_path": str(workspace.lidar_with_normals),
        "--mesh_path": str(workspace.occlusion_mesh),
        "--output_path": argv_of(splats_call)["--output_path"],
        "--distance_threshold": "0.1",
        "--max_splat_size": "0.25",
    }
    splats = read_mesh(workspace.splats)
    assert (len(splats.vertices), len(splats)) == (4, 2)
    assert workspace.splats in outputs and workspace.lidar_with_normals in outputs
    assert len(read_mesh(workspace.occlusion_mesh)) > 0
    # for rdc's own uses, NormalEstimator's normals are oriented (here upwards), NaN filled
    normals = eth3d_normals(
        Eth3d(build),
        workspace,
        xyz.astype(np.float64),
        method=options.normals_method,
        radius_m=options.normals_radius,
        neighbours=options.normals_neighbours,
    )
    assert (normals[:, 2] == 1).all()


def _ground_truth_workspace(layout: Layout, scale: float) -> list[str]:
    workspace, raw = layout.workspace, layout.raw
    scan = workspace.lidar / "scan.ply"
    write_ply(scan, PointCloud(xyz=_plane()))
    create_project(workspace.aligned_mlp, [scan])
    vertices = np.array([[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]], np.float32)
    square = TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]))
    write_mesh(workspace.occlusion_mesh, square)
    write_mesh(workspace.splats, square)
    write_mesh(workspace.reconstruction_splats, square)
    np.savetxt(workspace.matrix_thorough, np.diag([scale, scale, scale, 1.0]))
    names = [f"Videos/320x240/demo/demo_{i:05d}.jpg" for i in (1, 2, 3)]
    for stem, model_names in (("demo", names), ("solo", ["Videos/320x240/solo/solo_00001.jpg"])):
        final = raw.video_models("320x240", stem).final_model
        final.mkdir(parents=True)
        _reconstruction(model_names).write(final)
    return names


def test_step_10_runs_ground_truth_creator_per_video_and_resumes(tmp_path: Path) -> None:
    build, log = tmp_path / "eth3d", tmp_path / "calls.jsonl"
    write_standins(build, log)
    layout, options = _layout_and_options(
        tmp_path, eth3d=build, splats=True, output_width=160, resume_work=True
    )
    raw, workspace = layout.raw, layout.workspace
    names = _ground_truth_workspace(layout, scale=2.0)
    ctx = step_context("ground_truth", options, layout, StepRunner(PIPELINE_STEPS, workspace.state))

    run_ground_truth(ctx)

    (entry,) = calls(log, "GroundTruthCreator")  # "solo" has 1 image: ETH3D cannot, skipped
    args = argv_of(entry)
    assert args["--scan_alignment_path"] == str(workspace.aligned_mlp)
    assert args["--image_base_path"] == str(raw.colmap_img_root)
    assert Path(args["--state_path"]).is_relative_to(workspace.eth3d_scratch)
    assert args["--occlusion_mesh_path"] == str(workspace.occlusion_mesh)
    # metres -> the model's units: divided by the registration's scale (2)
    assert args["--max_occlusion_depth"] == "125"
    assert args["--splat_radius"] == "0.005"
    # the splats and the reconstruction splats, merged into one file
    (result,) = calls(log, "GroundTruthCreator-result")
    assert result["splat_faces"] == 4
    reconstruction = _reconstruction(names)
    for name in names:
        image = next(i for i in reconstruction.images.values() if i.name == name)
        tz = abs(float(np.asarray(image.cam_from_world().matrix())[2, 3]))
        file_name = Path(name).name + ".gz"
        depth = read_depth_map(raw.video_depth("demo") / file_name, 160, 120)
        occlusion = read_depth_map(raw.video_occlusion_depth("demo") / file_name, 160, 120)
        assert np.isinf(depth[0]).all() and np.isinf(occlusion[0]).all()
        # the model's units -> metres: ETH3D's maps multiplied by the scale
        np.testing.assert_allclose(depth[1:], 2.0 * tz, rtol=1e-6)
        np.testing.assert_allclose(occlusion[1:], 2.0 * (tz + 1), rtol=1e-6)
    assert (raw.calibration / "cameras.txt").is_file()
    assert not (raw.video_depth("solo")).exists()
    assert not (workspace.eth3d_scratch / "unit").exists()

    run_ground_truth(ctx)  # resumed: both units are done
    assert len(calls(log, "GroundTruthCreator")) == 1

    for path in raw.video_occlusion_depth("demo").iterdir():
        path.unlink()
    raw.video_occlusion_depth("demo").rmdir()
    run_ground_truth(ctx)  # an output is missing: that unit again
    assert len(calls(log, "GroundTruthCreator")) == 2
    assert len(list(raw.video_occlusion_depth("demo").iterdir())) == 3


def test_step_10_reports_a_map_the_program_did_not_write(tmp_path: Path) -> None:
    build = tmp_path / "eth3d"
    _executable(build / "GroundTruthCreator")  # succeeds, writes nothing
    layout, options = _layout_and_options(tmp_path, eth3d=build)
    _ground_truth_workspace(layout, scale=1.0)
    with pytest.raises(RdcError, match="GroundTruthCreator wrote no ground_truth_depth map"):
        run_ground_truth(step_context("ground_truth", options, layout))
