"""Bad input of every kind, as a new user gives it, to the real scripts (subprocesses).

Each case builds a small good input (a real LAS, JPEGs with EXIF GPS, an H.264 video with
its metadata CSV), spoils one thing, runs a script and checks that it answers with exit
status 2, a message naming the file or the option to fix, no traceback, and the input
folder exactly as it was (every entry's size and modification time). Most cases stop
before any heavy work: when the command line is parsed, or when the run's folders and
videos are checked. A truncated picture is not an error: the run goes on without it.

Telemetry: rdc reads a video's `<stem>_metadata.csv` and, with `--nw`, Parrot Anafi
metadata through PDrAW's `vmeta-extract` (a stand-in here); it does not read DJI `.SRT`
sidecars, so none is tested.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
import pandas as pd
import pyproj
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.media.telemetry.pdraw import VMETA_COLUMNS
from tests.media.helpers import metadata_frame, write_jpeg, write_video

PROJECT_ROOT = Path(__file__).resolve().parents[1]
CENTROID = np.array([651_000.0, 6_862_000.0, 30.0])
GPS = (48.8566, 2.3522, 60.0)  # in EPSG:2154's area, near CENTROID
VIDEO_FRAMES = 12

Snapshot = dict[str, tuple[int, int]]


def snapshot(folder: Path) -> Snapshot:
    """Relative path -> (size, modification time in ns) of everything under `folder`."""
    return {
        p.relative_to(folder).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in [folder, *folder.rglob("*")]
    }


def write_las(path: Path, n: int = 300, crs: str | None = "EPSG:2154") -> Path:
    """A small LAS/LAZ (by its suffix) cloud near `CENTROID`, in `crs` when given."""
    rng = np.random.default_rng(0)
    xyz = CENTROID + rng.uniform([-20, -20, -2], [20, 20, 8], (n, 3))
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = xyz.min(axis=0)
    header.scales = np.array([0.001, 0.001, 0.001])
    if crs is not None:
        header.add_crs(pyproj.CRS(crs))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    path.parent.mkdir(parents=True, exist_ok=True)
    las.write(str(path))
    return path


def truncate(path: Path, keep: float = 0.6) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def write_metadata(video: Path, n: int = VIDEO_FRAMES) -> Path:
    table, _, _ = metadata_frame(n, CENTROID)
    csv = video.with_name(f"{video.stem}_metadata.csv")
    table.to_csv(csv, index=False)
    return csv


def good_input(root: Path, *, lidar: bool = True, video: bool = True) -> Path:
    """`root/in`: a lidar scan, 3 GPS-tagged pictures and (with `video`) a video with its
    metadata CSV."""
    folder = root / "in"
    if lidar:
        write_las(folder / "Lidar" / "scan.las")
    for i in range(3):
        gps = (GPS[0] + 1e-4 * i, GPS[1], GPS[2])
        write_jpeg(folder / "Pictures" / "drone" / "grid" / f"{i:02d}.jpg", gps=gps, seed=i)
    if video:
        write_metadata(write_video(folder / "Videos" / "flight.mp4", VIDEO_FRAMES))
    return folder


def options(**values: object) -> list[str]:
    """`--name value` for each of `values`, in order."""
    return [word for name, value in values.items() for word in (f"--{name}", str(value))]


def folders(root: Path) -> list[str]:
    """The folder options of the pipeline scripts, the input `root/in`."""
    return options(
        input_folder=root / "in",
        workspace=root / "ws",
        raw_output_folder=root / "raw",
        converted_output_folder=root / "conv",
    )


def stand_in(path: Path, body: str) -> Path:
    """An executable shell script (a stand-in for an external program)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


# --- the cases: each builds its input under `root` and returns the command and the message


