"""Every script of the original's guide answers -h; bad input: a message, a non-zero exit."""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rdc.cli import EXIT_USER_ERROR

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = [
    "main_pipeline", "main_pipeline_no_lidar", "picture_localization", "las2ply",
    "videos_to_colmap", "generate_sky_masks", "filter_colmap_model", "convert_dataset",
    "construct_evaluation_metadata", "meshlab_xml_writer", "add_video_to_db",
    "extract_video_from_model", "resize_colmap_cameras", "split_dataset", "align_scans",
    "edit_exif", "extract_video_with_gps", "dxf_to_ply",
    "extract_pictures_from_model", "add_video_to_model", "read_model", "convert_euroc",
]  # fmt: skip


def _run(*args: str | Path, cwd: Path = PROJECT_ROOT) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.run(
        [sys.executable, *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True
    )


@pytest.mark.parametrize("script", SCRIPTS)
def test_script_answers_help(script: str) -> None:
    result = _run(PROJECT_ROOT / f"{script}.py", "-h")
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout
    module = importlib.import_module(f"rdc.cli.{script}")
    assert callable(module.main) and callable(module.build_parser)


def test_console_entry_points_name_every_script() -> None:
    text = (PROJECT_ROOT / "pyproject.toml").read_text()
    for script in SCRIPTS:
        assert f'rdc-{script.replace("_", "-")} = "rdc.cli.{script}:main"' in text


def test_cli_utils_offers_the_originals_parsers() -> None:
    sys.path.insert(0, str(PROJECT_ROOT))
    try:
        cli_utils = importlib.import_module("cli_utils")
    finally:
        sys.path.remove(str(PROJECT_ROOT))
    assert cli_utils.set_full_argparser().parse_args([]).total_frames == 100


def test_show_steps_lists_the_steps_and_does_nothing_else(tmp_path: Path) -> None:
    result = _run(PROJECT_ROOT / "main_pipeline.py", "--show_steps", cwd=tmp_path)
    assert result.returncode == 0
    assert "1) Lidar point cloud preparation" in result.stdout
    assert "11) Dataset conversion" in result.stdout
    assert list(tmp_path.iterdir()) == []


def _input(tmp_path: Path, *, lidar: bool = True, video: bool = True) -> Path:
    root = tmp_path / "Input"
    (root / "Lidar").mkdir(parents=True)
    (root / "Videos").mkdir()
    if lidar:
        (root / "Lidar" / "scan.las").write_bytes(b"")
    if video:
        (root / "Pictures" / "drone" / "grid").mkdir(parents=True)
        (root / "Pictures" / "drone" / "grid" / "0001.jpg").write_bytes(b"")
    return root


def _pipeline(tmp_path: Path, input_folder: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return _run(
        PROJECT_ROOT / "main_pipeline.py",
        "--input_folder", input_folder,
        "--workspace", tmp_path / "ws",
        "--raw_output_folder", tmp_path / "raw",
        "--converted_output_folder", tmp_path / "conv",
        *extra,
    )  # fmt: skip


def _snapshot(folder: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(folder)), p.stat().st_mtime_ns) for p in folder.rglob("*"))


def test_missing_input_folder(tmp_path: Path) -> None:
    result = _pipeline(tmp_path, tmp_path / "nowhere")
    assert result.returncode == EXIT_USER_ERROR
    assert "option --input_folder: no such folder: " in result.stderr
    assert "nowhere" in result.stderr
    assert "Traceback" not in result.stderr


def test_input_without_lidar_folder(tmp_path: Path) -> None:
    root = tmp_path / "Input"
    (root / "Videos").mkdir(parents=True)
    result = _pipeline(tmp_path, root)
    assert result.returncode == EXIT_USER_ERROR
    assert "no Lidar folder" in result.stderr and "Fix:" in result.stderr


def test_input_without_lidar_cloud(tmp_path: Path) -> None:
    result = _pipeline(tmp_path, _input(tmp_path, lidar=False))
    assert result.returncode == EXIT_USER_ERROR
    assert "no .las, .laz or .ply point cloud" in result.stderr
    assert "main_pipeline_no_lidar.py" in result.stderr


def test_input_without_pictures_or_videos(tmp_path: Path) -> None:
    result = _pipeline(tmp_path, _input(tmp_path, video=False))
    assert result.returncode == EXIT_USER_ERROR
    assert "no pictures (Pictures/) and no videos (Videos/)" in result.stderr


def test_workspace_inside_the_input_folder_is_refused(tmp_path: Path) -> None:
    root = _input(tmp_path)
    before = _snapshot(root)
    result = _run(
        PROJECT_ROOT / "main_pipeline.py", "--input_folder", root, "--workspace", root / "ws",
        "--raw_output_folder", tmp_path / "raw", "--converted_output_folder", tmp_path / "c",
    )  # fmt: skip
    assert result.returncode == EXIT_USER_ERROR
    assert "option --workspace:" in result.stderr and "is inside the input folder" in result.stderr
    assert _snapshot(root) == before


def test_seed_defaults_put_everything_in_the_current_folder_and_are_refused(
    tmp_path: Path,
) -> None:
    root = _input(tmp_path)
    result = _run(PROJECT_ROOT / "main_pipeline.py", cwd=root)
    assert result.returncode == EXIT_USER_ERROR
    assert "inside the input folder" in result.stderr


def test_unreadable_video_is_named(tmp_path: Path) -> None:
    root = _input(tmp_path)
    (root / "Videos" / "broken.mp4").write_bytes(b"not a video")
    result = _pipeline(tmp_path, root)
    assert result.returncode == EXIT_USER_ERROR
    assert "broken.mp4: cannot read this video" in result.stderr


def test_free_space_warning(tmp_path: Path) -> None:
    from rdc.layout import Layout
    from rdc.validate import warn_free_space

    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    huge = {"workspace": 1e18, "raw_output": 0.0, "converted_output": 0.0}
    warnings = warn_free_space(layout, huge)
    assert len(warnings) == 1 and "may be needed for the workspace" in warnings[0]


def test_an_empty_input_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "Input").mkdir()
    result = _pipeline(tmp_path, tmp_path / "Input")
    assert result.returncode == EXIT_USER_ERROR
    assert "no Lidar folder" in result.stderr and "Fix:" in result.stderr
    assert not (tmp_path / "ws").exists()


def test_metadata_with_the_wrong_row_count_stops_before_any_work(
    tiny_scene: Path, tmp_path: Path
) -> None:
    root = tmp_path / "Input"
    shutil.copytree(tiny_scene / "Input", root)
    csv = root / "Videos" / "flight_02_metadata.csv"
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(lines[:-5]))  # five frames short
    result = _pipeline(tmp_path, root)
    assert result.returncode == EXIT_USER_ERROR
    assert "flight_02_metadata.csv" in result.stderr and "rows but the video" in result.stderr
    assert not (tmp_path / "ws" / ".rdc").exists()  # no step started
