from __future__ import annotations

from pathlib import Path

import pytest

from rdc.layout import Layout, frame_name, resolution_name


def test_paths_follow_the_originals_trees(tmp_path: Path) -> None:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "raw", tmp_path / "c")
    ws = layout.workspace
    assert ws.individual_pictures == tmp_path / "ws/COLMAP_img_root/Individual_pictures"
    folder = ws.video_folder(resolution_name(1920, 1080), "vid")
    assert folder.root == tmp_path / "ws/COLMAP_img_root/Videos/1920x1080/vid"
    assert folder.frame(7) == folder.root / "vid_00007.jpg"
    assert folder.chunk_list(2).name == "full_chunk_2.txt"
    video_ws = ws.video_workspace("1920x1080", "vid")
    assert video_ws.final_model == tmp_path / "ws/Video_reconstructions/1920x1080/vid/final"
    assert video_ws.chunk_model(0).name == "chunk_0"
    assert ws.thorough_model(0) == tmp_path / "ws/Thorough/0"
    assert ws.georef_full == tmp_path / "ws/Thorough/georef_full"
    assert ws.mask_of("Videos/1920x1080/vid/vid_00001.jpg") == (
        tmp_path / "ws/Masks/Videos/1920x1080/vid/vid_00001.jpg.png"
    )
    for name in ("scan_thorough.db", "lidar.mlp", "aligned.mlp", "matrix_thorough.txt"):
        assert (ws.root / name) in {ws.thorough_db, ws.lidar_mlp, ws.aligned_mlp,
                                    ws.matrix_thorough}  # fmt: skip
    raw = layout.raw
    assert raw.video_depth("vid") == tmp_path / "raw/ground_truth_depth/vid"
    assert raw.video_models("1920x1080", "vid").final_model == (
        tmp_path / "raw/models/1920x1080/vid/final"
    )
    assert {p.name for p in (raw.calibration, raw.occlusion_depth, raw.points)} == {
        "calibration", "occlusion_depth", "points"}  # fmt: skip
    conv = layout.converted
    assert conv.video_dataset("1920x1080", "vid") == tmp_path / "c/dataset/1920x1080/vid"
    assert conv.video_visualization("1920x1080", "vid") == (
        tmp_path / "c/visualization/1920x1080/vid.mp4"
    )
    assert layout.input.no_groundtruth == tmp_path / "in/Videos/no_groundtruth"


def test_frame_names_are_one_based() -> None:
    assert frame_name("clip", 1) == "clip_00001.jpg"
    with pytest.raises(ValueError, match="numbered from 1"):
        frame_name("clip", 0)