@dataclass(frozen=True)
class Run:
    """A script's command line and what its stderr must say."""

    script: str
    args: list[str]
    says: list[str]
    status: int = EXIT_USER_ERROR
    prints: tuple[str, ...] = ()
    """What its stdout must say."""
    never: tuple[str, ...] = ()
    """What its stderr must not say (e.g. the name of a temporary copy)."""


Case = Callable[[Path], Run]
CASES: dict[str, Case] = {}


def case(function: Case) -> Case:
    CASES[function.__name__] = function
    return function


# Options out of their range, refused when parsed


@case
def negative_sor_neighbours(root: Path) -> Run:
    good_input(root)
    return Run(
        "main_pipeline",
        [*folders(root), "--SOR", "-3", "-1"],
        ["option --SOR: K must be >= 1, got -3"],
    )


@case
def zero_total_frames(root: Path) -> Run:
    good_input(root)
    return Run(
        "main_pipeline",
        [*folders(root), "--total_frames", "0"],
        ["option --total_frames: must be >= 1, got 0"],
    )


@case
def negative_size(root: Path) -> Run:
    good_input(root)
    return Run(
        "main_pipeline",
        [*folders(root), "--mesh_resolution", "-0.1"],
        ["option --mesh_resolution: must be > 0, got -0.1"],
    )


@case
def zero_threads(root: Path) -> Run:
    good_input(root)
    model = root / "in" / "model"
    model.mkdir()
    return Run(
        "convert_dataset",
        options(
            depth_dir=model,
            images_root_folder=model,
            final_model=model,
            dataset_output_dir=root / "out",
            threads=0,
        ),
        ["option --threads: must be >= 1, got 0"],
    )


@case
def share_above_one(root: Path) -> Run:
    good_input(root)
    return Run(
        "split_dataset",
        options(dataset_dir=root / "in", output_dir=root / "out", train_split=1.5),
        ["option --train_split: must be >= 0 and <= 1, got 1.5"],
    )


@case
def depth_range_upside_down(root: Path) -> Run:
    good_input(root)
    return Run(
        "main_pipeline",
        [*folders(root), "--stereo_min_depth", "50", "--stereo_max_depth", "10"],
        ["option --stereo_min_depth: must be < --stereo_max_depth (10), got 50"],
    )


@case
def zero_video_fps(root: Path) -> Run:
    good_input(root)
    return Run(
        "videos_to_colmap",
        options(
            video_folder=root / "in" / "Videos",
            colmap_img_root=root / "ws",
            thorough_db=root / "ws.db",
            fps=0,
        ),
        ["option --fps: must be >= 1, got 0"],
    )


@case
def missing_vocab_tree(root: Path) -> Run:
    good_input(root)
    tree = root / "trees" / "vocab_tree.bin"
    return Run(
        "main_pipeline",
        [*folders(root), "--vocab_tree", str(tree)],
        [f"option --vocab_tree: no such file: {tree}"],
    )


@case
def colmap_pointing_to_nothing(root: Path) -> Run:
    good_input(root)
    colmap = root / "bin" / "colmap"
    return Run(
        "main_pipeline",
        [*folders(root), "--colmap", str(colmap)],
        [f"option --colmap: no such program: {colmap}"],
    )


@case
def workspace_inside_the_input(root: Path) -> Run:
    good_input(root)
    args = [*folders(root), "--workspace", str(root / "in" / "ws")]
    return Run("main_pipeline", args, ["option --workspace:", "is inside the input folder"])


@case
def missing_input_folder(root: Path) -> Run:
    (root / "in").mkdir()  # an empty input folder: the one that is named does not exist
    args = [*folders(root), "--input_folder", str(root / "in" / "Input")]
    return Run("main_pipeline", args, [f"option --input_folder: no such folder: {root}/in/Input"])


@case
def input_without_pictures_or_videos(root: Path) -> Run:
    good_input(root, video=False)
    for picture in (root / "in" / "Pictures").rglob("*.jpg"):
        picture.rename(picture.with_suffix(".jpeg"))  # not a --pic_ext
    return Run("main_pipeline", folders(root), [f"{root}/in: no pictures", "--pic_ext"])


# Lidar scans


@case
def garbage_las(root: Path) -> Run:
    good_input(root)
    (root / "in" / "Lidar" / "scan.las").write_bytes(b"LASF" + bytes(range(256)) * 4)
    return Run("main_pipeline", folders(root), [f"{root}/in/Lidar/scan.las: not a valid LAS"])


@case
def truncated_laz(root: Path) -> Run:
    good_input(root)
    scan = root / "in" / "Lidar" / "scan.las"
    scan.unlink()
    truncate(write_las(scan.with_suffix(".laz"), n=3000), 0.7)
    return Run("main_pipeline", folders(root), [f"{root}/in/Lidar/scan.laz:"])


@case
def truncated_ply(root: Path) -> Run:
    good_input(root)
    header = "ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
    header += "property float x\nproperty float y\nproperty float z\nend_header\n"
    (root / "in" / "Lidar" / "scan.las").unlink()
    (root / "in" / "Lidar" / "scan.ply").write_bytes(header.encode() + bytes(40))
    return Run("main_pipeline", folders(root), [f"{root}/in/Lidar/scan.ply:"])


@case
def las_in_another_crs_than_system(root: Path) -> Run:
    good_input(root)
    write_las(root / "in" / "Lidar" / "scan.las", crs="EPSG:32631")
    return Run(
        "main_pipeline", folders(root), [f"{root}/in/Lidar/scan.las:", "EPSG:32631", "--system"]
    )


@case
def las_in_a_geographic_crs(root: Path) -> Run:
    good_input(root)
    scan = write_las(root / "in" / "Lidar" / "scan.las", crs="EPSG:4326")
    return Run(
        "las2ply", [str(scan), "--output_folder", str(root / "out")], [f"{scan}:", "EPSG:4326"]
    )


@case
def empty_las_to_las2ply(root: Path) -> Run:
    good_input(root)
    empty = root / "in" / "Lidar" / "empty.las"
    empty.write_bytes(b"")
    return Run(
        "las2ply",
        [str(empty), "--output_folder", str(root / "out")],
        [f"{empty}: the file is empty"],
    )


# Videos and their telemetry


@case
def garbage_video(root: Path) -> Run:
    good_input(root)
    (root / "in" / "Videos" / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(500))
    return Run("main_pipeline", folders(root), [f"{root}/in/Videos/broken.mp4: cannot read"])


@case
def truncated_video(root: Path) -> Run:
    good_input(root)
    truncate(root / "in" / "Videos" / "flight.mp4", 0.5)  # its index (at the end) is gone
    return Run("main_pipeline", folders(root), [f"{root}/in/Videos/flight.mp4: cannot read"])


@case
def truncated_video_with_its_index(root: Path) -> Run:
    good_input(root)
    video = write_video(root / "in" / "Videos" / "flight.mp4", VIDEO_FRAMES, faststart=True)
    truncate(video, 0.6)  # the index (at the start) lists frames that are not there
    return Run(
        "main_pipeline",
        folders(root),
        [f"{video}: the video is truncated", f"its index lists {VIDEO_FRAMES} frames"],
    )


@case
def metadata_missing_a_column(root: Path) -> Run:
    good_input(root)
    csv = root / "in" / "Videos" / "flight_metadata.csv"
    pd.read_csv(csv).drop(columns=["camera_model"]).to_csv(csv, index=False)
    return Run("main_pipeline", folders(root), [f"{csv}: missing column 'camera_model'"])


@case
def metadata_missing_rows(root: Path) -> Run:
    good_input(root)
    csv = root / "in" / "Videos" / "flight_metadata.csv"
    csv.write_text("".join(csv.read_text().splitlines(keepends=True)[:-3]))
    return Run("main_pipeline", folders(root), [f"{csv}: {VIDEO_FRAMES - 3} rows but the video"])


@case
def metadata_with_words_for_numbers(root: Path) -> Run:
    good_input(root)
    csv = root / "in" / "Videos" / "flight_metadata.csv"
    table = pd.read_csv(csv).astype({"x": object})
    table.loc[3, "x"] = "north"
    table.to_csv(csv, index=False)
    return Run("main_pipeline", folders(root), [f"{csv}:", "'x'", "line 5", "north"])


@case
def metadata_empty(root: Path) -> Run:
    good_input(root)
    csv = root / "in" / "Videos" / "flight_metadata.csv"
    csv.write_text("")
    return Run("main_pipeline", folders(root), [f"{csv}: not a readable CSV file"])


def _anafi_run(root: Path, vmeta_extract: str) -> Run:
    """videos_to_colmap.py with `--nw`, a stand-in of PDrAW's native-wrapper.sh running
    `vmeta-extract VIDEO --csv OUT` as `vmeta_extract` (a shell script) does. A video whose
    metadata cannot be read is a generic video: a warning names it, the run goes on."""
    good_input(root)
    video = root / "in" / "Videos" / "flight.mp4"
    video.with_name("flight_metadata.csv").unlink()
    nw = stand_in(root / "pdraw" / "native-wrapper.sh", vmeta_extract)
    args = options(
        video_folder=video.parent, colmap_img_root=root / "ws", thorough_db=root / "ws.db", nw=nw
    )
    return Run(
        "videos_to_colmap",
        [*args, "--save_space"],
        [f"{video}: no Anafi metadata", "treated as a generic video"],
        status=0,
        never=("rdc_vmeta_",),
    )


@case
def anafi_metadata_garbage(root: Path) -> Run:
    return _anafi_run(root, 'printf "\\"\\0\\1 garbage\\n" > "$4"\n')


@case
def anafi_metadata_with_words_for_numbers(root: Path) -> Run:
    columns = " ".join(VMETA_COLUMNS)
    row = " ".join(["north"] * len(VMETA_COLUMNS))
    rows = "\\n".join([row] * (VIDEO_FRAMES + 1))
    return _anafi_run(root, f'printf "{columns}\\n{rows}\\n" > "$4"\n')


@case
def anafi_metadata_not_an_anafi(root: Path) -> Run:
    return _anafi_run(root, 'printf "time speed\\n1 2\\n" > "$4"\n')


@case
def anafi_metadata_extractor_fails(root: Path) -> Run:
    run = _anafi_run(root, "echo 'no metadata track' >&2\nexit 1\n")
    return Run(run.script, run.args, [*run.says, "native-wrapper.sh failed"], status=0)


# Pictures


@case
def truncated_picture(root: Path) -> Run:
    good_input(root)
    picture = truncate(root / "in" / "Pictures" / "drone" / "grid" / "01.jpg")
    steps = ["--begin_step", "2", "--skip_step", *map(str, range(3, 12))]
    return Run(
        "main_pipeline",
        [*folders(root), *steps],
        [f"{picture}: cannot decode it", "1 of 3 pictures cannot be read"],
        status=0,
        prints=("step  2 Pictures preparation: done", "pictures skipped, unreadable: 1"),
    )


@case
def every_picture_unreadable(root: Path) -> Run:
    good_input(root, video=False)
    for picture in (root / "in" / "Pictures").rglob("*.jpg"):
        truncate(picture, 0.3)
    return Run(
        "main_pipeline",
        [*folders(root), "--begin_step", "2"],
        [
            "3 of 3 pictures cannot be read",
            "at least 2 images",
            f"{root}/in/Pictures/drone/grid/00.jpg: cannot decode it",
        ],
    )


# Models, projects, databases, workspaces


def _broken_model(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "cameras.txt").write_text("1 PINHOLE 64 48 50 50 32\n")  # a parameter short
    (folder / "images.txt").write_text("1 1 0 0 0 0 0 0 1 flight_0001.jpg\n\n")
    (folder / "points3D.txt").write_text("")
    return folder


@case
def broken_model_to_filter(root: Path) -> Run:
    good_input(root)
    model = _broken_model(root / "in" / "model")
    csv = root / "in" / "Videos" / "flight_metadata.csv"
    return Run(
        "filter_colmap_model",
        options(
            input_images_colmap=model / "images.txt",
            output_images_colmap=root / "out" / "images.txt",
            metadata=csv,
            interpolated_frames_list=root / "out" / "i.txt",
        ),
        [f"{model}: cannot read this COLMAP model"],
    )


@case
def broken_model_to_convert(root: Path) -> Run:
    good_input(root)
    model = _broken_model(root / "in" / "model")
    depth = root / "in" / "depth"
    depth.mkdir()
    return Run(
        "convert_dataset",
        options(
            depth_dir=depth,
            images_root_folder=root / "in",
            final_model=model,
            dataset_output_dir=root / "out",
        ),
        [f"{model}: cannot read this COLMAP model"],
    )


@case
def broken_meshlab_project(root: Path) -> Run:
    good_input(root)
    project = root / "in" / "lidar.mlp"
    project.write_text("<!DOCTYPE MeshLabDocument>\n<MeshLabProject><MeshGroup><MLMesh")
    matrix = root / "in" / "matrix.txt"
    np.savetxt(matrix, np.eye(4))
    return Run(
        "meshlab_xml_writer",
        [
            "transform",
            *options(input_meshlab=project, output_meshlab=root / "out.mlp", transform=matrix),
        ],
        [f"{project}: not a valid MeshLab project"],
    )


@case
def broken_meshlab_project_to_align(root: Path) -> Run:
    good_input(root)
    project = root / "in" / "lidar.mlp"
    project.write_text("not xml at all")
    return Run(
        "align_scans",
        ["-i", str(project), "-o", str(root / "out.mlp")],
        [f"{project}: not a valid MeshLab project"],
    )


@case
def broken_database(root: Path) -> Run:
    good_input(root)
    folder = root / "in" / "flight"
    folder.mkdir()
    name = "Videos/64x48/flight/flight_0001.jpg"
    (folder / "metadata.csv").write_text(
        "image_path,db_id,camera_id,camera_model,camera_params,width,height\n"
        f'{name},1,1,PINHOLE,"(50.0, 50.0, 32.0, 24.0)",64,48\n'
    )
    (folder / "lowfps.txt").write_text(name + "\n")
    database = root / "in" / "scan.db"
    database.write_bytes(b"SQLite format 3\x00" + bytes(200))
    return Run(
        "add_video_to_db",
        options(
            frame_list=folder / "lowfps.txt", metadata=folder / "metadata.csv", database=database
        ),
        [f"{database}: not a readable database"],
    )


@case
def not_a_workspace_to_add_pictures_to(root: Path) -> Run:
    good_input(root)
    (root / "ws").mkdir()
    return Run("picture_localization", folders(root), [f"{root}/ws", "Fix:"])


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_gets_a_message_and_leaves_the_input_alone(tmp_path: Path, name: str) -> None:
    run = CASES[name](tmp_path)
    before = snapshot(tmp_path / "in")
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(
        [sys.executable, str(PROJECT_ROOT / f"{run.script}.py"), *run.args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == run.status, result.stderr[-3000:]
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    for words in run.says:
        assert words in result.stderr, (words, result.stderr[-3000:])
    for words in run.never:
        assert words not in result.stderr, (words, result.stderr[-3000:])
    for words in run.prints:
        assert words in result.stdout, (words, result.stdout[-3000:])
    assert snapshot(tmp_path / "in") == before


def test_there_are_25_kinds_or_more() -> None:
    assert len(CASES) >= 25
